"""Speeds by finite differences, with the two conventions of the library (docs/design.md).

- Predicted / ground-truth future waypoints (``(..., M, 2)``, ego frame at t0, 10 Hz): the ego
  origin (t0) precedes waypoint 1, so speed sample ``k`` (0-based) is the mean speed over
  ``(k dt, (k+1) dt]`` after t0: ``|p_k - p_{k-1}| / dt`` with ``p_{-1} = 0``
  (:func:`speeds_from_waypoints`).
- Tracks on the clip timeline (``(..., T, 2|3)``, 10 Hz): backward differences, speed ``i`` is
  ``|x_i - x_{i-1}| / dt`` (the mean speed over the step that ends at sample ``i``), and the first
  sample repeats the second (:func:`track_speeds`).
"""

from __future__ import annotations

import numpy as np

from admemo.schema.clip import DT_S


def step_displacements(xy: np.ndarray, origin: bool = True) -> np.ndarray:
    """Per-step displacements (..., M, 2) m; with ``origin`` the ego origin precedes waypoint 1 (else (..., M-1, 2))."""
    xy = np.asarray(xy, dtype=np.float64)
    if origin:
        return xy - np.concatenate([np.zeros_like(xy[..., :1, :]), xy[..., :-1, :]], -2)
    return np.diff(xy, axis=-2)


def speeds_from_waypoints(xy: np.ndarray, dt: float = DT_S) -> np.ndarray:
    """Speeds (..., M) m/s of waypoints (..., M, 2) m at ``dt`` s, origin before waypoint 1."""
    d = step_displacements(xy)
    return np.hypot(d[..., 0], d[..., 1]) / dt


def track_speeds(xy: np.ndarray, dt: float = DT_S) -> np.ndarray:
    """Speeds (..., T) m/s of a track (..., T, 2|3) m by backward differences; speed 0 repeats speed 1.

    A track of one sample has speed 0. NaN positions give NaN speeds (callers mask or refuse them).
    """
    xy = np.asarray(xy, dtype=np.float64)
    t = xy.shape[-2]
    v = np.zeros(xy.shape[:-1])
    if t > 1:
        v[..., 1:] = np.linalg.norm(np.diff(xy, axis=-2), axis=-1) / dt
        v[..., 0] = v[..., 1]
    return v
