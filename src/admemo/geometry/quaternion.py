"""Unit quaternions in (x, y, z, w) order (the PhysicalAI-AV / scipy convention), with numpy only.

A quaternion ``q`` rotates a vector from a body frame into its parent frame: ``p_parent = R(q) p_body``.
Shapes: ``(..., 4)`` quaternions, ``(..., 3, 3)`` rotation matrices.
"""

from __future__ import annotations

import numpy as np


def normalize(q) -> np.ndarray:
    """(..., 4) -> unit quaternions; ValueError on a zero or non-finite quaternion."""
    q = np.asarray(q, dtype=np.float64)
    n = np.linalg.norm(q, axis=-1, keepdims=True)
    if not np.isfinite(q).all() or (n < 1e-9).any():
        raise ValueError("quaternion is zero or not finite")
    return q / n


def to_matrix(q) -> np.ndarray:
    """(..., 4) (x, y, z, w) -> (..., 3, 3) rotation matrices (the quaternion is normalised first)."""
    x, y, z, w = np.moveaxis(normalize(q), -1, 0)
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
        np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
        np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1),
    ], -2)


def from_yaw(yaw_rad) -> np.ndarray:
    """(...,) yaw about +z, rad -> (..., 4) quaternions."""
    h = 0.5 * np.asarray(yaw_rad, dtype=np.float64)
    z = np.zeros_like(h)
    return np.stack([z, z, np.sin(h), np.cos(h)], -1)


def yaw_of(rot) -> np.ndarray:
    """(..., 3, 3) rotation matrices -> (...,) yaw, rad: heading of the body x axis in the parent xy plane."""
    rot = np.asarray(rot, dtype=np.float64)
    return np.arctan2(rot[..., 1, 0], rot[..., 0, 0])


def slerp(q0, q1, u) -> np.ndarray:
    """Spherical linear interpolation, (..., 4), (..., 4), (...,) in [0, 1] -> (..., 4) unit quaternions.

    Takes the short way (flips ``q1`` when ``q0 . q1 < 0``); nearly equal quaternions fall back to a
    normalised linear blend (angle < 1e-6 rad, where the two agree to float precision).
    """
    q0, q1 = normalize(q0), normalize(q1)
    u = np.asarray(u, dtype=np.float64)[..., None]
    d = np.sum(q0 * q1, -1, keepdims=True)
    q1 = np.where(d < 0, -q1, q1)
    d = np.clip(np.abs(d), -1.0, 1.0)
    ang = np.arccos(d)
    s = np.sin(ang)
    small = s < 1e-6
    s_safe = np.where(small, 1.0, s)
    w0 = np.where(small, 1 - u, np.sin((1 - u) * ang) / s_safe)
    w1 = np.where(small, u, np.sin(u * ang) / s_safe)
    return normalize(w0 * q0 + w1 * q1)
