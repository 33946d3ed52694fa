"""admemo.sim.dynamics: IDM against Treiber's formula, the line stop, the integrator step by hand."""

import math

import numpy as np
import pytest

from admemo.sim.dynamics import MAX_BRAKE_MPS2, REST_MPS, PathState, idm, integrate, stop_acc
from admemo.sim.geometry import Path


def treiber(v, gap, dv, v0, a, b, s0, T):
    """Treiber's IDM: a (1 - (v/v0)^4 - (s*/s)^2), s* = s0 + v T + v dv / (2 sqrt(a b))."""
    s_star = s0 + v * T + v * dv / (2 * math.sqrt(a * b))
    return a * (1 - (v / v0) ** 4 - (s_star / gap) ** 2)


@pytest.mark.parametrize("v,gap,dv,v0,a,b,s0,T", [
    (10.0, 30.0, 2.0, 15.0, 1.5, 2.0, 2.0, 1.2),  # closing in on a slower leader
    (5.0, 12.0, -1.0, 10.0, 2.5, 2.5, 2.0, 1.2),  # the leader pulls away
    (0.0, 20.0, 0.0, 12.0, 2.0, 3.0, 2.0, 1.2),  # at rest behind a standing car
    (13.0, 1e3, 0.0, 13.0, 2.0, 2.0, 2.0, 1.2),  # free road at the desired speed: ~0
])
def test_idm_is_treibers_formula(v, gap, dv, v0, a, b, s0, T):
    assert idm(v, gap, dv, v0, a, b, s0, T) == pytest.approx(treiber(v, gap, dv, v0, a, b, s0, T), rel=1e-12, abs=1e-12)


def test_idm_hand_values():
    # v=10, v0=20, a=1, b=1, s0=2, T=1, gap=20, dv=2: s* = 2 + 10 + 10*2/2 = 22; 1 - 1/16 - (22/20)^2 = -0.2725
    assert idm(10.0, 20.0, 2.0, 20.0, 1.0, 1.0, 2.0, 1.0) == pytest.approx(-0.2725, abs=1e-12)
    # free road from rest: full acceleration a (s* = s0 = 2 m against a 1 km gap)
    assert idm(0.0, 1e3, 0.0, 10.0, 2.0, 2.0) == pytest.approx(2.0 * (1 - (2.0 / 1e3) ** 2))
    # the defaults are s0 = 2 m, T = 1.2 s
    assert idm(8.0, 25.0, 1.0, 12.0, 1.5, 2.5) == idm(8.0, 25.0, 1.0, 12.0, 1.5, 2.5, 2.0, 1.2)


def test_idm_guards():
    # a leader pulling away fast cannot make s* smaller than s0 (the dynamic term is clipped at 0)
    assert idm(5.0, 10.0, -50.0, 10.0, 1.0, 1.0) == pytest.approx(1.0 * (1 - 0.5 ** 4 - (2.0 / 10.0) ** 2))
    # gap and v0 are floored (0.05 m, 0.1 m/s): finite, hard braking
    assert np.isfinite(idm(3.0, 0.0, 3.0, 0.0, 2.0, 2.0)) and idm(3.0, 0.0, 3.0, 0.0, 2.0, 2.0) < -1e3


def test_stop_acc():
    # 10 m/s, line 20.3 m ahead: stop 0.3 m before it needs 100 / 40 = 2.5 m/s^2 >= 0.6 * 3
    assert stop_acc(10.0, 20.3, 3.0) == pytest.approx(-2.5)
    # far away (needs 0.5 m/s^2 < 0.6 * 3): no constraint yet
    assert stop_acc(10.0, 100.3, 3.0) == np.inf
    # at the line: stop now, whatever the speed
    assert stop_acc(0.5, 0.3, 3.0) == pytest.approx(-0.25 / 0.02)


def _state(v, a_max=2.0, s=0.0):
    path = Path(np.array([[0.0, 0.0], [100.0, 0.0]]), np.inf, np.inf, np.inf)
    return PathState(path=path, size_lwh=np.array([4.5, 1.9, 1.5]), a_max=a_max, s=s, v=v)


def test_integrate_hand_step():
    st = _state(10.0, s=5.0)
    integrate(st, 1.0, 0.1)  # v 10 -> 10.1, s += (10 + 10.1) / 2 * 0.1
    assert st.v == pytest.approx(10.1) and st.s == pytest.approx(5.0 + 1.005)
    st = _state(10.0)
    integrate(st, -3.0, 0.1)  # v 10 -> 9.7, s += 0.985
    assert st.v == pytest.approx(9.7) and st.s == pytest.approx(0.985)


def test_integrate_clips_the_acceleration():
    st = _state(10.0, a_max=2.0)
    integrate(st, 5.0, 0.1)  # clipped to a_max = 2
    assert st.v == pytest.approx(10.2) and st.s == pytest.approx(1.01)
    st = _state(10.0)
    integrate(st, -100.0, 0.1)  # clipped to -8
    assert MAX_BRAKE_MPS2 == 8.0 and st.v == pytest.approx(9.2) and st.s == pytest.approx(0.96)


def test_integrate_ends_a_stop_at_rest_and_never_reverses():
    st = _state(0.3)
    integrate(st, -8.0, 0.1)  # 0.3 - 0.8 < 0: rest, not reverse; s moves by the mean speed 0.15 m/s
    assert st.v == 0.0 and st.s == pytest.approx(0.015)
    st = _state(0.1)
    integrate(st, -0.6, 0.1)  # 0.1 -> 0.04 < REST_MPS while braking: snapped to 0
    assert REST_MPS == 0.05 and st.v == 0.0 and st.s == pytest.approx(0.005)
    st = _state(0.0)
    integrate(st, -2.0, 0.1)  # braking at rest: stays put
    assert st.v == 0.0 and st.s == 0.0
    st = _state(0.0)
    integrate(st, 0.3, 0.1)  # pulling away slowly: 0.03 m/s is kept (the snap is for braking only)
    assert st.v == pytest.approx(0.03) and st.s == pytest.approx(0.0015)


def test_path_state_idm_helpers():
    st = _state(8.0)
    st.v_des, st.b_comf = 12.0, 2.5
    assert st.free_acc() == idm(8.0, 1e3, 0.0, 12.0, 2.0, 2.5)
    assert st.follow_acc(15.0, 6.0) == idm(8.0, 15.0, 2.0, 12.0, 2.0, 2.5)
