import numpy as np
import pytest

from admemo.sim.world import WorldConfig, scenario_to_clip, simulate

SEEDS = range(60)


@pytest.fixture(scope="module")
def scenarios():
    return [simulate(s) for s in SEEDS]


def test_deterministic():
    a, b = simulate(7), simulate(7)
    np.testing.assert_array_equal(a.xy_m, b.xy_m)
    assert a.arrived_s == b.arrived_s and a.granted_s == b.granted_s
    assert not np.array_equal(simulate(8).xy_m[0, :50], a.xy_m[0, :50])


def test_right_of_way_follows_arrival_order_and_ties_go_right(scenarios):
    tie = WorldConfig().tie_s
    n_pairs = n_ties = 0
    for sc in scenarios:
        got = [(i, a, g) for i, (a, g) in enumerate(zip(sc.arrived_s, sc.granted_s)) if a is not None and g is not None]
        for i, ai, gi in got:
            for j, aj, gj in got:
                if i != j and ai < aj - tie:  # clearly earlier: goes no later
                    n_pairs += 1
                    assert gi <= gj + 1e-9, (sc.seed, sc.ids[i], sc.ids[j])
        first = sorted(got, key=lambda r: r[1])
        if len(first) >= 2 and (len(first) == 2 or first[2][1] - first[0][1] > tie):
            (i, ai, gi), (j, aj, gj) = first[:2]  # the two earliest, nobody else in their tie window
            if aj - ai <= tie and gi > aj:
                n_ties += 1
                right_of = lambda a, b: sc.approach[b] == (sc.approach[a] + 1) % 4  # noqa: E731
                if right_of(i, j):
                    assert gj <= gi, (sc.seed, "tie must go to the right")
                elif right_of(j, i):
                    assert gi <= gj, (sc.seed, "tie must go to the right")
    assert n_pairs > 20 and n_ties >= 1


def _obb_overlap(c1, y1, s1, c2, y2, s2):
    """Separating-axis test for two oriented rectangles (centre, yaw, (l, w))."""
    def axes(y):
        return [np.array([np.cos(y), np.sin(y)]), np.array([-np.sin(y), np.cos(y)])]
    def corners(c, y, s):
        a, b = axes(y)
        return np.array([c + sx * s[0] / 2 * a + sy * s[1] / 2 * b for sx in (1, -1) for sy in (1, -1)])
    p1, p2 = corners(c1, y1, s1), corners(c2, y2, s2)
    for ax in axes(y1) + axes(y2):
        a, b = p1 @ ax, p2 @ ax
        if a.max() < b.min() or b.max() < a.min():
            return False
    return True


def test_no_two_vehicles_overlap(scenarios):
    checked = 0
    for sc in scenarios:
        V, T = sc.valid.shape
        for k in range(0, T, 2):
            on = np.flatnonzero(sc.valid[:, k])
            for a in range(len(on)):
                for b in range(a + 1, len(on)):
                    i, j = on[a], on[b]
                    if np.linalg.norm(sc.xy_m[i, k] - sc.xy_m[j, k]) > 8:
                        continue
                    checked += 1
                    assert not _obb_overlap(sc.xy_m[i, k], sc.yaw_rad[i, k], sc.size_lwh_m[i, :2],
                                            sc.xy_m[j, k], sc.yaw_rad[j, k], sc.size_lwh_m[j, :2]), (sc.seed, k, sc.ids[i], sc.ids[j])
    assert checked > 100


def test_every_vehicle_stops_fully_at_its_line(scenarios):
    for sc in scenarios:
        for i, a in enumerate(sc.arrived_s):
            if a is not None and a >= 0:
                k = int(round(a / 0.1))
                assert sc.speed_mps[i, k] < 0.1
        assert sc.speed_mps[0].min() < 0.1  # the ego stops
        assert sc.speed_mps.max() < 13.0


def test_asked_vehicles_arrive_where_placed(scenarios):
    """Asked vehicles stop earlier / within 0.3 s / later than the ego by the configured offsets (the
    solo pre-simulation places arrivals exactly, up to the 0.1 s step of spawning and stop detection)."""
    cfg, tol = WorldConfig(), 0.21
    seen = {"earlier": 0, "tie": 0, "later": 0}
    for sc in scenarios:
        e = sc.stop_s[0]
        assert e is not None and sc.asked[0] is False
        for a, s in zip(sc.asked[1:], sc.stop_s[1:]):
            if not a or s is None:
                continue
            d = s - e
            if -cfg.earlier_s[1] - tol <= d <= -cfg.earlier_s[0] + tol:
                seen["earlier"] += 1
            elif abs(d) <= cfg.tie_offset_s + tol:
                seen["tie"] += 1
            elif cfg.later_s[0] - tol <= d <= cfg.later_s[1] + tol:
                seen["later"] += 1
            else:
                raise AssertionError((sc.seed, d))
    assert min(seen.values()) >= 8, seen


def test_clip_cut_keeps_asked_arrivals_inside(scenarios):
    """The clip starts 2.5-4 s before the first asked / ego stop and its VQA frame comes >= 0.8 s after
    the last one and 0.4-1.6 s (or more) after the ego departs."""
    cfg = WorldConfig()
    for sc in scenarios:
        stops = [s for a, s, i in zip(sc.asked, sc.stop_s, sc.ids) if (a or i == "ego") and s is not None]
        assert cfg.lead_in_s[0] - 0.11 <= min(stops) <= cfg.lead_in_s[1] + 0.11, (sc.seed, min(stops))
        t_vqa = sc.t_s[sc.end_index]
        assert t_vqa >= max(stops) + cfg.end_after_arrival_s - 1e-6, sc.seed
        assert t_vqa >= sc.granted_s[0] + cfg.end_after_ego_go_s[0], sc.seed


def test_scenario_to_clip_is_valid_and_long_enough():
    sc = simulate(3)
    clip = scenario_to_clip(sc, "c").validate()
    assert clip.num_t >= sc.end_index + 65
