"""Closed-loop metrics against hand computations."""

import numpy as np
import pytest

from admemo.closedloop import metrics as M


def test_sat_overlap_and_separation():
    lw = np.array([4.0, 2.0])
    # axis-aligned: centres 3.9 m apart along x overlap (half lengths 2 + 2), 4.1 m apart do not
    assert M.obb_overlap([0, 0], 0.0, lw, [3.9, 0], 0.0, lw)
    assert not M.obb_overlap([0, 0], 0.0, lw, [4.1, 0], 0.0, lw)
    # rotated 45 deg at (3.5, 0): its nearest corner reaches x = 3.5 - (2 + 1) / sqrt(2) = 1.379 < 2 -> overlap
    assert M.obb_overlap([0, 0], 0.0, lw, [3.5, 0], np.pi / 4, lw)
    # at (4.2, 0): 4.2 - 2.121 = 2.079 > 2 -> separated, although the axis-aligned bounding boxes overlap
    assert not M.obb_overlap([0, 0], 0.0, lw, [4.2, 0], np.pi / 4, lw)
    # a case only the rotated box's own axes separate: corner-to-corner diagonal miss
    assert not M.obb_overlap([0, 0], np.pi / 4, lw, [3.2, 3.2], np.pi / 4, lw)
    # broadcasting over (V, T)
    out = M.obb_overlap(np.zeros((1, 3, 2)), np.zeros((1, 3)), lw[None, None], np.array([[[1, 0], [5, 0], [0, 1.9]]]),
                        np.zeros((1, 3)), lw[None, None])
    assert out.tolist() == [[True, False, True]]


def _straight(speeds, y0=-20.0):
    """A track heading north (+y) along x = 1.75 with the given 10 Hz speeds, starting at y0."""
    v = np.asarray(speeds, float)
    y = y0 + np.concatenate([[0], np.cumsum(v[1:] * 0.1)])
    return np.stack([np.full(len(v), 1.75), y], 1), np.full(len(v), np.pi / 2), v


def test_stop_zone_geometry():
    c, yaw, lw = M.stop_zone(0, 3.5, 9.0, 3.0)
    assert np.allclose(c, [1.75, -10.5]) and np.isclose(yaw, np.pi / 2) and np.allclose(lw, [3.0, 3.5])
    c1, yaw1, _ = M.stop_zone(1, 3.5, 9.0, 3.0)  # east approach: rotated by 90 deg
    assert np.allclose(c1, [10.5, 1.75]) and np.isclose(yaw1, np.pi)


def test_running_stop_as_carla():
    zone = M.stop_zone(0, 3.5, 9.0)  # zone y in [-12, -9]
    xy, yaw, v = _straight(np.full(200, 5.0))  # never slows: rolls through
    r = M.stop_sign_infraction(xy, yaw, v, 4.5, zone)
    assert r["entered"] and r["infraction"] and not r["stopped"]
    # the front (centre + 2.25 m) first reaches y = -12 when the centre is at -14.25: y0 + 0.5 k >= -14.25
    k_in = int(np.ceil((-14.25 + 20) / 0.5))
    assert M.in_zone(xy[k_in - 1:k_in + 1], yaw[:2], 4.5, zone).tolist() == [False, True]
    # leaves when the centre passes y = -9 (no point from centre to front inside): first k with y > -9
    assert r["exit_index"] == int(np.floor((-9 + 20) / 0.5)) + 1
    # stops 0.3 m before the line (speed exactly 0 for 1 s), then goes: completed, no infraction
    prof = np.concatenate([np.full(30, 5.0), np.linspace(5, 0, 20), np.zeros(10), np.linspace(0, 5, 30)])
    xy, yaw, v = _straight(prof, y0=-9.3 - 2.25 - (np.sum(prof[1:50]) * 0.1))
    r = M.stop_sign_infraction(xy, yaw, v, 4.5, zone)
    assert r["stopped"] and not r["infraction"]
    # slowing to 0.15 m/s is not a stop (CARLA: < 0.1 m/s)
    r = M.stop_sign_infraction(xy, yaw, np.maximum(v, 0.15), 4.5, zone)
    assert r["infraction"]
    # never reaching the zone: nothing to judge
    assert M.stop_sign_infraction(xy[:5], yaw[:5], v[:5], 4.5, zone) == {"infraction": False, "entered": False,
                                                                         "stopped": False, "exit_index": -1}


