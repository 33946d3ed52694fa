"""The vectorised metrics agree with the independent per-keyframe loop on stop-heavy data."""

import numpy as np
import pytest

from admemo.metrics import compute_metrics
from tests.metrics.loop_reference import reference_metrics


def synthetic_stop_data(n, k, seed):
    rng = np.random.default_rng(seed)
    m = 64
    out = []
    for _ in range(n * (k + 1)):
        v0, t_stop, dur = rng.uniform(2, 12), rng.integers(0, 50), rng.integers(0, 40)
        sp = np.full(m, v0)
        sp[t_stop : t_stop + dur] = rng.uniform(0, 0.6)
        sp[t_stop + dur :] = rng.uniform(1, 6)
        yaw = np.cumsum(rng.normal(0, 0.02, m))
        out.append(np.cumsum(np.stack([sp * np.cos(yaw), sp * np.sin(yaw)], 1) * 0.1, 0))
    a = np.array(out).reshape(n, k + 1, m, 2)
    return a[:, 1:], a[:, 0], rng.normal(size=(n, k))


@pytest.mark.parametrize("seed", [0, 1])
def test_vectorised_equals_reference(seed):
    pred, gt, logp = synthetic_stop_data(60, 4, seed)
    fast, ref = compute_metrics(pred, gt, logp), reference_metrics(pred, gt, logp)
    assert np.isfinite(ref["stop_sr"])
    for key, v in ref.items():
        assert fast[key] == pytest.approx(v, rel=1e-4, abs=1e-4), key
