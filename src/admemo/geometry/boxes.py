"""Corners of oriented boxes (vehicles): the one implementation used by metrics, renderer and figures.

Corner order (seen from above, x forward, y left of the box): front-left, front-right, rear-right,
rear-left, so consecutive corners are a polygon's edges. In 3D the 4 bottom corners come first,
then the 4 top corners in the same order (corner ``i + 4`` sits over corner ``i``).
"""

from __future__ import annotations

import numpy as np


def box_corner_offsets(length_m: float, width_m: float) -> np.ndarray:
    """(4, 2) corner offsets in the box's own frame, m: (+l/2, +w/2), (+l/2, -w/2), (-l/2, -w/2), (-l/2, +w/2)."""
    hl, hw = length_m / 2, width_m / 2
    return np.array([[hl, hw], [hl, -hw], [-hl, -hw], [-hl, hw]], np.float64)


def box_corners_2d(xy, yaw, length_m: float, width_m: float) -> np.ndarray:
    """(..., 4, 2) corners, m, of boxes centred at ``xy`` (..., 2) m with heading ``yaw`` (...) rad."""
    xy, yaw = np.asarray(xy, np.float64), np.asarray(yaw, np.float64)
    off = box_corner_offsets(length_m, width_m)
    c, s = np.cos(yaw)[..., None], np.sin(yaw)[..., None]
    x = xy[..., None, 0] + c * off[:, 0] - s * off[:, 1]
    y = xy[..., None, 1] + s * off[:, 0] + c * off[:, 1]
    return np.stack([x, y], -1)


def box_corners_3d(xy, yaw, lwh: tuple[float, float, float], z_bottom_m=0.0) -> np.ndarray:
    """(..., 8, 3) corners, m: bottom 4 at ``z_bottom_m`` (scalar or (...)), then top 4 at ``z_bottom_m + h``.

    xy: (..., 2) box centre (ground projection), m; yaw: (...) rad; lwh: length, width, height, m.
    """
    l, w, h = (float(v) for v in lwh)
    c2 = box_corners_2d(xy, yaw, l, w)
    z0 = np.broadcast_to(np.asarray(z_bottom_m, np.float64)[..., None, None], c2.shape[:-1] + (1,))
    bottom = np.concatenate([c2, z0], -1)
    return np.concatenate([bottom, np.concatenate([c2, z0 + h], -1)], -2)