def test_right_of_way_fcfs_and_ties():
    # ego (approach 0) arrived at sample 50, enters at 70; car A (approach 2) arrived at 40 (1 s earlier), enters at 80
    assert M.right_of_way_violation(0, 50, 70, [2], [40], [80]) == [0]
    # A already entered before the ego: no violation
    assert M.right_of_way_violation(0, 50, 70, [2], [40], [65]) == []
    # A arrived after the ego: the ego had precedence
    assert M.right_of_way_violation(0, 50, 70, [2], [60], [90]) == []
    # tie (0.3 s) with a vehicle on the right (approach 1) -> it has precedence; on the left (3) -> the ego has
    assert M.right_of_way_violation(0, 50, 70, [1], [53], [90]) == [0]
    assert M.right_of_way_violation(0, 50, 70, [3], [47], [90]) == []
    # exactly 0.5 s earlier is still a tie (right rule), 0.6 s earlier is precedence from any side
    assert M.right_of_way_violation(0, 50, 70, [3], [45], [90]) == []
    assert M.right_of_way_violation(0, 50, 70, [3], [44], [90]) == [0]
    # an ego that never stopped yields to anyone waiting; one that never enters violates nothing
    assert M.right_of_way_violation(0, -1, 70, [3], [60], [-1]) == [0]
    assert M.right_of_way_violation(0, 50, -1, [2], [40], [-1]) == []


def test_collision_at_fault_rules():
    lw = np.array([4.0, 2.0])
    T = 3
    ego_xy = np.array([[0.0, 0], [0.5, 0], [1.0, 0]])
    ego_yaw, ego_v = np.zeros(T), np.full(T, 5.0)
    # other ahead, stopped at x = 5: first contact at sample 2 (|5 - 1| = 4 <= 4); ego moving -> at fault
    xy = np.array([[[5.0, 0]] * T])
    col = M.collisions(ego_xy, ego_yaw, ego_v, lw, xy, np.zeros((1, T)), np.zeros((1, T)), lw[None], np.ones((1, T), bool))
    assert col == [{"agent": 0, "index": 2, "at_fault": True}]
    # the ego stopped -> not at fault
    col = M.collisions(ego_xy, ego_yaw, np.zeros(T), lw, xy, np.zeros((1, T)), np.zeros((1, T)), lw[None], np.ones((1, T), bool))
    assert col[0]["at_fault"] is False
    # a moving car from the side (90 deg from the rear axle): lateral, not at fault; invalid samples never collide
    side = np.array([[[1.0, 2.5]] * T])
    col = M.collisions(ego_xy, ego_yaw, ego_v, lw, side, np.full((1, T), -np.pi / 2), np.full((1, T), 3.0), lw[None],
                       np.ones((1, T), bool))
    assert col == [{"agent": 0, "index": 0, "at_fault": False}]
    assert M.collisions(ego_xy, ego_yaw, ego_v, lw, side, np.zeros((1, T)), np.ones((1, T)), lw[None],
                        np.zeros((1, T), bool)) == []


def test_ttc_constant_velocity_projection():
    lw = np.array([4.0, 2.0])
    ego_xy, ego_yaw, ego_v = np.array([[0.0, 0]]), np.zeros(1), np.array([10.0])
    # stopped car ahead: gap between boxes d - 4; contact within 0.9 s at 10 m/s iff d - 4 <= 9
    for d, hit in ((12.9, True), (13.1, False)):
        out = M.ttc_violations(ego_xy, ego_yaw, ego_v, lw, np.array([[[d, 0]]]), np.zeros((1, 1)), np.zeros((1, 1)),
                               lw[None], np.ones((1, 1), bool))
        assert bool(out[0]) is hit
    # a car behind closing in does not count (nuPlan ignores agents behind); a stopped ego never violates
    assert not M.ttc_violations(ego_xy, ego_yaw, ego_v, lw, np.array([[[-6.0, 0]]]), np.zeros((1, 1)),
                                np.array([[20.0]]), lw[None], np.ones((1, 1), bool))[0]
    assert not M.ttc_violations(ego_xy, ego_yaw, np.zeros(1), lw, np.array([[[5.0, 0]]]), np.zeros((1, 1)),
                                np.zeros((1, 1)), lw[None], np.ones((1, 1), bool))[0]


