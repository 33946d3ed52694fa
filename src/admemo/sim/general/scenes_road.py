"""Straight-road families: lead braking, cut-in, parked-car nudge, lane change (crossing VRUs: :mod:`.scenes_vru`).

Layout :func:`admemo.sim.general.road.straight_road`; the ego starts at x = 0 in lane ``"ego"``.
The ego expert is IDM behind the nearest agent in its (planned) corridor plus family rules that
depend on the past (docs/general.md has the table): it keeps yielding to a pedestrian it saw even
while a parked truck hides it, waits for a blind-spot car it passed before changing lanes, waits
for oncoming traffic before nudging around a parked car.
"""

from __future__ import annotations

import numpy as np

from admemo.sim.dynamics import stop_acc
from admemo.sim.general.agents import Mover, sample_size
from admemo.sim.general.road import X0, line_path, straight_road
from admemo.sim.general.world import Scene, SceneSkip

EGO_LWH = np.array([4.8, 2.0, 1.7])
"""Ego box (m), the metrics' default ego box (DESIGN.md)."""
CAM_XY = np.array([1.7, 0.0])
"""Where the ego 'looks from' for the simulator's line-of-sight memory (the front camera mount), m."""


class RoadScene(Scene):
    """A straight road with the ego at x = 0; background parked cars, sidewalk pedestrians, oncoming cars."""

    n_same = 1

    def __init__(self, rng, cfg, crosswalk_x=None):
        super().__init__(rng, cfg)
        self.w = w = float(rng.uniform(3.2, 3.8))
        self.map = straight_road(w, self.n_same, crosswalk_x)
        self.lane = {k: ln.path for k, ln in self.map.lanes.items()}
        self.v0 = float(rng.uniform(*cfg.cruise_mps))
        self.ego = Mover("ego", "car", path=self.lane["ego"], size_lwh=EGO_LWH.copy(), s=-X0, v=self.v0, v_des=self.v0,
                         a_max=float(rng.uniform(1.8, 2.6)), b_comf=float(rng.uniform(2.0, 3.0)))
        self.ego_lane = "ego"
        self.n_id = {}

    # -- agents ---------------------------------------------------------------------------------
    def new_id(self, cls: str) -> str:
        self.n_id[cls] = self.n_id.get(cls, 0) + 1
        return f"{cls}{self.n_id[cls]}"

    def add(self, cls: str, lane: str, x: float, v: float = 0.0, **kw) -> Mover:
        path = self.lane[lane]
        s = (x - X0) if lane != "oncoming" else (path.length - (x - X0))
        m = Mover(self.new_id(cls), cls, path=path, size_lwh=sample_size(self.rng, cls), s=s, v=v,
                  v_des=kw.pop("v_des", v), **kw)
        self.others.append(m)
        return m

    def background(self, parked=(0, 3), oncoming=(0, 2), walkers=(0, 2), avoid_x=()) -> None:
        rng = self.rng
        for _ in range(int(rng.integers(parked[0], parked[1] + 1))):
            x = float(rng.uniform(-20, 160))
            if all(abs(x - a) > 14 for a in avoid_x):
                self.add("car", "parking", x, parked=True)
        for _ in range(int(rng.integers(oncoming[0], oncoming[1] + 1))):
            v = float(rng.uniform(*self.cfg.cruise_mps))
            self.add("car", "oncoming", float(rng.uniform(40, 250)), v)
        y_sw = -self.w / 2 - 2.5 - 1.5
        for _ in range(int(rng.integers(walkers[0], walkers[1] + 1))):
            x = float(rng.uniform(0, 120))
            side = 1 if rng.random() < 0.5 else -1
            y = y_sw if side < 0 else self.n_same * self.w + self.w / 2 + 1.5
            d = 1 if rng.random() < 0.5 else -1
            p = line_path((x, y), (x + d * 60, y))
            self.others.append(Mover(self.new_id("pedestrian"), "pedestrian", path=p,
                                     size_lwh=sample_size(rng, "pedestrian"), v=float(rng.uniform(1.0, 1.5)), v_des=float(rng.uniform(1.0, 1.5)),
                                     gone_s=p.length - 1))

    # -- ego corridor ---------------------------------------------------------------------------
    def corridor_leader(self, margin: float = 0.2) -> tuple[float, float] | None:
        """(gap m, speed m/s) of the nearest same-direction agent overlapping the ego's planned corridor."""
        e = self.ego
        ex = e.xy()[0]
        best = None
        for m in self.others:
            if not m.active or m.cls == "pedestrian":
                continue
            p = m.xy()
            if p[0] <= ex or p[0] - ex > 120 or (m.path is self.lane["oncoming"] and not m.parked):
                continue
            y_plan = e.offset(e.s + (p[0] - ex))[0]
            if abs(p[1] - y_plan) < (EGO_LWH[1] + m.size_lwh[1]) / 2 + margin:
                gap = (p[0] - m.size_lwh[0] / 2) - (ex + EGO_LWH[0] / 2)
                if best is None or gap < best[0]:
                    best = (gap, m.v)
        return best

    def ego_follow(self) -> float:
        acc = self.ego.free_acc()
        lead = self.corridor_leader()
        if lead is not None:
            acc = min(acc, self.ego.follow_acc(*lead))
        return acc

    def ego_acc(self, t: float) -> float:
        return self.ego_follow()

    def sees(self, m: Mover, max_m: float = 45.0) -> bool:
        """Line of sight (2D) from the ego's front camera to any corner of ``m``'s footprint, blocked by
        taller boxes (parked along x); within +-130 deg of the ego's heading (the rig's coverage) and ``max_m``."""
        cam = self.ego.xy() + CAM_XY
        c = m.xy()
        d = c - cam
        if np.hypot(*d) > max_m or abs(np.arctan2(d[1], d[0])) > np.radians(130):
            return False
        occ = [(o.xy(), o.size_lwh[0] / 2, o.size_lwh[1] / 2) for o in self.others
               if o is not m and o.active and o.size_lwh[2] >= 1.4 and o.cls != "pedestrian"]
        hl, hw = m.size_lwh[0] / 2, m.size_lwh[1] / 2
        for p in (c + [hl, hw], c + [hl, -hw], c + [-hl, hw], c + [-hl, -hw]):
            if not any(_segment_hits_box(cam, p, *o) for o in occ):
                return True
        return False


