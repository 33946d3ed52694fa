"""Hand-computed stop/go metrics (App. B.1) on 10 Hz profiles."""

import numpy as np
import pytest

from admemo.geometry import METRICS
from admemo.metrics import compute_metrics, first_stop


def traj(speeds):
    """Waypoints (M, 2) along +x from per-step speeds (M,) at 10 Hz."""
    return np.stack([np.cumsum(np.asarray(speeds, float) * 0.1), np.zeros(len(speeds))], 1)


def profile(move1=10, stop=20, v1=10.0, v2=5.0, m=64):
    """Moving at v1 for move1 samples, then stopped for `stop` samples, then v2."""
    return np.r_[np.full(move1, v1), np.zeros(stop), np.full(m - move1 - stop, v2)][:m]


GT = traj(profile())  # stop from 1.0 s to 3.0 s at x = 10 m, duration 2.0 s


def metrics_of(preds, gt=GT):
    return compute_metrics(np.stack([traj(p) if np.ndim(p) == 1 else p for p in preds])[None], gt[None])


def test_first_stop_runs():
    s = first_stop(np.array([[1, 0.1, 1, 0.1, 0.1, 1.0], [0, 0, 0, 0, 0, 0], [1, 1, 1, 1, 1, 1]]), METRICS)
    assert s.found.tolist() == [True, True, False]
    assert s.start.tolist() == [3, 0, 6] and s.end.tolist() == [5, 6, 6]  # single 0.1 s dip is no stop
    assert s.to_horizon.tolist() == [False, True, False]
    np.testing.assert_allclose(s.duration_s(0.1), [0.2, 0.6, 0.0])


def test_identical_prediction_is_perfect():
    r = metrics_of([profile()])
    assert (r["stop_sr"], r["go_sr"], r["roll"], r["d_pos"], r["d_dur"]) == (1.0, 1.0, 0.0, 0.0, 0.0)


def test_late_stop_fails_and_errors_are_measured():
    r = metrics_of([profile(move1=20)])  # stops at 2.0 s at x = 20 m, goes at 4.0 s
    assert r["stop_sr"] == 0.0 and r["go_sr"] == 0.0 and r["roll"] == 0.0
    assert r["d_pos"] == pytest.approx(10.0) and r["d_dur"] == pytest.approx(0.0)


def test_stop_window_is_asymmetric():
    # window [t - 2 eps, t + eps] = [-0.4, 1.7] s; stop at 0.5 s ok, 1.7 s ok, 1.8 s not
    assert metrics_of([profile(move1=5, stop=25)])["stop_sr"] == 1.0
    assert metrics_of([profile(move1=17, stop=13)])["stop_sr"] == 1.0
    assert metrics_of([profile(move1=18, stop=12)])["stop_sr"] == 0.0


def test_go_window():
    # GT goes at 3.0 s; early/late 0.7 s
    assert metrics_of([profile(move1=10, stop=27)])["go_sr"] == 1.0  # 3.7 s
    assert metrics_of([profile(move1=10, stop=28)])["go_sr"] == 0.0  # 3.8 s
    assert metrics_of([profile(move1=10, stop=13)])["go_sr"] == 1.0  # 2.3 s
    assert metrics_of([profile(move1=10, stop=12)])["go_sr"] == 0.0  # 2.2 s


def test_prediction_never_stops_is_roll_through():
    r = metrics_of([np.full(64, 10.0)])
    assert r["roll"] == 1.0 and r["stop_sr"] == 0.0 and r["go_sr"] == 0.0
    assert r["d_pos"] == pytest.approx(64.0 - 10.0)  # final waypoint vs GT stop position
    assert r["d_dur"] == pytest.approx(2.0)  # predicted duration 0


def test_rates_are_over_rollouts():
    r = metrics_of([profile(), np.full(64, 10.0), profile(move1=20), profile()])
    assert r["stop_sr"] == pytest.approx(0.5) and r["roll"] == pytest.approx(0.25)


def test_no_ground_truth_stop_gives_nan():
    r = metrics_of([profile()], gt=traj(np.full(64, 8.0)))
    for key in ("stop_sr", "go_sr", "roll", "d_pos", "d_dur"):
        assert np.isnan(r[key]), key
    assert np.isfinite(r["avg_ade"])


def test_stop_at_very_start_is_not_eligible():
    r = metrics_of([profile()], gt=traj(profile(move1=0, stop=30)))
    assert np.isnan(r["stop_sr"])


def test_ground_truth_stopped_to_horizon():
    gt = traj(profile(move1=10, stop=54))
    r = metrics_of([profile(move1=10, stop=54), profile(move1=12, stop=52), profile(move1=10, stop=30)], gt=gt)
    assert r["go_sr"] == pytest.approx(2 / 3)  # the two that stay stopped succeed, the one that departs fails
    assert r["stop_sr"] == 1.0
    assert r["d_dur"] == pytest.approx((0 + 0.2 + 2.4) / 3)


def test_speed_from_origin_counts_first_step():
    # a prediction that starts stopped at t0 has a stop starting at 0 s: inside [-0.4, 1.7]
    assert metrics_of([np.r_[np.zeros(30), np.full(34, 5.0)]])["stop_sr"] == 1.0


def test_waiting_phase_scores_the_departure_of_an_ego_at_rest():
    from admemo.metrics import MetricsConfig
    waiting = MetricsConfig(stop_phase="waiting")
    gt = traj(np.r_[np.zeros(20), np.full(44, 5.0)])  # at rest at t0, departs at 2.0 s
    on_time, late, early_go = (traj(np.r_[np.zeros(n), np.full(64 - n, 5.0)]) for n in (23, 30, 1))
    r = compute_metrics(np.stack([on_time, late, early_go])[None], gt[None], config=waiting)
    assert r["go_sr"] == pytest.approx(1 / 3)  # only 0.3 s late is within eps_late = 0.7 s; 0.1 s of rest is no stop
    assert r["d_dur"] == pytest.approx((0.3 + 1.0 + 2.0) / 3)  # a prediction without a stop has duration 0
    # the paper's keyframes ("ahead"): a stop that starts at t0 is not eligible
    assert np.isnan(compute_metrics(on_time[None, None], gt[None])["go_sr"])
    # and a keyframe before the stop is not eligible for "waiting"
    assert np.isnan(compute_metrics(GT[None, None], GT[None], config=waiting)["go_sr"])
    with pytest.raises(ValueError, match="stop_phase"):
        MetricsConfig(stop_phase="during")
