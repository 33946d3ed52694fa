"""Box corners, finite-difference speeds and stop rules against hand computations."""

import numpy as np
import pytest

from admemo.geometry import (CURATION, METRICS, StopRule, box_corner_offsets, box_corners_2d, box_corners_3d,
                             first_stop, speeds_from_waypoints, stop_runs, track_speeds)


def test_box_corners_2d_order_and_rotation():
    # heading +90 deg: the box's front points to +y, its left side to -x
    c = box_corners_2d([1.0, 2.0], np.pi / 2, 4.0, 2.0)
    np.testing.assert_allclose(c, [[0, 4], [2, 4], [2, 0], [0, 0]], atol=1e-12)  # FL, FR, RR, RL
    np.testing.assert_allclose(box_corner_offsets(4.0, 2.0), [[2, 1], [2, -1], [-2, -1], [-2, 1]])
    batch = box_corners_2d(np.zeros((3, 5, 2)), np.zeros((3, 5)), 4.8, 2.0)
    assert batch.shape == (3, 5, 4, 2)


def test_box_corners_3d_bottom_then_top():
    c = box_corners_3d([0.0, 0.0], 0.0, (4.0, 2.0, 1.5), z_bottom_m=0.25)
    assert c.shape == (8, 3)
    np.testing.assert_allclose(c[:4, :2], c[4:, :2])
    np.testing.assert_allclose(c[:4, 2], 0.25) and np.testing.assert_allclose(c[4:, 2], 1.75)
    zb = box_corners_3d(np.zeros((2, 2)), np.zeros(2), (4.0, 2.0, 1.0), np.array([0.0, 1.0]))
    np.testing.assert_allclose(zb[1, :, 2], [1, 1, 1, 1, 2, 2, 2, 2])


def test_speed_conventions():
    w = np.array([[1.0, 0.0], [1.0, 0.0], [1.0, 0.3], [1.4, 0.6]])
    # waypoints: origin first -> |(1,0)-(0,0)|/0.1 = 10, 0, 3, 5
    np.testing.assert_allclose(speeds_from_waypoints(w), [10, 0, 3, 5])
    # tracks: backward differences, sample 0 repeats sample 1
    np.testing.assert_allclose(track_speeds(w), [0, 0, 3, 5])
    np.testing.assert_allclose(track_speeds(np.array([[0, 0, 0], [0.3, 0.4, 0.0]])), [5, 5])
    np.testing.assert_allclose(track_speeds(np.zeros((1, 2))), [0])
    assert track_speeds(np.zeros((3, 7, 2))).shape == (3, 7)


def test_rules_differ_exactly_where_the_appendices_do():
    v = np.array([1.0, 0.3, 0.3, 1.0, 0.45, 0.45, 0.45, 1.0, 0.5, 0.5, 1.0])
    assert stop_runs(v, CURATION) == [(1, 3)]  # <= 0.3 m/s
    assert stop_runs(v, METRICS) == [(1, 3), (4, 7)]  # < 0.5 m/s, and 0.5 itself is not slow
    assert stop_runs(v, StopRule(0.5, inclusive=True, min_duration_s=0.2)) == [(1, 3), (4, 7), (8, 10)]
    assert stop_runs(np.array([1.0, 0.1, 1.0]), METRICS) == []  # 0.1 s is no stop
    assert stop_runs(np.array([0.1, 0.1, 1.0, 0.0, 0.0]), METRICS) == [(0, 2), (3, 5)]  # runs at both ends
    valid = np.array([1, 1, 0, 1, 1], bool)
    assert stop_runs(np.zeros(5), METRICS, valid=valid) == [(0, 2), (3, 5)]  # an invalid sample breaks a run
    assert stop_runs(np.array([np.nan, np.nan, 0.0]), METRICS) == []  # NaN speed is not slow


def test_min_length_is_ceil_of_duration():
    assert METRICS.min_samples(0.1) == 2 and CURATION.min_samples(0.1) == 2  # 0.2 / 0.1 despite float rounding
    assert StopRule(0.5, False, 0.25).min_samples(0.1) == 3  # 2 samples = 0.2 s < 0.25 s
    assert StopRule(0.5, False, 0.2).min_samples(0.05) == 4  # 20 Hz
    assert StopRule(0.5, False, 0.0).min_samples(0.1) == 1
    assert stop_runs(np.array([1, 0, 0, 1, 0, 0, 0, 1.0]), StopRule(0.5, False, 0.25)) == [(4, 7)]


def test_first_stop_agrees_with_all_runs():
    rng = np.random.default_rng(0)
    v = np.where(rng.random((300, 40)) < 0.5, rng.uniform(0, 0.6, (300, 40)), 5.0)
    for rule in (CURATION, METRICS):
        s = first_stop(v, rule)
        for b in range(len(v)):
            runs = stop_runs(v[b], rule)
            assert s.found[b] == bool(runs)
            if runs:
                assert (s.start[b], s.end[b]) == runs[0] and s.to_horizon[b] == (runs[0][1] == 40)
            else:
                assert s.start[b] == s.end[b] == 40
    empty = first_stop(np.zeros((2, 0)), METRICS)
    assert not empty.found.any()
    with pytest.raises(ValueError, match="valid"):
        first_stop(np.zeros((2, 3)), METRICS, valid=np.ones((2, 2), bool))
