"""Hand-computed checks of the evaluation fixes: NaN log-probs in ML ADE, MCQ masks of any width."""

import numpy as np
import pytest

from admemo.metrics import compute_metrics, mcq_accuracy, mcq_correct
from admemo.metrics.language import correct_mask
from tests.metrics.loop_reference import reference_metrics


def straight(offset_m, m=4):
    """(M, 2) waypoints along +x, shifted sideways by offset_m: ADE against the unshifted line = offset_m."""
    return np.stack([np.arange(1, m + 1, dtype=float), np.full(m, offset_m)], 1)


def test_nan_logp_removes_one_rollout_not_the_keyframe():
    gt = np.stack([straight(0.0), straight(0.0)])  # 2 keyframes
    pred = np.stack([[straight(1.0), straight(2.0), straight(3.0)],
                     [straight(1.0), straight(2.0), straight(3.0)]])  # rollout ADEs 1, 2, 3 m
    logp = np.array([[np.nan, -1.0, -2.0],  # NaN would have won the argmax; the best finite one is rollout 1 (2 m)
                     [-3.0, -np.inf, -0.5]])  # -inf is no candidate either; rollout 2 (3 m)
    r = compute_metrics(pred, gt, logp)
    assert r["ml_ade"] == pytest.approx((2.0 + 3.0) / 2)  # both keyframes kept
    assert r["ml_fde"] == pytest.approx(2.5)
    assert reference_metrics(pred, gt, logp)["ml_ade"] == pytest.approx(2.5)  # the loop oracle agrees
    # a keyframe without any candidate (all NaN, or the only finite one undecoded) is skipped, the other stays
    logp2 = np.array([[np.nan, np.nan, np.nan], [-3.0, -1.0, -2.0]])
    assert compute_metrics(pred, gt, logp2)["ml_ade"] == pytest.approx(2.0)
    valid = np.array([[True, False, True], [True, True, True]])
    logp3 = np.array([[np.nan, -1.0, np.nan], [-3.0, -1.0, -2.0]])
    assert compute_metrics(pred, gt, logp3, pred_valid=valid)["ml_ade"] == pytest.approx(2.0)
    assert np.isnan(compute_metrics(pred[:1], gt[:1], logp2[:1])["ml_ade"])  # nothing eligible: NaN, not 0


def test_mcq_of_any_width_with_a_mask():
    # questions with 2, 3 and 7 options; ties in the last one
    mask = correct_mask([(1,), (0, 2), (6, 3)], [2, 3, 7])
    assert mask.shape == (3, 7)
    assert mask.tolist()[0] == [False, True, False, False, False, False, False]  # padding is never correct
    chosen = np.array([[1, 0, 2, -1], [2, 0, 1, 1], [6, 3, 5, 9]])
    assert mcq_correct(chosen, mask).tolist() == [[True, False, False, False], [True, True, False, False],
                                                  [True, True, False, False]]
    assert mcq_accuracy(chosen, mask) == pytest.approx(5 / 12)
    # a padded option (index 2 of the 2-option question) is wrong, not an index error
    assert mcq_correct(np.array([[2]]), correct_mask([(1,)], [2])[:, :3].copy()).tolist() == [[False]]
    assert correct_mask([], []).shape == (0, 0)
    assert mcq_correct(np.zeros((0, 4)), correct_mask([], [])).shape == (0, 4)


def test_indices_are_not_read_as_a_mask():
    indices = np.array([[0, 2], [1, 1]])  # "options 0 and 2 are right", "option 1" (as indices)
    with pytest.raises(ValueError, match="bool mask"):
        mcq_correct(np.array([[0, 2], [1, 0]]), indices)
    with pytest.raises(ValueError, match="integer option indices"):
        mcq_correct(np.array([[0.0, 1.0]]), np.array([[True, False]]))
    with pytest.raises(ValueError, match="question 0 has 2 options"):
        correct_mask([(2,)], [2])
