"""Closed-loop episodes with scripted drivers whose outcome is known."""

import numpy as np
import pytest

from admemo.closedloop.episode import EpisodeLog, ScriptedDriver, integrate, run_episodes
from admemo.closedloop.memory import causal_entry
from admemo.closedloop.metrics import entry_index, episode_metrics
from admemo.closedloop.scripted import expert_replay, rolling, stop_then_go
from admemo.closedloop.world import ClosedLoopWorld
from admemo.sim.world import WorldConfig, simulate
from admemo.trajectory.action_space import UnicycleActionSpace

CFG = WorldConfig()


@pytest.fixture(scope="module")
def scenarios():
    return {s: simulate(s, CFG) for s in (1, 2, 17)}


def test_replay_reaches_the_logged_state(scenarios):
    sc = scenarios[2]
    w = ClosedLoopWorld(sc, CFG, handover=15)
    a = w.arrays()
    assert a["ego_xy"].shape == (16, 2)
    assert np.abs(a["ego_xy"] - sc.xy_m[0, :16]).max() < 1e-9
    ids = list(sc.ids[1:])
    for j, vid in enumerate(w.ids):
        if vid in ids:
            i = ids.index(vid) + 1
            assert np.array_equal(a["valid"][j], sc.valid[i, :16])
            assert np.abs(np.where(a["valid"][j, :, None], a["xy"][j] - sc.xy_m[i, :16], 0)).max() < 1e-9


def test_integrate_is_the_action_space_integrator():
    A = UnicycleActionSpace(stride=1, n_bins=1000)
    rng = np.random.default_rng(0)
    act = np.stack([rng.uniform(-3, 3, 64), rng.uniform(-0.1, 0.1, 64)], 1)
    ref = A.action_to_traj(act, 4.0)[:4]
    P, H, S = integrate(act, 1, np.zeros(2), 0.0, 4.0)
    assert np.allclose(P, ref, atol=1e-12)
    assert np.allclose(S, np.maximum.accumulate(np.zeros(4)) + np.maximum(4.0 + np.cumsum(act[:4, 0]) * 0.1, 0))
    # from a rotated, shifted pose: the same path rotated
    P2, H2, _ = integrate(act, 1, np.array([3.0, -1.0]), np.pi / 2, 4.0)
    assert np.allclose(P2, np.stack([3.0 - ref[:, 1], -1.0 + ref[:, 0]], 1), atol=1e-12)
    assert np.allclose(H2 - np.pi / 2, H)


def test_expert_replay_non_reactive_has_no_infraction(scenarios):
    logs = run_episodes(ScriptedDriver(expert_replay), list(scenarios.values()), CFG, reactive=False)
    for log in logs:
        m = episode_metrics(log)
        assert np.abs(log.ego_xy - log.expert_xy).max() < 0.01  # quantisation only
        assert m["stop_infraction"] == 0 and m["stop_completed"] == 1
        assert m["row_violation"] == 0 and m["collision"] == 0
        assert m["progress"] > 0.999 and m["stuck"] == 0
        assert m["time_to_clear_s"] == pytest.approx(m["expert_time_to_clear_s"])
        assert m["decode_failures"] == 0


def test_rolling_through_is_a_stop_infraction(scenarios):
    logs = run_episodes(ScriptedDriver(rolling(6.0)), [scenarios[1], scenarios[17]], CFG)
    for log in logs:
        m = episode_metrics(log)
        assert m["stop_infraction"] == 1 and m["stop_completed"] == 0
        assert log.ego_speed[log.start:].min() > 3.0  # never near a stop (accelerates from the hand-over speed)
    # scenario 17: car3 waits at its line when the rolling ego enters the box
    assert episode_metrics(logs[1])["row_offenders"] == ["car3"]


def test_going_out_of_turn_is_a_right_of_way_violation(scenarios):
    sc = scenarios[17]
    # in the log the ego waits for car2, which arrived earlier (simulator truth)
    i = sc.ids.index("car2")
    assert sc.arrived_s[i] < sc.arrived_s[0] and sc.granted_s[i] > sc.arrived_s[0]
    log = run_episodes(ScriptedDriver(stop_then_go(0.5)), [sc], CFG)[0]
    m = episode_metrics(log)
    assert m["stop_infraction"] == 0 and m["stop_completed"] == 1  # it did stop ...
    assert m["row_violation"] == 1 and "car2" in m["row_offenders"]  # ... but went before car2
    # the expert on the same scenario, reactive, takes its turn
    m_exp = episode_metrics(run_episodes(ScriptedDriver(expert_replay), [sc], CFG)[0])
    assert m_exp["row_violation"] == 0


def test_others_react_to_a_stopped_ego(scenarios):
    """An ego that stops at its line and never goes holds its turn: in scenario 17 car1 (left turn across
    the ego's path, arrived after the ego) never enters the box in the reactive run; replaying the log
    (non-reactive) it does. The ego itself never clears: "stuck"."""
    sc = scenarios[17]
    out = {}
    for reactive in (True, False):
        log = run_episodes(ScriptedDriver(stop_then_go(None)), [sc], CFG, reactive=reactive)[0]
        m = episode_metrics(log)
        assert m["cleared"] == 0 and m["stuck"] == 1 and m["collision"] == 0 and m["progress"] < 0.5
        j = log.ids.index("car1")
        out[reactive] = entry_index(log.xy[j], log.yaw[j], log.lw[j, 0], log.box_half_m, log.valid[j])
    assert out[True] == -1 and out[False] > 0


def test_episode_log_round_trip_and_causal_memory(scenarios):
    log = run_episodes(ScriptedDriver(expert_replay, memory_fn=lambda o: "ego approaches"), [scenarios[1]], CFG)[0]
    back = EpisodeLog.from_dict(log.to_dict())
    assert episode_metrics(back) == episode_metrics(log)
    assert all(r["memory"] == "ego approaches" for r in log.keyframes)
    assert log.keyframes[1]["memory_prompt"] == ["ego approaches"]
    # the causal reference entry at the end of the ego's stop says the ego waits (or starts moving)
    w = ClosedLoopWorld(scenarios[1], CFG, handover=15, reactive=False)
    while w.k < 15 + 40:
        k = w.k + 1
        w.advance(scenarios[1].xy_m[0, k], scenarios[1].yaw_rad[0, k], scenarios[1].speed_mps[0, k])
    entries = [causal_entry(w, k) for k in range(19, w.k + 1, 4)]
    assert any(e.startswith("ego arrives") for e in entries) and any(e.startswith("ego waits") for e in entries)
    assert all(not e.startswith("ego almost arrives") for e in entries)  # needs the future: never written on the fly