def test_progress_clear_and_comfort():
    route = np.stack([np.zeros(101), np.linspace(0, 50, 101)], 1)
    assert M.progress_ratio(route[[0, 40]], route) == pytest.approx(20 / 50)
    assert M.progress_ratio(route[[0, 100]] + [0.5, 0], route) == pytest.approx(1.0)
    assert M.progress_ratio(route[[10, 5]], route) == 0.0  # backwards: clipped
    assert M.progress_ratio(route[:1].repeat(3, 0), route[:3] * 0.01) == 1.0  # expert barely moves: 1
    # box |x|, |y| <= 5; ego 4 x 2 heading +y along x = 1.75 at 1 m/step: front enters when centre y >= -7;
    # the ego clears when its rear passes y = 5 (centre > 7)
    y = np.arange(-15.0, 15.0)
    xy = np.stack([np.full(len(y), 1.75), y], 1)
    k = M.clear_index(xy, np.full(len(y), np.pi / 2), np.array([4.0, 2.0]), 5.0)
    assert y[k] == 8.0
    assert M.clear_index(xy[:20], np.full(20, np.pi / 2), np.array([4.0, 2.0]), 5.0) == -1  # stuck inside
    # comfort: constant 2 m/s^2 straight -> lon accel 2.0 (in bounds), zero jerk; 3 m/s^2 -> out of bounds
    t = np.arange(40) * 0.1
    for a, ok in ((2.0, True), (3.0, False)):
        v = 1 + a * t
        xy = np.stack([np.cumsum(v) * 0.1, np.zeros(40)], 1)
        c = M.comfort(xy, np.zeros(40), v)
        assert c["max_lon_accel"] == pytest.approx(a) and c["max_abs_lon_jerk"] == pytest.approx(0, abs=1e-9)
        assert c["comfortable"] is ok
    # a circle at 10 m/s with yaw rate 0.5 rad/s: lateral acceleration 5 > 4.89 m/s^2
    c = M.comfort(np.zeros((40, 2)), 0.5 * t, np.full(40, 10.0))
    assert c["max_abs_yaw_rate"] == pytest.approx(0.5) and c["max_abs_lat_accel"] == pytest.approx(5.0)
    assert not c["comfortable"]


def test_composite_score_weights():
    assert M.composite_score(True, True, True, 1.0, True, True) == 1.0
    assert M.composite_score(True, True, True, 0.5, False, True) == pytest.approx((5 * 0.5 + 0 + 2) / 12)
    for bad in ((False, True, True), (True, False, True), (True, True, False)):
        assert M.composite_score(*bad, 1.0, True, True) == 0.0
    assert M.composite_score(True, True, True, 0.19, True, True) == 0.0  # not making progress


def test_savgol_derivative_equals_scipy():
    signal = pytest.importorskip("scipy.signal")
    rng = np.random.default_rng(0)
    y = np.cumsum(rng.normal(size=37))
    for w, p, d in ((5, 2, 1), (5, 2, 2), (7, 3, 1), (5, 2, 3), (3, 1, 1)):
        np.testing.assert_allclose(M.savgol_derivative(y, w, p, d, 0.1), signal.savgol_filter(y, w, p, d, 0.1),
                                   atol=1e-9, err_msg=str((w, p, d)))
    with pytest.raises(ValueError, match="odd window"):
        M.savgol_derivative(y[:3], 5, 2, 1, 0.1)
