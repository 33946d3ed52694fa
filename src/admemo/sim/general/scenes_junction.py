"""Intersection families: a signal that changes, an unprotected left turn against oncoming traffic.

Layout :func:`admemo.sim.general.road.junction` (the all-way-stop world's intersection geometry,
with crosswalks and far-side lights). The ego comes from the south (approach 0). Every vehicle obeys
its light: red stops at the line; at the onset of yellow a vehicle decides once (and remembers) to
stop if that needs <= 3 m/s^2, else it goes; after red turns green the ego moves off a reaction
time after the change it saw. Turning vehicles keep a lateral acceleration of <= 2.5 m/s^2.
"""

from __future__ import annotations

import numpy as np

from admemo.sim.dynamics import stop_acc
from admemo.sim.general.agents import GREEN, RED, YELLOW, Light, Mover, cycle, sample_size
from admemo.sim.general.road import junction
from admemo.sim.general.scenes_road import EGO_LWH
from admemo.sim.general.world import Scene, SceneSkip
from admemo.sim.geometry import Intersection

A_LAT = 2.5
"""Lateral acceleration kept in turns, m/s^2."""


def complement(sched: list, all_red_s: float = 1.0, yellow_s: float = 3.0) -> list:
    """The cross street's schedule: green while ``sched`` is red (minus an all-red of ``all_red_s`` at each
    end and ``yellow_s`` of yellow), red otherwise."""
    out = [(-np.inf, RED)]
    for i, (t0, st) in enumerate(sched):
        if st != RED:
            continue
        t1 = sched[i + 1][0] if i + 1 < len(sched) else np.inf
        g0, y0 = (t0 + all_red_s if np.isfinite(t0) else -np.inf), t1 - all_red_s - yellow_s
        if y0 > g0 + 1.0 or not np.isfinite(g0):
            out += [(g0, GREEN), (y0, YELLOW), (t1 - all_red_s, RED)]
    if len(out) > 1 and out[1][0] == -np.inf:
        out = out[1:]
    return out


class JunctionScene(Scene):
    def __init__(self, rng, cfg, ego_maneuver: str, lights: bool = True):
        super().__init__(rng, cfg)
        self.inter = Intersection(lane_width_m=float(rng.uniform(3.2, 3.8)), corner_radius_m=float(rng.uniform(4.0, 6.0)),
                                  stop_offset_m=4.0, approach_len_m=float(rng.uniform(80.0, 95.0)))
        self.map = junction(self.inter, lights)
        self.lane = {k: ln.path for k, ln in self.map.lanes.items()}
        self.approach: dict[int, int] = {}
        self.maneuver: dict[int, str] = {}
        self.v0 = float(rng.uniform(*cfg.cruise_mps))
        self.ego_lane = f"a0_{ego_maneuver}"
        self.ego = self._mover("ego", "car", 0, ego_maneuver, 0.0, self.v0, EGO_LWH.copy())
        self.ego.a_max, self.ego.b_comf = float(rng.uniform(1.8, 2.6)), float(rng.uniform(2.0, 3.0))
        self.light_of: dict[int, Light] = {}
        self.decision: dict[int, bool] = {}  # mover -> stops for this yellow (decided at its onset)
        self.green_seen_t: float | None = None
        self.reaction = float(rng.uniform(0.4, 1.0))

    def _mover(self, aid, cls, a, man, s, v, size=None) -> Mover:
        path = self.lane[f"a{a}_{man}"]
        m = Mover(aid, cls, path=path, size_lwh=sample_size(self.rng, cls) if size is None else size, s=s, v=v,
                  v_des=v, gone_s=path.length - 3.0)
        self.approach[id(m)], self.maneuver[id(m)] = a, man
        return m

    def add(self, cls, a, man, s, v) -> Mover:
        m = self._mover(f"{cls}{len(self.others) + 1}", cls, a, man, s, v)
        self.others.append(m)
        return m

    def set_lights(self, ns_sched: list) -> None:
        ew = complement(ns_sched)
        for d in self.map.lights:
            a = int(d["id"][-1])
            L = Light(d["id"], np.array(d["xyz_m"]), d["facing_rad"], ns_sched if a % 2 == 0 else ew)
            self.lights.append(L)
            self.light_of[a] = L

    # -- longitudinal rules ---------------------------------------------------------------------
    def front(self, m) -> float:
        return m.s + m.size_lwh[0] / 2

    def approach_leader(self, m):
        best = None
        for u in [self.ego, *self.others]:
            if u is m or not u.active or u.s <= m.s:
                continue
            same = u.path is m.path or (self.approach[id(u)] == self.approach[id(m)] and u.s < u.path.s_box_in
                                        and m.s < m.path.s_box_in)
            if same:
                gap = (u.s - u.size_lwh[0] / 2) - self.front(m)
                if best is None or gap < best[0]:
                    best = (gap, u.v)
        return best

    def curve_acc(self, m) -> float:
        man = self.maneuver[id(m)]
        if man == "straight" or m.s > m.path.s_box_out:
            return np.inf
        h = self.inter.lane_width_m / 2
        b = self.inter.box_half_m
        v_lim = np.sqrt(A_LAT * ((b - h) if man == "right" else (b + h)))
        need = (m.v ** 2 - v_lim ** 2) / (2 * max(m.path.s_box_in - self.front(m), 0.5))
        return -need if need > 1.2 else np.inf  # brake for the turn once that needs > 1.2 m/s^2

    def light_acc(self, m, t) -> float:
        L = self.light_of.get(self.approach[id(m)])
        gap = m.path.s_line - self.front(m)
        if L is None or gap < -0.5:
            return np.inf
        st = L.state(t)
        if st == YELLOW and id(m) not in self.decision:
            self.decision[id(m)] = gap > 0 and m.v * m.v / (2 * max(gap - 0.3, 0.01)) <= 3.0
        if st != YELLOW:
            self.decision.pop(id(m), None)
        if st == RED or (st == YELLOW and self.decision[id(m)]):
            return stop_acc(m.v, gap, m.b_comf) if gap > 0 else -8.0
        return np.inf

    def vehicle_acc(self, m, t) -> float:
        acc = min(m.free_acc(), self.curve_acc(m), self.light_acc(m, t))
        lead = self.approach_leader(m)
        if lead is not None:
            acc = min(acc, m.follow_acc(*lead))
        return acc

    def other_acc(self, m, t):
        return self.vehicle_acc(m, t)

    def ego_light_events(self, t) -> None:
        L = self.light_of.get(0)
        if L is None:
            return
        st = L.state(t)
        prev = L.state(t - 0.1)
        if st != prev:
            self.event("light_state", L.aid, state=["", "red", "yellow", "green"][st])
            if st == GREEN:
                self.green_seen_t = t


