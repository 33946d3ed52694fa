"""Seed-pooled RL comparisons (admemo.eval.seeds) against a direct computation."""

import numpy as np
import pytest

from admemo.eval.seeds import per_seed_table, pooled_rows, seed_sums, seeds_section
from admemo.metrics.predictions import save_predictions


def _eval_dir(path, pred_offset, answers, n_clips=3, kf=2, k=2):
    """A predictions.npz with n_clips x kf keyframes, K rollouts off the GT by pred_offset (m) and MCQ answers (C, K)."""
    path.mkdir(parents=True)
    gt = np.zeros((n_clips * kf, 64, 2))
    gt[:, :, 0] = np.linspace(0.5, 20, 64)
    pred = np.repeat(gt[:, None], k, 1).copy()
    pred[..., 1] += np.asarray(pred_offset, float).reshape(-1, 1, 1)[: n_clips * kf] if np.ndim(pred_offset) else pred_offset
    save_predictions(path / "predictions.npz", pred_xy=pred, gt_xy=gt, logp=np.zeros((n_clips * kf, k)),
                     pred_valid=np.ones((n_clips * kf, k), bool), clip_index=np.repeat(np.arange(n_clips), kf),
                     mcq_chosen=np.asarray(answers, np.int64), mcq_correct=np.array([[True, False]] * n_clips),
                     mcq_clip_index=np.arange(n_clips, dtype=np.int64), decode_ok=np.ones(4, bool))
    return path


def test_pooling_adds_the_seeds_rollouts(tmp_path):
    a0 = _eval_dir(tmp_path / "a0", 1.0, [[0, 0], [0, 1], [1, 1]])
    a1 = _eval_dir(tmp_path / "a1", 3.0, [[0, 0], [0, 0], [0, 1]])
    b = _eval_dir(tmp_path / "b", 0.5, [[1, 1], [1, 1], [1, 1]])
    rows = pooled_rows(seed_sums({"A": [a0, a1], "B": [b]}))
    s, c = rows["A"]["avg_ade"]
    assert s.shape == (3,) and np.allclose(s / c, 2.0)  # every waypoint 1 m and 3 m off: pooled mean 2 m
    s, c = rows["A"]["mcq_acc"]
    assert s.tolist() == [4, 3, 1] and c.tolist() == [4, 4, 4]  # correct answers over both seeds' K = 2 rollouts
    assert rows["B"]["mcq_acc"][0].tolist() == [0, 0, 0]
    table = per_seed_table(seed_sums({"A": [a0, a1]}), {"A": [0, 7]})
    assert "| A | 0 | 1.000 |" in table and "| A | 7 | 3.000 |" in table
    sec = seeds_section({"A": [a0, a1], "B": [b]}, {"A": [0, 7], "B": [0]}, [("A", "B")], n_boot=200)
    line = next(l for l in sec.splitlines() if l.startswith("| A − B | avg_ade"))
    assert "+1.500" in line and "A higher" in line  # 2.0 - 0.5 on every clip: a CI of width 0
    line = next(l for l in sec.splitlines() if l.startswith("| A − B | mcq_acc"))
    assert f"{100 * 8 / 12:+.3f} pp" in line  # 8 of the 12 pooled answers vs none


def test_missing_predictions_is_a_named_error(tmp_path):
    from admemo.errors import AdmemoError
    with pytest.raises(AdmemoError, match="predictions.npz"):
        seed_sums({"A": [tmp_path / "nope"]})
