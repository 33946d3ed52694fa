"""Scripted drivers with known behaviour (tests, baselines): callables ``Observation -> (64, 2)`` ego-frame waypoints.

- :func:`expert_replay`: the logged expert's future (the open-loop label), re-expressed in the ego's
  current frame; in a non-reactive run it reproduces the log up to the action space's quantisation.
- :func:`rolling`: follows the lane at a constant speed (never stops: rolls through the stop sign).
- :func:`stop_then_go`: stops with its front ``stop_gap_m`` before the line, waits ``dwell_s`` (as
  seen in its own 1.5 s history) and goes whatever the others do (goes out of turn when someone
  with precedence waits).
"""

from __future__ import annotations

import numpy as np

from admemo.schema.clip import DT_S, FUTURE_STEPS
from admemo.trajectory.frames import world_to_ego


def expert_replay(o) -> np.ndarray:
    sc = o.world.sc
    idx = np.clip(np.arange(o.k + 1, o.k + FUTURE_STEPS + 1), 0, sc.xy_m.shape[1] - 1)
    return world_to_ego(sc.xy_m[0, idx], o.ego_xy, o.ego_yaw)


def lane_waypoints(o, speeds: np.ndarray) -> np.ndarray:
    """Waypoints (64, 2) ego frame along the ego's lane path from its projected position, at ``speeds`` (64,) m/s."""
    path = o.world.ego.path
    i = int(np.argmin(((path.pts - o.ego_xy) ** 2).sum(1)))
    s = path.cum[i] + np.cumsum(np.asarray(speeds, float) * DT_S)
    p, _ = path.pose(s)
    return world_to_ego(p, o.ego_xy, o.ego_yaw)


def _front_s(o) -> float:
    path = o.world.ego.path
    i = int(np.argmin(((path.pts - o.ego_xy) ** 2).sum(1)))
    return float(path.cum[i] + o.world.ego_lw[0] / 2)


def rolling(speed_mps: float = 6.0):
    def fn(o):
        return lane_waypoints(o, np.full(FUTURE_STEPS, max(speed_mps, o.ego_speed)))
    return fn


def stop_then_go(dwell_s: float | None = 0.5, stop_gap_m: float = 0.3, accel_mps2: float = 2.0, cruise_mps: float = 8.0):
    """``dwell_s`` <= 1.5 s (what the history shows); None: stop and never go."""
    if dwell_s is not None and not 0 < dwell_s <= 1.5:
        raise ValueError(f"stop_then_go: dwell_s must be in (0, 1.5] s (the history's span) or None, got {dwell_s}")
    n_dwell = max(1, int(round(dwell_s / DT_S))) if dwell_s is not None else 0

    def fn(o):
        path = o.world.ego.path
        gap = path.s_line - stop_gap_m - _front_s(o)
        hist_v = np.linalg.norm(np.diff(o.history_xy, axis=0), axis=1) / DT_S
        waited = n_dwell > 0 and bool((hist_v[-n_dwell:] < 0.1).all())
        i = np.arange(1, FUTURE_STEPS + 1)
        if (gap < -stop_gap_m and n_dwell) or waited:  # past the line, or the stop is done: go
            v = np.minimum(o.ego_speed + accel_mps2 * i * DT_S, cruise_mps)
        elif gap <= 0.05:
            v = np.zeros(FUTURE_STEPS)
        else:
            b = o.ego_speed ** 2 / (2 * gap)
            v = np.maximum(o.ego_speed - b * i * DT_S, 0.0) if o.ego_speed > 0.2 else np.full(FUTURE_STEPS, 0.0)
            if o.ego_speed <= 0.2:  # crawl to the line
                v[: int(gap / 0.5 / DT_S)] = 0.5
        return lane_waypoints(o, v)
    return fn
