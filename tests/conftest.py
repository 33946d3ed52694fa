"""Shared fixtures: small clips built in code."""

from __future__ import annotations

import io

import numpy as np
import pytest
from PIL import Image

from admemo.schema import MCQ, AgentTracks, CameraFrames, CameraIntrinsics, Clip, EgoTrack, Keyframe
from admemo.trajectory import future_xy


def png_bytes(value: int, w: int = 8, h: int = 4) -> bytes:
    buf = io.BytesIO()
    Image.fromarray(np.full((h, w, 3), value, np.uint8)).save(buf, format="PNG")
    return buf.getvalue()


def make_clip(clip_id: str = "clip-0", n_t: int = 120, speed: float = 5.0, n_agents: int = 2) -> Clip:
    t = np.arange(n_t) * 0.1
    xyz = np.stack([speed * t, 0.2 * t, np.zeros(n_t)], 1)
    ego = EgoTrack(t, xyz, np.full(n_t, np.arctan2(0.2, speed)), np.full(n_t, np.hypot(speed, 0.2)), np.ones(n_t, bool))
    a_xyz = np.stack([np.stack([20 + 0 * t, 3.0 * (i + 1) + 0 * t, 0 * t], 1) for i in range(n_agents)]) if n_agents else np.zeros((0, n_t, 3))
    agents = AgentTracks(tuple(f"a{i}" for i in range(n_agents)), ("car",) * n_agents, np.tile([4.5, 1.9, 1.5], (n_agents, 1)),
                         a_xyz, np.zeros((n_agents, n_t)), np.ones((n_agents, n_t), bool))
    cam = CameraFrames("front", t[:40], tuple(png_bytes(i) for i in range(40)), CameraIntrinsics(8, 4, 4.0, 4.0, 4.0, 2.0))
    c0 = Clip(clip_id, ego, agents, (cam,), ())
    kfs = tuple(Keyframe(i, f"memory at {i}", f"cot at {i}", future_xy(c0, i)) for i in range(15, 40, 4))
    mcq = MCQ("Which car arrived first?", ("A car", "B car", "both"), (0, 2), "because")
    return Clip(clip_id, ego, agents, (cam,), kfs, mcq, 39, {"source": "test"})


@pytest.fixture
def clip() -> Clip:
    return make_clip()
