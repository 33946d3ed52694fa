"""Agents of the general-scene world: movers on reference paths and traffic lights with states.

A :class:`Mover` (car, truck, cyclist, pedestrian; the ego too) moves along a lane path at arc
length ``s`` with speed ``v``, plus a lateral offset ``d(s)`` made of smooth steps (nudges, lane
changes, cut-ins): ``d(s) = base + sum_i delta_i * smooth((s - s_i) / L_i)``. Its pose is the path
pose shifted along the normal, heading the path heading plus ``atan(d'(s))``, so lateral motion is
kinematically consistent (bounded curvature, no sideways slip) even at low speed. Its longitudinal
state, IDM and the integrator (10 Hz, acceleration clipped to [-8, a_max], stops end at rest) are
:mod:`admemo.sim.dynamics`'s (:class:`~admemo.sim.dynamics.PathState`, its base), shared with the
all-way-stop world's vehicles.

A :class:`Light` is a static agent whose lamp follows a schedule of (start time s, state code into
:data:`admemo.schema.clip.AGENT_STATES`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from admemo.schema.clip import AGENT_STATES
from admemo.sim.dynamics import PathState, integrate

RED, YELLOW, GREEN = (AGENT_STATES.index(x) for x in ("red", "yellow", "green"))
SIZES = {"car": ((4.2, 5.0), (1.8, 2.0), (1.45, 1.8)), "truck": ((8.0, 11.0), (2.4, 2.6), (3.2, 3.8)),
         "cyclist": ((1.7, 1.9), (0.55, 0.7), (1.6, 1.8)), "pedestrian": ((0.45, 0.6), (0.45, 0.6), (1.6, 1.85))}
"""Box size ranges (length, width, height), m, per class."""
LIGHT_LWH = (0.45, 0.45, 1.2)
"""Traffic-light housing (depth, width, height), m; its centre is the light's ``xyz_m``."""


def sample_size(rng: np.random.Generator, cls: str) -> np.ndarray:
    return np.array([rng.uniform(*r) for r in SIZES[cls]])


def smooth(u):
    """C1 step 0 -> 1 on u in [0, 1] (cubic smoothstep); its derivative is 6u(1-u)."""
    u = np.clip(u, 0.0, 1.0)
    return u * u * (3 - 2 * u)


@dataclass
class Mover(PathState):
    """One moving (or parked) road user: its :class:`~admemo.sim.dynamics.PathState` (``path``, ``size_lwh``,
    arc length ``s`` m, speed ``v`` m/s, ``v_des`` (IDM) m/s, ``a_max``, ``b_comf`` m/s^2; keyword-only) plus:

    ``lat``: lateral steps (s_start m, length m, delta m; + = left of the path). ``spawn_t``: first time (s)
    it exists; ``gone_s``: retired past this arc length. ``parked``: never moves.
    """

    aid: str
    cls: str
    lat_base: float = 0.0
    lat: list = field(default_factory=list)
    spawn_t: float = 0.0
    gone_s: float = np.inf
    parked: bool = False
    active: bool = True
    rows: list = field(default_factory=list)  # (k, s, v, d, dd)

    def offset(self, s: float) -> tuple[float, float]:
        """Lateral offset d (m) and its slope dd/ds at arc length ``s``."""
        d, dd = self.lat_base, 0.0
        for s0, L, delta in self.lat:
            u = (s - s0) / L
            d += delta * float(smooth(u))
            if 0.0 < u < 1.0:
                dd += delta * 6 * u * (1 - u) / L
        return d, dd

    def xy(self, s: float | None = None) -> np.ndarray:
        """World position (2,) at arc length ``s`` (default: now)."""
        s = self.s if s is None else s
        p, h = self.path.pose(np.array(s))
        d, _ = self.offset(s)
        return p + d * np.array([-np.sin(h), np.cos(h)])

    def record(self, k: int) -> None:
        if self.active:
            d, dd = self.offset(self.s)
            self.rows.append((k, self.s, self.v, d, dd))

    def step(self, acc: float, dt: float) -> None:
        if self.parked:
            return
        integrate(self, acc, dt)
        if self.s >= self.gone_s:
            self.active = False


@dataclass
class Light:
    """A traffic light: housing centre ``xyz`` (3,) m, lamp facing ``facing_rad``, ``schedule`` of
    (start s, state code) sorted by time (the first entry holds from -inf)."""

    aid: str
    xyz: np.ndarray
    facing_rad: float
    schedule: list

    def state(self, t: float) -> int:
        st = self.schedule[0][1]
        for t0, code in self.schedule:
            if t + 1e-9 >= t0:
                st = code
        return st

    def changes(self) -> list[tuple[float, str]]:
        """(time s, state name) of every change after the first state."""
        return [(float(t0), AGENT_STATES[c]) for t0, c in self.schedule[1:]]


def cycle(start_state: int, t_first_change: float, green_s: float, yellow_s: float = 3.0, red_s: float = 8.0,
          until_s: float = 60.0) -> list:
    """Schedule green -> yellow -> red -> green ... beginning in ``start_state``; the first change at
    ``t_first_change`` s (the remaining phases have their full lengths)."""
    order = [GREEN, YELLOW, RED]
    dur = {GREEN: green_s, YELLOW: yellow_s, RED: red_s}
    sched, st, t = [(-np.inf, start_state)], start_state, t_first_change
    while t < until_s:
        st = order[(order.index(st) + 1) % 3]
        sched.append((t, st))
        t += dur[st]
    return sched