class SignalChange(JunctionScene):
    family = "signal_change"
    key_events = ("light_state", "ego_stops_at_light")

    def __init__(self, rng, cfg):
        man = "right" if rng.random() < 0.2 else "straight"
        super().__init__(rng, cfg, man)
        e = self.ego
        self.variant = str(rng.choice(["turns_red", "turns_green"], p=[0.55, 0.45]))
        d0 = self.v0 * float(rng.uniform(4.0, 6.0))  # distance of the ego's front to the line at t = 0
        e.s = e.path.s_line - d0 - e.size_lwh[0] / 2
        if self.variant == "turns_red":
            b_y = float(rng.uniform(1.5, 2.6))
            t_y = (d0 - self.v0 ** 2 / (2 * b_y) - 0.3) / self.v0
            sched = cycle(GREEN, max(1.0, t_y), 25.0, 3.0, float(rng.uniform(4.0, 7.0)))
        else:
            t_g = d0 / self.v0 + float(rng.uniform(0.5, 4.0))
            sched = cycle(RED, t_g, 25.0)
        self.set_lights(sched)
        if rng.random() < 0.3:  # a lead car in the ego's lane
            self.add("car", 0, "straight", e.s + float(rng.uniform(12.0, 20.0)), self.v0)
        for _ in range(int(rng.integers(1, 4))):  # cross traffic, obeying its (complementary) light
            a = int(rng.choice([1, 3]))
            self.add("car", a, "straight", float(rng.uniform(5.0, 70.0)), float(rng.uniform(*cfg.cruise_mps)))
        if rng.random() < 0.5:
            self.add("car", 2, str(rng.choice(["straight", "right"])), float(rng.uniform(10.0, 60.0)), self.v0)

    def ego_acc(self, t):
        self.ego_light_events(t)
        e = self.ego
        acc = self.vehicle_acc(e, t)
        gap = e.path.s_line - self.front(e)
        if gap > 0 and e.v < 0.3 and self.light_of[0].state(t) != GREEN and not self.first("ego_stops_at_light"):
            self.event("ego_stops_at_light", self.light_of[0].aid)
        if self.green_seen_t is not None and t < self.green_seen_t + self.reaction and e.v < 0.3 and gap > 0:
            acc = min(acc, 0.0)  # reaction time after the light turned green
        if self.green_seen_t is not None and e.v > 0.5 and self.first("ego_stops_at_light") \
                and not self.first("ego_goes_on_green"):
            self.event("ego_goes_on_green", self.light_of[0].aid)
        return acc

    def check(self):
        ch = [e for e in self.events if e["kind"] == "light_state" and e["t_s"] <= self.window_end_s - 0.5]
        if not ch:
            raise SceneSkip("event_missing", "the ego's light does not change in the clip")
        if self.variant == "turns_red" and not self.first("ego_stops_at_light"):
            raise SceneSkip("event_missing", "the ego does not stop for the red light")


