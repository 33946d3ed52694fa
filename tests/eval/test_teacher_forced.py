import json
import re

import numpy as np
import pytest
import torch

from admemo import blocks
from admemo.blocks import build
from admemo.agent.prompts import ClipFrames
from admemo.eval.evaluate import EvalConfig, before_stop_mask, evaluate
from admemo.eval.teacher_forced import trajectory_nll
from admemo.metrics.predictions import PredictionsError, clip_metric_sums, load_predictions, validate_predictions
from admemo.schema.io import read_clips
from admemo.training.samples import clip_samples
from admemo.training.sft import spec_for


def _direct(policy, sample) -> float:
    """Mean NLL of the <iN> tokens of the target, found by their text (not by the markers), scored alone."""
    ids = policy.encode_response(sample.target)
    with torch.no_grad():
        logp, mask = policy.score([sample.prompt], [ids])
    lp = logp[0, mask[0]].tolist()
    traj = [i for i, t in enumerate(ids) if re.fullmatch(r"<i\d+>", policy.decode([t]).strip())]
    assert traj and traj == list(range(traj[0], traj[-1] + 1))
    return -float(np.mean([lp[i] for i in traj]))


@pytest.mark.parametrize("mode", ["none", "ours"])
def test_trajectory_nll_is_the_mean_nll_of_the_trajectory_tokens(tiny_model_factory, tiny_data, mode):
    policy = tiny_model_factory()
    policy.eval()
    spec = spec_for(policy, mode, 8)
    clips = list(read_clips(tiny_data / "test.parquet"))[:2]
    got = trajectory_nll(policy, spec, clips, batch_size=3)  # batches of mixed lengths: left padding must not leak
    assert [len(g) for g in got] == [len(c.keyframes) for c in clips]
    for clip, g in zip(clips, got):
        samples = [s for s in clip_samples(spec, clip, 0.0, 0.0, ClipFrames(clip)) if s.kind == "driving"]
        for k in (0, len(samples) - 1):
            assert g[k] == pytest.approx(_direct(policy, samples[k]), rel=1e-4, abs=1e-5)
    assert all((g > 0).all() and np.isfinite(g).all() for g in got)


def test_eval_teacher_forced_writes_traj_nll_tf(tiny_model_factory, tiny_data, tmp_path):
    policy = tiny_model_factory()
    policy.save_pretrained(tmp_path / "model")
    cfg = build(EvalConfig, model=tmp_path / "model", data=tiny_data, out=tmp_path / "e", memory_mode="ours", rollouts=1,
                     horizon=8, max_new_tokens=6, bootstrap=20, max_clips=2, teacher_forced=True)
    r = evaluate(cfg, policy)
    clips = list(read_clips(tiny_data / "test.parquet"))[:2]
    allkf = load_predictions(tmp_path / "e" / "predictions_all_keyframes.npz")
    want = np.concatenate(trajectory_nll(policy, spec_for(policy, "ours", 8), clips))
    np.testing.assert_allclose(allkf["traj_nll_tf"], want, rtol=1e-5)
    sel = np.concatenate([before_stop_mask(c) for c in clips])
    d = load_predictions(tmp_path / "e" / "predictions.npz")
    np.testing.assert_allclose(d["traj_nll_tf"], want[sel], rtol=1e-5)
    assert r["metrics"]["traj_nll_tf"] == pytest.approx(want[sel].mean(), rel=1e-5)
    lo, hi = r["ci95"]["traj_nll_tf"]
    assert lo <= r["metrics"]["traj_nll_tf"] <= hi
    env = json.loads((tmp_path / "e" / "metrics.json").read_text())["environment"]  # what the numbers depend on
    assert env["packages"]["torch"] == torch.__version__ and env["torch_threads"] == torch.get_num_threads()
    evaluate(blocks.replace(cfg, out=tmp_path / "f", teacher_forced=False), policy)
    assert "traj_nll_tf" not in load_predictions(tmp_path / "f" / "predictions.npz")  # off by default


def test_traj_nll_tf_in_predictions_files():
    d = dict(pred_xy=np.zeros((3, 1, 4, 2)), gt_xy=np.zeros((3, 4, 2)), clip_index=np.array([0, 0, 1]),
             traj_nll_tf=np.array([1.0, 3.0, 2.0]))
    s = clip_metric_sums(validate_predictions(d))["traj_nll_tf"]
    np.testing.assert_array_equal(s[0], [0, 1]) and np.testing.assert_array_equal(s[1], [4.0, 2.0])
    np.testing.assert_array_equal(s[2], [2, 1])  # one count per keyframe: a keyframe mean
    for bad, where in ((np.array([1.0, np.nan, 2.0]), r"traj_nll_tf\[1\]"), (np.array([1.0, 2.0, -0.5]), r"traj_nll_tf\[2\]"),
                       (np.array([1.0, 2.0]), "shape")):
        with pytest.raises(PredictionsError, match=where):
            validate_predictions({**d, "traj_nll_tf": bad})