def _segment_hits_box(a, b, c, hl, hw) -> bool:
    """Does segment a-b cross the axis-aligned box centred at c (half sizes hl along x, hw along y)?"""
    lo, hi = np.array([c[0] - hl, c[1] - hw]), np.array([c[0] + hl, c[1] + hw])
    d = b - a
    t0, t1 = 0.0, 1.0
    for i in range(2):
        if abs(d[i]) < 1e-9:
            if a[i] < lo[i] or a[i] > hi[i]:
                return False
            continue
        u0, u1 = (lo[i] - a[i]) / d[i], (hi[i] - a[i]) / d[i]
        t0, t1 = max(t0, min(u0, u1)), min(t1, max(u0, u1))
        if t0 > t1:
            return False
    return True


class LeadBrake(RoadScene):
    family = "lead_brake"
    key_events = ("lead_brakes",)

    def __init__(self, rng, cfg):
        super().__init__(rng, cfg)
        cls = "truck" if rng.random() < 0.3 else "car"
        self.variant = "lead_truck" if cls == "truck" else "lead_car"
        gap = self.v0 * rng.uniform(1.3, 2.2) + 3.0
        self.lead = self.add(cls, "ego", EGO_LWH[0] / 2 + gap + 2.5, self.v0)
        self.t_brake = float(rng.uniform(2.5, 5.5))
        self.decel = float(rng.uniform(2.5, 5.0))
        self.v_low = 0.0 if rng.random() < 0.6 else float(rng.uniform(0.3, 0.6)) * self.v0
        self.hold = float(rng.uniform(1.0, 3.0))
        self.t_low = None
        self.background(avoid_x=())

    def other_acc(self, m, t):
        if m is not self.lead:
            return super().other_acc(m, t)
        if t < self.t_brake:
            return m.free_acc()
        if self.t_low is None:
            if not self.first("lead_brakes"):
                self.event("lead_brakes", m.aid, decel_mps2=round(self.decel, 2))
            if m.v <= self.v_low + 0.05:
                self.t_low = t
                self.event("lead_stops" if self.v_low == 0 else "lead_slows", m.aid)
                return 0.0
            return -min(self.decel, (m.v - self.v_low) / 0.1)
        if t < self.t_low + self.hold:
            return 0.0
        return m.free_acc()

    def check(self):
        e = self.first("lead_brakes")
        if e is None or e["t_s"] > self.window_end_s - 1.0:
            raise SceneSkip("event_missing", "lead does not brake in the clip")


