"""Ego-frame views of a clip at a keyframe: the past and future trajectory the agent sees."""

from __future__ import annotations

import numpy as np

from admemo.schema.clip import FUTURE_STEPS, HISTORY_STEPS, Clip
from admemo.trajectory.frames import world_to_ego


def _window(clip: Clip, index: int, offsets: np.ndarray) -> np.ndarray:
    xy = clip.ego.xyz_m[:, :2]
    idx = np.clip(index + offsets, 0, clip.num_t - 1)  # history before the clip start repeats pose 0
    return world_to_ego(xy[idx], xy[index], clip.ego.yaw_rad[index])


def history_xy(clip: Clip, index: int, n: int = HISTORY_STEPS) -> np.ndarray:
    """(n, 2) past ego positions t0-(n-1)dt ... t0 in the ego frame at t0 (last row is the origin), m."""
    return _window(clip, index, np.arange(-(n - 1), 1))


def future_xy(clip: Clip, index: int, m: int = FUTURE_STEPS) -> np.ndarray:
    """(m, 2) ego positions t0+dt ... t0+m dt in the ego frame at t0, m."""
    if index + m >= clip.num_t:
        raise IndexError(f"clip {clip.clip_id!r}: future of index {index} runs past the clip")
    return _window(clip, index, np.arange(1, m + 1))
