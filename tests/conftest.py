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


@pytest.fixture(scope="session")
def tiny_data(tmp_path_factory):
    """A 10-clip all-way-stop dataset (6/2/2), built once per test session."""
    from admemo.data.allway import BuildConfig, build
    out = tmp_path_factory.mktemp("allway")
    build(BuildConfig(out=out, clips=10, seed=5, shard_size=6))
    return out


@pytest.fixture(scope="session")
def tiny_model_factory(tiny_data):
    """Builds a fresh random-weight tiny VLA (small sizes) with a tokenizer trained on tiny_data."""
    import torch

    from admemo.schema import read_clips
    from admemo.training.sft import SFTConfig, build_model

    clips = list(read_clips(tiny_data / "sft.parquet"))

    def make(seed=0, **kw):
        torch.manual_seed(seed)
        return build_model(SFTConfig.tiny_preset(tiny=dict(hidden_size=32, num_layers=2, num_heads=2, intermediate_size=64, **kw)), clips)
    return make