class CutIn(RoadScene):
    family = "cut_in"
    key_events = ("cut_in_enters_ego_lane",)
    n_same = 2

    def __init__(self, rng, cfg):
        super().__init__(rng, cfg)
        self.variant = "cut_in"
        dv, self.trigger_gap = float(rng.uniform(1.5, 4.0)), float(rng.uniform(3.0, 9.0))
        x = self.trigger_gap + 4.8 - dv * float(rng.uniform(1.0, 4.0))  # it starts cutting in after 1-4 s
        self.car = self.add("car", "left", x, self.v0 + dv)
        self.dur = float(rng.uniform(2.0, 3.5))
        if rng.random() < 0.4:
            self.add("car", "ego", float(rng.uniform(45, 70)), self.v0)
        self.background(walkers=(0, 1))

    def other_acc(self, m, t):
        if m is self.car:
            e = self.ego
            if not m.lat and (m.xy()[0] - m.size_lwh[0] / 2) - (e.xy()[0] + EGO_LWH[0] / 2) >= self.trigger_gap:
                m.lat.append((m.s, max(8.0, m.v * self.dur), -self.w))
                self.event("cut_in_starts", m.aid)
            if m.lat and not self.first("cut_in_enters_ego_lane") and abs(m.xy()[1]) < self.w / 2:
                self.event("cut_in_enters_ego_lane", m.aid)
                m.v_des = max(3.0, self.ego.v - float(self.rng.uniform(0.0, 2.0)))
        return super().other_acc(m, t)

    def check(self):
        e = self.first("cut_in_enters_ego_lane")
        if e is None or e["t_s"] > self.window_end_s - 1.0:
            raise SceneSkip("event_missing", "no cut-in in the clip")


class ParkedNudge(RoadScene):
    """A parked car / truck sticks into the ego lane; the ego nudges left (after oncoming traffic passed)."""

    family = "parked_nudge"
    key_events = ("ego_nudges",)

    def __init__(self, rng, cfg):
        super().__init__(rng, cfg)
        w = self.w
        cls = "truck" if rng.random() < 0.3 else "car"
        x_o = float(self.v0 * rng.uniform(3.0, 5.0) + 20.0)
        self.obs = self.add(cls, "parking", x_o, parked=True)
        protrude = float(rng.uniform(0.4, 1.0))
        self.obs.lat_base = (-w / 2 + protrude - self.obs.size_lwh[1] / 2) - (-w / 2 - 1.25)
        obs_left = -w / 2 + protrude
        self.d = obs_left + float(rng.uniform(0.5, 0.8)) + EGO_LWH[1] / 2
        L = self.obs.size_lwh[0]
        self.x_rear, self.x_front = x_o - L / 2, x_o + L / 2
        s_rear = self.x_rear - X0 - EGO_LWH[0] / 2
        self.ego.lat = [(s_rear - 16.0, 13.0, self.d), (self.x_front - X0 + EGO_LWH[0] / 2 + 2.0, 12.0, -self.d)]
        self.committed = False
        self.variant = "oncoming" if rng.random() < 0.55 else "free"
        if self.variant == "oncoming":  # oncoming cars timed to pass the obstacle about when the ego gets there
            t_ego = self.x_rear / self.v0
            x = self.x_front
            for j in range(int(rng.integers(1, 3))):
                v = float(rng.uniform(8.0, 12.0))
                self.add("car", "oncoming", x + v * (t_ego + float(rng.uniform(-0.5, 1.5)) + 2.0 * j), v)
        self.background(oncoming=(0, 0), parked=(0, 2), avoid_x=(x_o,))

    def ego_acc(self, t):
        # the obstacle does not block the planned corridor (the nudge clears it); oncoming gating below
        acc = self.ego_follow()
        e = self.ego
        ex = e.xy()[0]
        d_now = e.offset(e.s)[0]
        if d_now > 0.3 and not self.first("ego_nudges"):
            self.event("ego_nudges", self.obs.aid, offset_m=round(self.d, 2))
        if not self.committed and ex < self.x_rear:
            t_clear = (self.x_front + 6.0 - ex) / max(e.v, 3.0)
            blocked = False
            for m in self.others:
                if m.active and m.path is self.lane["oncoming"] and not m.parked:
                    mx, hl = m.xy()[0], m.size_lwh[0] / 2  # it is in [x_rear - 5, x_front + 6] while the ego passes?
                    if mx + hl > self.x_rear - 5 and (mx - hl - self.x_front - 6) / max(m.v, 0.1) < t_clear:
                        blocked = True
            if blocked:
                a = stop_acc(e.v, self.x_rear - 7.0 - (ex + EGO_LWH[0] / 2), e.b_comf)
                if e.v < 1.0 and not self.first("ego_waits_oncoming"):
                    self.event("ego_waits_oncoming", self.obs.aid)
                acc = min(acc, a)
            else:
                self.committed = True
        if ex > self.x_front and not self.first("ego_passes_obstacle"):
            self.event("ego_passes_obstacle", self.obs.aid)
        return acc

    def check(self):
        e = self.first("ego_nudges")
        if e is None or e["t_s"] > self.window_end_s - 0.8:
            raise SceneSkip("event_missing", "no nudge in the clip")


