"""Longitudinal dynamics shared by both simulated worlds: the state along a path, IDM, the integrator.

Both worlds move their road users the same way: along a lane path (:class:`admemo.sim.geometry.Path`) at
arc length ``s`` (m) with speed ``v`` (m/s), one 10 Hz step at a time. This module defines that once,
separate from the worlds (which decide *what* acceleration a driver asks for):

- :class:`PathState`: the kinematic state and the driver's longitudinal parameters, the base of the
  all-way-stop world's :class:`~admemo.sim.world.Vehicle` and the general world's
  :class:`~admemo.sim.general.agents.Mover`;
- :func:`idm`: the Intelligent Driver Model acceleration (Treiber, Hennecke & Helbing 2000);
- :func:`stop_acc`: a constant-deceleration stop before a line (stop line, yield point, red light);
- :func:`integrate`: one step of the state under an acceleration (clipped, no reversing, stops end at rest).

Units: m, m/s, m/s^2, s.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from admemo.sim.geometry import Path

MAX_BRAKE_MPS2 = 8.0
"""Hardest braking the integrator allows, m/s^2 (accelerations are clipped to [-8, a_max])."""
REST_MPS = 0.05
"""Braking below this speed (m/s) ends the step at rest (a stop ends at 0, not in an asymptotic crawl)."""


@dataclass(kw_only=True)
class PathState:
    """A road user moving along ``path``: its box, its state and its longitudinal driver parameters.

    ``size_lwh``: box length, width, height (3,), m (the front is at ``s + length / 2``). ``s``: arc length
    of the box centre along the path, m; ``v``: speed along the path, m/s (never negative). ``v_des``: desired
    (IDM ``v0``, cruise) speed, m/s; ``a_max``: maximum acceleration (IDM ``a``, also the integrator's upper
    clip), m/s^2; ``b_comf``: comfortable deceleration (IDM ``b``), m/s^2.

    Keyword-only fields, so that each world's subclass keeps its own positional fields first.
    """

    path: Path
    size_lwh: np.ndarray
    v_des: float = 10.0
    a_max: float = 2.5
    b_comf: float = 2.5
    s: float = 0.0
    v: float = 0.0

    def free_acc(self) -> float:
        """IDM acceleration on a free road (no leader, m/s^2)."""
        return idm(self.v, 1e3, 0.0, self.v_des, self.a_max, self.b_comf)

    def follow_acc(self, gap_m: float, v_lead: float) -> float:
        """IDM acceleration behind a leader ``gap_m`` m ahead (bumper to bumper) driving at ``v_lead`` m/s."""
        return idm(self.v, gap_m, self.v - v_lead, self.v_des, self.a_max, self.b_comf)


def idm(v: float, gap: float, dv: float, v0: float, a: float, b: float, s0: float = 2.0, headway: float = 1.2) -> float:
    """Intelligent Driver Model acceleration, m/s^2.

    ``a * (1 - (v / v0)^4 - (s* / gap)^2)`` with the desired gap ``s* = s0 + max(0, v T + v dv / (2 sqrt(a b)))``.
    ``v``: own speed m/s; ``gap``: bumper-to-bumper gap to the leader m (1e3 for a free road); ``dv``: own speed
    minus the leader's, m/s (approach rate); ``v0``: desired speed m/s; ``a``: maximum acceleration m/s^2;
    ``b``: comfortable deceleration m/s^2; ``s0``: jam distance m; ``headway``: time headway ``T`` s.
    Guards: ``v0`` is taken as at least 0.1 m/s and ``gap`` as at least 0.05 m (no division by zero).
    """
    s_star = s0 + max(0.0, v * headway + v * dv / (2 * np.sqrt(a * b)))
    return a * (1 - (v / max(v0, 0.1)) ** 4 - (s_star / max(gap, 0.05)) ** 2)


def stop_acc(v: float, gap_m: float, b_comf: float) -> float:
    """Acceleration (m/s^2) of a constant-deceleration stop 0.3 m before a line ``gap_m`` m ahead of the front
    at speed ``v`` m/s, begun once it needs 0.6 x ``b_comf`` (or the front is within 0.35 m of the line);
    ``+inf`` (no constraint) before that. Callers take the minimum with their IDM acceleration: IDM's own
    approach to a standing obstacle creeps for seconds at walking speed, which blurs the moment of arrival."""
    need = v * v / (2 * max(gap_m - 0.3, 0.01))
    if need >= 0.6 * b_comf or gap_m < 0.35:
        return -need
    return np.inf


def integrate(state: PathState, acc: float, dt: float) -> None:
    """Advance ``state`` (its ``s`` m and ``v`` m/s, in place) by ``dt`` s under acceleration ``acc`` m/s^2.

    ``acc`` is clipped to ``[-MAX_BRAKE_MPS2, state.a_max]``; the new speed is ``max(0, v + acc dt)`` (no
    reversing) and, when braking, a new speed below ``REST_MPS`` is 0; ``s`` moves by the mean of the old
    and new speeds times ``dt`` (exact for constant acceleration until the stop)."""
    acc = float(np.clip(acc, -MAX_BRAKE_MPS2, state.a_max))
    v_new = max(0.0, state.v + acc * dt)
    if acc < 0 and v_new < REST_MPS:
        v_new = 0.0
    state.s += 0.5 * (state.v + v_new) * dt
    state.v = v_new
