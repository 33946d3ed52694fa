import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from admemo.metrics import compute_metrics

av2_metrics = pytest.importorskip("av2.datasets.motion_forecasting.eval.metrics")


def _hand_case():
    gt = np.zeros((1, 4, 2))
    gt[0, :, 0] = [1, 2, 3, 4]
    pred = np.repeat(gt[:, None], 2, 1).copy()
    pred[0, 0, :, 1] = 1.0  # rollout 0: 1 m off everywhere -> ADE 1, FDE 1
    pred[0, 1, :, 1] = [0, 0, 0, 3.0]  # rollout 1: ADE 0.75, FDE 3
    return pred, gt


def test_hand_computed_displacement():
    pred, gt = _hand_case()
    r = compute_metrics(pred, gt, logp=np.array([[-1.0, -2.0]]))
    assert r["min_ade"] == pytest.approx(0.75) and r["avg_ade"] == pytest.approx(0.875)
    assert r["min_fde"] == pytest.approx(1.0) and r["avg_fde"] == pytest.approx(2.0)
    assert r["ml_ade"] == pytest.approx(1.0) and r["ml_fde"] == pytest.approx(1.0)  # rollout 0 most likely
    r = compute_metrics(pred, gt, logp=np.array([[-3.0, -2.0]]))
    assert r["ml_ade"] == pytest.approx(0.75) and r["ml_fde"] == pytest.approx(3.0)


def test_ml_is_nan_without_logp_and_invalid_rollouts_are_excluded():
    pred, gt = _hand_case()
    assert np.isnan(compute_metrics(pred, gt)["ml_ade"])
    pred[0, 1] = np.nan  # rollout 1 failed to decode
    r = compute_metrics(pred, gt, logp=np.array([[-3.0, -2.0]]), pred_valid=np.array([[True, False]]))
    assert r["min_ade"] == pytest.approx(1.0) and r["avg_ade"] == pytest.approx(1.0) and r["ml_ade"] == pytest.approx(1.0)
    r = compute_metrics(pred, gt, pred_valid=np.array([[False, False]]))
    assert np.isnan(r["min_ade"]) and np.isnan(r["avg_fde"])


def test_nan_prediction_without_mask_is_an_error():
    pred, gt = _hand_case()
    pred[0, 0, 2, 0] = np.nan
    with pytest.raises(ValueError, match="pred_xy"):
        compute_metrics(pred, gt)


def test_against_argoverse2():
    rng = np.random.default_rng(1)
    n, k, m = 50, 6, 64
    gt = np.cumsum(rng.normal(1, 0.3, (n, m, 2)), 1)
    pred = gt[:, None] + rng.normal(0, 2, (n, k, m, 2))
    r = compute_metrics(pred, gt, logp=rng.normal(size=(n, k)))
    ade = np.stack([av2_metrics.compute_ade(pred[i], gt[i]) for i in range(n)])
    fde = np.stack([av2_metrics.compute_fde(pred[i], gt[i]) for i in range(n)])
    assert r["min_ade"] == pytest.approx(ade.min(1).mean(), rel=1e-5)
    assert r["avg_ade"] == pytest.approx(ade.mean(), rel=1e-5)
    assert r["min_fde"] == pytest.approx(fde.min(1).mean(), rel=1e-5)
    assert r["avg_fde"] == pytest.approx(fde.mean(), rel=1e-5)


def test_chunking_and_threads_do_not_change_results():
    rng = np.random.default_rng(2)
    gt = np.cumsum(rng.uniform(0, 1, (37, 64, 2)), 1)
    pred = gt[:, None] + rng.normal(0, 1, (37, 3, 64, 2))
    a = compute_metrics(pred, gt, chunk=5, workers=2)
    b = compute_metrics(pred, gt, chunk=4096, workers=1)
    for key in a:
        assert a[key] == pytest.approx(b[key], rel=1e-9, nan_ok=True)


@settings(max_examples=30, deadline=None)
@given(st.integers(1, 5), st.integers(1, 6), st.integers(2, 16), st.integers(0, 2**31 - 1))
def test_properties(n, k, m, seed):
    rng = np.random.default_rng(seed)
    gt = np.cumsum(rng.uniform(-1, 2, (n, m, 2)), 1)
    pred = gt[:, None] + rng.normal(0, 3, (n, k, m, 2))
    logp = rng.normal(size=(n, k))
    r = compute_metrics(pred, gt, logp=logp, dt=0.1)
    assert r["min_ade"] <= r["avg_ade"] + 1e-9 and r["min_fde"] <= r["avg_fde"] + 1e-9
    assert r["min_ade"] <= r["ml_ade"] + 1e-9
    perm = rng.permutation(k)
    r2 = compute_metrics(pred[:, perm], gt, logp=logp[:, perm])
    for key in r:
        assert r[key] == pytest.approx(r2[key], rel=1e-6, abs=1e-6, nan_ok=True)
    assert compute_metrics(np.repeat(gt[:, None], k, 1), gt)["corner"] == pytest.approx(0.0, abs=1e-5)
