"""SFT samples: the cheap length key and length-sorted micro-batches (issue 10 item 8)."""

import numpy as np
import pytest
import torch

from admemo.agent.prompts import ClipFrames
from admemo.schema.io import read_clips
from admemo.training.samples import clip_samples, count_samples, sample_lengths
from admemo.training.sft import SFTConfig, build_model, data_cameras, micro_split, spec_for, train_sft

SMALL = dict(hidden_size=32, num_layers=2, num_heads=2, intermediate_size=64)


def test_micro_split_keeps_every_sample_and_groups_similar_lengths():
    rng = np.random.default_rng(0)
    lengths = list(rng.integers(10, 1000, 32))
    parts = micro_split(list(range(32)), lengths, 4)
    assert len(parts) == 4 and sorted(i for p in parts for i in p) == list(range(32))
    assert [min(lengths[i] for i in p) for p in parts[:-1]] >= [max(lengths[i] for i in p) for p in parts[1:]]
    assert micro_split(list(range(5)), None, 4) == [list(range(5))]
    assert micro_split(list(range(3)), [1, 2, 3], 8) == [[2], [1], [0]]
    assert micro_split([], [], 4) == []


def test_sample_lengths_follow_the_real_token_lengths(tiny_data):
    clips = list(read_clips(tiny_data / "sft.parquet"))[:3]
    cfg = SFTConfig.tiny_preset(tiny=SMALL)
    model = build_model(cfg, clips)
    cams, fpc = data_cameras(clips[0])
    spec = spec_for(model, "ours", 30).replace(cameras=list(cams), frames_per_camera=list(fpc))
    key, real = [], []
    for c in clips:
        key += sample_lengths(spec, c)
        real += [len(model.codec.encode(s.prompt.text)) + len(model.encode_response(s.target))
                 for s in clip_samples(spec, c, frames=ClipFrames(c))]
        assert len(sample_lengths(spec, c)) == count_samples(spec, c)
    rank = lambda x: np.argsort(np.argsort(x))
    assert np.corrcoef(rank(key), rank(real))[0, 1] > 0.9


@pytest.mark.slow
def test_micro_batches_make_the_same_update_as_one_pass(tiny_data, tmp_path):
    """Same batches, same loss normalisation: only padding differs, so the weights agree to float rounding."""
    from safetensors.torch import load_file
    base = dict(data=tiny_data, batch_size=8, epochs=1.0, max_steps=2, save_every=100, tiny=SMALL, warmup_steps=1,
                max_clips=3)
    for name, k in (("one", 1), ("four", 4)):
        train_sft(SFTConfig.tiny_preset(out=tmp_path / name, micro_batches=k, **base))
    a, b = (load_file(tmp_path / n / "model" / "model.safetensors") for n in ("one", "four"))
    assert a.keys() == b.keys()
    for key in a:
        torch.testing.assert_close(a[key], b[key], rtol=1e-4, atol=1e-5, msg=key)
