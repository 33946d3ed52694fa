"""Predictions files: validated on save and on load; errors name the file and the key."""

import numpy as np
import pytest

from admemo.errors import AdmemoError
from admemo.metrics.language import correct_mask
from admemo.metrics.predictions import PredictionsError, load_predictions, save_predictions, validate_predictions
from tests.badinput.corpus import _preds


def test_roundtrip_and_index_to_mask_rule(tmp_path):
    d = _preds()
    p = save_predictions(tmp_path / "p.npz", **d)
    back = load_predictions(p)
    assert set(back) == set(d) and back["mcq_correct"].dtype == np.bool_
    np.testing.assert_array_equal(back["pred_xy"], d["pred_xy"])
    # indices are never read as a mask: refused with the conversion named; converted explicitly they are fine
    with pytest.raises(PredictionsError, match=r"p2.npz: mcq_correct has dtype int64: .*correct_mask"):
        save_predictions(tmp_path / "p2.npz", **_preds(mcq_correct=np.array([[0], [1], [0]])))
    mask = correct_mask([(0,), (1,), (0, 2)], [3, 3, 3])
    assert validate_predictions(_preds(mcq_correct=mask))["mcq_correct"].tolist() == mask.tolist()
    assert not (tmp_path / "p2.npz").exists()


def test_nan_logp_and_invalid_rollout_are_legal(tmp_path):
    pred = _preds()["pred_xy"].copy()
    pred[0, 1] = np.nan
    valid = np.ones((12, 3), bool)
    valid[0, 1] = False
    logp = _preds()["logp"].copy()
    logp[2, 0] = np.nan
    validate_predictions(_preds(pred_xy=pred, pred_valid=valid, logp=logp))
    with pytest.raises(PredictionsError, match=r"x: logp has \+inf"):
        validate_predictions(_preds(logp=np.full((12, 3), np.inf)), "x")


def test_errors_are_admemo_errors(tmp_path):
    with pytest.raises(AdmemoError, match="no such file"):
        load_predictions(tmp_path / "none.npz")
    with pytest.raises(AdmemoError, match=r"mcq_clip_index \(3,\)|mcq_clip_index has shape"):
        validate_predictions(_preds(mcq_clip_index=np.arange(4)))
    validate_predictions(_preds(mcq_clip_index=np.arange(3)))