class BlindSpotLaneChange(RoadScene):
    """Slow vehicle ahead; the ego wants to change left but a car it passed sits in its blind spot."""

    family = "blind_spot_lane_change"
    key_events = ("ego_wants_lane_change", "lane_change_start")
    n_same = 2

    def __init__(self, rng, cfg):
        super().__init__(rng, cfg)
        self.variant = "blind_spot"
        cls = "truck" if rng.random() < 0.5 else "car"
        v_slow = float(rng.uniform(1.5, 4.0))
        self.slow = self.add(cls, "ego", 0.0, v_slow)
        gap = max(25.0, 3.0 * self.v0) + (self.v0 - v_slow) * float(rng.uniform(1.5, 2.5))
        self.slow.s += gap + EGO_LWH[0] / 2 + self.slow.size_lwh[0] / 2
        self.b = self.add("car", "left", float(rng.uniform(0.0, 3.0)), self.v0 - float(rng.uniform(2.5, 3.5)))
        self.b_hold = None  # time the blind-spot car started matching the ego
        self.t_release = None
        self.want = False
        self.background(oncoming=(0, 2), parked=(0, 1))

    def in_blind_spot(self) -> bool:
        dx = self.b.xy()[0] - self.ego.xy()[0]
        return -9.0 < dx < -3.0

    def other_acc(self, m, t):
        if m is not self.b:
            return super().other_acc(m, t)
        if self.t_release is not None and t >= self.t_release:
            m.v_des, m.a_max = max(self.v0, self.ego.v + 5.0), 3.0
            return m.free_acc()
        if self.b_hold is None and self.in_blind_spot():
            self.b_hold = t
            self.event("blind_spot_occupied", m.aid)
        if self.b_hold is not None:  # keep station ~5.5 m behind the ego
            dx = self.b.xy()[0] - self.ego.xy()[0]
            return float(np.clip(0.8 * (self.ego.v - m.v) + 0.4 * (-5.5 - dx), -4.0, 2.0))
        return m.free_acc()

    def ego_acc(self, t):
        e, b = self.ego, self.b
        ex = e.xy()[0]
        lead = self.slow.xy()[0] - self.slow.size_lwh[0] / 2 - (ex + EGO_LWH[0] / 2)
        if not self.want and lead < max(25.0, e.v * 3.0):
            self.want = True
            self.event("ego_wants_lane_change", b.aid)
        if self.want and self.t_release is None and self.b_hold is not None:
            self.t_release = t + float(self.rng.uniform(0.5, 1.5))
        if self.want and not e.lat:
            bx = b.xy()[0]
            ahead = (bx - b.size_lwh[0] / 2) - (ex + EGO_LWH[0] / 2) > 4.0 + 0.3 * e.v
            behind = (bx + b.size_lwh[0] / 2) < ex - EGO_LWH[0] / 2 - max(6.0, 3.0 * (b.v - e.v) + 5.0)
            if ahead or behind:
                e.lat.append((e.s, max(20.0, e.v * 3.5), self.w))
                self.event("lane_change_start", b.aid, blind_spot_clear=True)
        if e.lat and not self.first("lane_change_done") and e.offset(e.s)[0] > self.w - 0.2:
            self.event("lane_change_done", b.aid)
        return self.ego_follow()

    def check(self):
        w, s = self.first("ego_wants_lane_change"), self.first("lane_change_start")
        if w is None or s is None or s["t_s"] > self.window_end_s - 0.8 or s["t_s"] - w["t_s"] < 0.5:
            raise SceneSkip("event_missing", "no delayed lane change in the clip")
