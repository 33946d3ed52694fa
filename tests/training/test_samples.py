"""SFT samples: the cheap length key and length-grouped batches (issue 10 item 8)."""

import numpy as np
import pytest

from admemo.agent.prompts import ClipFrames
from admemo.schema.io import read_clips
from admemo.training.samples import clip_samples, count_samples, group_by_length, sample_lengths
from admemo.training.sft import SFTConfig, build_model, data_cameras, epoch_order, spec_for


def test_group_by_length_is_a_permutation_with_similar_lengths_per_batch():
    rng = np.random.default_rng(0)
    lengths = rng.integers(10, 1000, 1000)
    order = rng.permutation(1000)
    g = group_by_length(order, lengths, 32, np.random.default_rng(1), mega=10)
    assert sorted(g.tolist()) == list(range(1000))
    def padded(o):
        b = [lengths[o[i:i + 32]] for i in range(0, 992, 32)]
        return sum(len(x) * x.max() for x in b) / sum(x.sum() for x in b)
    assert padded(g) < 1.15 < 1.5 < padded(order)
    spans = [np.ptp(lengths[g[i:i + 32]]) for i in range(0, 992, 32)]
    assert np.median(spans) < 100  # within a batch, lengths differ little (random batches: ~950)
    # the short last batch (1000 = 31 * 32 + 8) stays last, so the trainer's drop of it is unchanged
    assert len(set(g[992:].tolist()) & set(order[960:].tolist())) == 8


def test_sample_lengths_follow_the_real_token_lengths(tiny_data):
    clips = list(read_clips(tiny_data / "sft.parquet"))[:3]
    cfg = SFTConfig.tiny_preset(tiny=dict(hidden_size=32, num_layers=2, num_heads=2, intermediate_size=64))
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


def test_epoch_order_is_seeded_and_grouping_is_a_switch(tmp_path):
    lengths = list(np.random.default_rng(0).integers(10, 500, 200))
    plain = SFTConfig.tiny_preset(batch_size=8)
    grouped = SFTConfig.tiny_preset(batch_size=8, group_by_length=True)
    assert (epoch_order(plain, 3, 200, None) == epoch_order(plain, 3, 200, None)).all()
    assert (epoch_order(grouped, 3, 200, lengths) == epoch_order(grouped, 3, 200, lengths)).all()
    assert not (epoch_order(grouped, 3, 200, lengths) == epoch_order(grouped, 4, 200, lengths)).all()
    assert sorted(epoch_order(grouped, 3, 200, lengths).tolist()) == list(range(200))