class UnprotectedLeft(JunctionScene):
    family = "unprotected_left"
    key_events = ("ego_waits_oncoming", "ego_turns")

    def __init__(self, rng, cfg):
        lights = rng.random() < 0.5
        super().__init__(rng, cfg, "left", lights)
        self.variant = "permissive_green" if lights else "uncontrolled"
        if lights:
            self.set_lights([(-np.inf, GREEN)])
        e, on = self.ego, self.lane["a2_straight"]
        pe, po = e.path.box_points(), on.box_points()
        se = e.path.cum[(e.path.cum >= e.path.s_box_in) & (e.path.cum <= e.path.s_box_out)]
        so = on.cum[(on.cum >= on.s_box_in) & (on.cum <= on.s_box_out)]
        dist = np.linalg.norm(pe[:, None, :] - po[None, ::4, :], axis=-1)
        close_e, close_o = dist.min(1) < 3.0, dist.min(0) < 3.0
        self.s_yield = float(se[np.argmax(close_e)]) - 0.5  # the ego's front stops here until it accepts a gap
        self.s_on_in, self.s_on_out = float(so[::4][close_o][0]), float(so[::4][close_o][-1])
        d0 = self.v0 * float(rng.uniform(1.5, 2.5))
        e.s = e.path.s_line - d0 - e.size_lwh[0] / 2
        self.t_gap = float(rng.uniform(4.0, 5.0))
        t_yield = (self.s_yield - self.front(e)) / (0.6 * self.v0) + 1.0
        t_arr = t_yield + float(rng.uniform(-0.5, 1.5))
        for _ in range(1 + int(rng.choice(3, p=[0.45, 0.35, 0.2]))):
            v = float(rng.uniform(9.0, 12.5))
            m = self.add("car", 2, "straight", 0.0, v)
            s0 = self.s_on_in - m.size_lwh[0] / 2 - v * t_arr
            if s0 < 0:
                m.spawn_t, m.active = -s0 / v, False
            m.s = max(0.0, s0)
            t_arr += float(rng.uniform(1.5, 2.2))
        self.committed = False
        self.blockers: set[str] = set()

    def blocking(self) -> list[Mover]:
        out = []
        for m in self.others:
            if self.maneuver[id(m)] != "straight" or self.approach[id(m)] != 2:
                continue
            if (m.active or m.spawn_t < self.t + 8) and m.s - m.size_lwh[0] / 2 < self.s_on_out:
                t_arr = (self.s_on_in - (m.s + m.size_lwh[0] / 2)) / max(m.v, 0.1) + (0 if m.active else m.spawn_t - self.t)
                if t_arr < self.t_gap:
                    out.append(m)
        return out

    def ego_acc(self, t):
        e = self.ego
        acc = self.vehicle_acc(e, t)
        if not self.committed:
            block = self.blocking()
            if block:
                self.blockers |= {m.aid for m in block}
                acc = min(acc, stop_acc(e.v, self.s_yield - self.front(e), e.b_comf))
                if e.v < 0.5 and not self.first("ego_waits_oncoming"):
                    self.event("ego_waits_oncoming", block[0].aid)
            elif self.front(e) > self.s_yield - 8.0:  # decides near the yield point
                self.committed = True
                self.event("ego_turns", max(self.blockers) if self.blockers else "", after=sorted(self.blockers))
        for m in self.others:
            if m.aid in self.blockers and m.s - m.size_lwh[0] / 2 > self.s_on_out and not self.first("oncoming_passes", m.aid):
                self.event("oncoming_passes", m.aid)
        return acc

    def check(self):
        w, g = self.first("ego_waits_oncoming"), self.first("ego_turns")
        if w is None or g is None or g["t_s"] > self.window_end_s - 0.8:
            raise SceneSkip("event_missing", "the ego does not wait for oncoming traffic before turning")
