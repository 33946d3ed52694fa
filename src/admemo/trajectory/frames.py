"""Frames and kinematics. Ego frame at t0: x forward, y left, z up (PhysicalAI-AV rig frame).

All functions broadcast over leading axes: ``xy`` is ``(..., M, 2)`` in m, yaw in rad.
"""

from __future__ import annotations

import numpy as np

from admemo.geometry.kinematics import speeds_from_waypoints, step_displacements  # noqa: F401 (re-exported)


def wrap_angle(a):
    """Wrap angles (rad) to [-pi, pi)."""
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


def world_to_ego(xy_world: np.ndarray, origin_xy: np.ndarray, origin_yaw: float | np.ndarray) -> np.ndarray:
    """World (..., M, 2) -> ego frame of a pose (origin_xy (..., 2), origin_yaw (...)), m."""
    c, s = np.cos(origin_yaw), np.sin(origin_yaw)
    d = np.asarray(xy_world) - np.asarray(origin_xy)[..., None, :]
    c, s = np.asarray(c)[..., None], np.asarray(s)[..., None]
    return np.stack([c * d[..., 0] + s * d[..., 1], -s * d[..., 0] + c * d[..., 1]], -1)


def ego_to_world(xy_ego: np.ndarray, origin_xy: np.ndarray, origin_yaw: float | np.ndarray) -> np.ndarray:
    """Inverse of :func:`world_to_ego`."""
    c, s = np.asarray(np.cos(origin_yaw))[..., None], np.asarray(np.sin(origin_yaw))[..., None]
    p = np.asarray(xy_ego)
    return np.stack([c * p[..., 0] - s * p[..., 1], s * p[..., 0] + c * p[..., 1]], -1) + np.asarray(origin_xy)[..., None, :]


def heading_vectors(xy: np.ndarray, min_step_m: float = 1e-3) -> tuple[np.ndarray, np.ndarray]:
    """(cos, sin) (..., M) of each waypoint's heading from its incoming displacement (origin first).

    Where a step is shorter than ``min_step_m`` (standing still) the previous heading is held,
    starting from heading 0 (the ego frame at t0). No trigonometric calls: fast.
    """
    d = step_displacements(xy)
    s = np.hypot(d[..., 0], d[..., 1])
    moving = s >= min_step_m
    idx = np.arange(s.shape[-1])
    last = np.maximum.accumulate(np.where(moving, idx, -1), axis=-1)  # last moving step <= j
    j = np.maximum(last, 0)
    inv = 1.0 / np.where(moving, s, 1.0)
    c = np.take_along_axis(d[..., 0] * inv, j, -1)
    sn = np.take_along_axis(d[..., 1] * inv, j, -1)
    held = last >= 0
    return np.where(held, c, 1.0), np.where(held, sn, 0.0)


def yaw_from_positions(xy: np.ndarray, min_step_m: float = 1e-3) -> np.ndarray:
    """Heading (..., M) in rad of each waypoint; see :func:`heading_vectors`."""
    c, s = heading_vectors(xy, min_step_m)
    return np.arctan2(s, c)
