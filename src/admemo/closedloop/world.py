"""The all-way-stop world with the ego driven from outside (closed loop), at 10 Hz.

The scenario of a seed is replayed from its first simulation step with the simulator's own logic
(:func:`admemo.sim.world.setup` / ``activate`` / ``step_vehicles``), the ego included, so that at the hand-over
(the clip's first keyframe) every vehicle is exactly where the logged clip has it. From then on the
ego is ``external``: its pose comes from the agent, and the simulator sees it through the same
state the other drivers read:

- its arc length ``s`` is the ego's position projected on its lane path, its speed the agent's
  speed, so IDM followers in its lane queue behind it (a stopped ego holds its place);
- it *arrives* (joins the first-come-first-served queue) when it stops (< 0.1 m/s) with its front
  in its stop zone (the stop-sign metric's zone); the simulator grants it its turn like any driver;
- when its front enters the box it holds the box (``granted_t`` set if it went out of turn), so
  every driver not yet granted yields to it until it has passed the conflict zone.

Reactive (default): the other vehicles keep IDM + FCFS and react as above. Non-reactive: they
replay the log (the ego's moves change nothing). Departures: drivers already granted do not brake
for an ego that cuts in (IDM follows only vehicles in the own lane), as in the simulator.
"""

from __future__ import annotations

import numpy as np

from admemo.closedloop.metrics import STOP_SPEED_MPS, in_zone, stop_zone
from admemo.schema.clip import DT_S
from admemo.sim.world import Scenario, WorldConfig, activate, setup, step_vehicles


class ClosedLoopWorld:
    """One episode's world. States are recorded on the clip timeline (index 0 = ``scenario.t_s[0]``).

    Attributes after construction: ``ids`` (others, V), ``lwh`` (V, 3) / ``lw`` (V, 2) sizes m, ``approach`` (V,), the ego's
    ``ego_lw`` (2,), and per recorded index: ``ego_xy`` / ``ego_yaw`` / ``ego_speed``, ``xy`` (V, 2) ...
    as lists (see :meth:`arrays`). ``k`` is the current clip index.
    """

    def __init__(self, scenario: Scenario, cfg: WorldConfig, handover: int, reactive: bool = True):
        self.sc, self.cfg, self.reactive = scenario, cfg, reactive
        _, self.inter, self.vehicles = setup(scenario.seed, cfg)
        self.ego = self.vehicles[0]
        self.conflicts: dict = {}
        k0 = scenario.start_index
        if reactive:
            self.others = self.vehicles[1:]
            self.ids = tuple(v.vid for v in self.others)
            self.lwh = np.array([v.size_lwh for v in self.others]).reshape(-1, 3)
            self.approach = np.array([v.approach for v in self.others], int)
        else:
            self.ids = scenario.ids[1:]
            self.lwh = scenario.size_lwh_m[1:].reshape(-1, 3)
            self.approach = np.array(scenario.approach[1:], int)
        self.lw = self.lwh[:, :2]
        self.ego_lw = self.ego.size_lwh[:2].copy()
        self.zone = stop_zone(0, self.inter.lane_width_m, self.inter.stop_line_dist_m)
        self.rec = {key: [] for key in ("ego_xy", "ego_yaw", "ego_speed", "xy", "yaw", "speed", "valid")}
        self.k = -k0  # clip index of the simulation step
        for step in range(k0 + handover + 1):  # replay: every vehicle (the ego too) by the simulator
            activate(self.vehicles, step * DT_S)
            if self.k >= 0:
                self._record()
            if step < k0 + handover:
                step_vehicles(self.vehicles, step * DT_S, cfg, DT_S, self.conflicts)
                self.k += 1
        p, h = self.ego.path.pose(self.ego.s)
        self.ego_state = [np.asarray(p, float), float(h), float(self.ego.v)]
        self.ego.external = True
        self.ego.active = True

    # -- state ------------------------------------------------------------------------------------
    @property
    def t_s(self) -> float:
        return self.k * DT_S

    def _others_now(self):
        V = len(self.ids)
        if self.reactive:
            xy, yaw, sp, va = np.zeros((V, 2)), np.zeros(V), np.zeros(V), np.zeros(V, bool)
            for i, v in enumerate(self.others):
                if v.active:
                    p, h = v.path.pose(v.s)
                    xy[i], yaw[i], sp[i], va[i] = p, h, v.v, True
            return xy, yaw, sp, va
        j = self.k
        if j < self.sc.xy_m.shape[1]:
            return self.sc.xy_m[1:, j], self.sc.yaw_rad[1:, j], self.sc.speed_mps[1:, j], self.sc.valid[1:, j]
        return np.zeros((V, 2)), np.zeros(V), np.zeros(V), np.zeros(V, bool)

    def _record(self):
        if self.ego.external:
            e_xy, e_yaw, e_v = self.ego_state
        else:
            p, h = self.ego.path.pose(self.ego.s)
            e_xy, e_yaw, e_v = np.asarray(p, float), float(h), float(self.ego.v)
        xy, yaw, sp, va = self._others_now()
        for key, val in zip(self.rec, (e_xy, e_yaw, e_v, xy, yaw, sp, va)):
            self.rec[key].append(np.array(val, copy=True))

    def advance(self, ego_xy, ego_yaw: float, ego_speed: float) -> None:
        """One 10 Hz step: the others move (reactive: IDM + FCFS seeing the ego as it is now), then the ego
        takes its new pose (world frame, m, rad, m/s)."""
        if self.reactive:
            self._sync_ego()
            step_vehicles(self.vehicles, self.k * DT_S, self.cfg, DT_S, self.conflicts)
        self.k += 1
        self.ego_state = [np.asarray(ego_xy, float), float(ego_yaw), float(ego_speed)]
        if self.reactive:
            self._sync_ego()
            self._ego_events()
            activate(self.vehicles, self.k * DT_S)
            self.ego.active = True
        self._record()

    def _sync_ego(self):
        """The simulator's view of the ego: arc length on its lane path and speed."""
        e = self.ego
        xy, _, v = self.ego_state
        pts, cum = e.path.pts, e.path.cum
        i = int(np.argmin(((pts - xy) ** 2).sum(1)))
        e.s, e.v = float(cum[i]), float(v)

    def _ego_events(self):
        e, t = self.ego, self.k * DT_S
        xy, yaw, v = self.ego_state
        if e.arrived_t is None and e.granted_t is None and v < STOP_SPEED_MPS:
            if in_zone(xy[None], np.array([yaw]), float(self.ego_lw[0]), self.zone)[0]:
                e.arrived_t = t
        front = xy + self.ego_lw[0] / 2 * np.array([np.cos(yaw), np.sin(yaw)])
        if e.granted_t is None and (np.abs(front) <= self.inter.box_half_m).all():
            e.granted_t = t  # in the box out of turn (or without stopping): the others yield to it
        if e.granted_t is not None and e.s - e.size_lwh[0] / 2 > e.path.s_box_out:
            e.cleared = True

    def arrays(self) -> dict:
        """Recorded tracks: ego_xy (T, 2), ego_yaw (T,), ego_speed (T,), xy (V, T, 2), yaw / speed / valid (V, T)."""
        out = {k: np.stack(v) for k, v in self.rec.items()}
        for k in ("xy", "yaw", "speed", "valid"):
            out[k] = np.moveaxis(out[k], 0, 1)
        return out
