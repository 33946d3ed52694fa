"""The crossing-VRU family: a pedestrian or cyclist crosses in front of the ego on the straight road.

Variants: at a crosswalk, a cyclist at a crosswalk, or a pedestrian stepping out mid-block from in
front of a parked truck that hid it after the ego had seen it. The ego yields from the moment it
saw the VRU heading for the road until it has seen it past the ego lane; while the VRU is hidden the
ego keeps what it saw (its memory), so it is already slow when the pedestrian reappears.
"""

from __future__ import annotations

from admemo.sim.dynamics import stop_acc
from admemo.sim.general.agents import Mover, sample_size
from admemo.sim.general.road import line_path
from admemo.sim.general.scenes_road import EGO_LWH, RoadScene
from admemo.sim.general.world import SceneSkip


class CrossingVRU(RoadScene):
    """A pedestrian (or cyclist) crosses: at a crosswalk, or mid-block from in front of a parked truck."""

    family = "vru"
    key_events = ("vru_seen", "vru_enters_road", "ego_yields", "vru_occluded", "vru_reappears")

    def __init__(self, rng, cfg):
        variant = str(rng.choice(["crosswalk_ped", "occluded_ped", "cyclist"], p=[0.35, 0.4, 0.25]))
        v0 = float(rng.uniform(*cfg.cruise_mps))
        x_cross = float(v0 * rng.uniform(3.5, 5.5) + 12.0)
        super().__init__(rng, cfg, crosswalk_x=None if variant == "occluded_ped" else x_cross)
        self.v0 = self.ego.v = self.ego.v_des = v0
        self.variant, w = variant, self.w
        y_lo, y_hi = -w / 2 - 2.5, self.w / 2 + w
        cls = "cyclist" if variant == "cyclist" else "pedestrian"
        if variant == "occluded_ped":
            truck = self.add("truck", "parking", x_cross, parked=True)
            truck.size_lwh[2] = float(rng.uniform(3.3, 3.8))
            x_cross += truck.size_lwh[0] / 2 + float(rng.uniform(0.8, 1.4))
            y0 = y_lo - float(rng.uniform(5.0, 7.0))
        else:
            y0 = y_lo - float(rng.uniform(2.0, 4.0))
        path = line_path((x_cross, y0), (x_cross, y_hi + 4.0), 0.25)
        speed = float(rng.uniform(3.0, 5.0) if cls == "cyclist" else rng.uniform(1.2, 1.7))
        t_ego = (x_cross - 0.0) / v0  # when the ego would reach the crossing at cruise
        t_road = t_ego - float(rng.uniform(1.2, 2.8))  # when the VRU reaches the road edge
        spawn = max(0.0, t_road - (y_lo - y0) / speed)
        self.vru = Mover(self.new_id(cls), cls, path=path, size_lwh=sample_size(rng, cls), v=speed, v_des=speed,
                         spawn_t=spawn, active=spawn <= 0, gone_s=path.length - 0.5)
        self.others.append(self.vru)
        self.x_cross, self.y_lo, self.y_hi = x_cross, y_lo, y_hi
        self.memory = None  # (t last seen, y last seen) of the VRU
        self.was_seen = False
        self.background(walkers=(0, 1), oncoming=(0, 1), avoid_x=(x_cross,))

    def other_acc(self, m, t):
        if m is self.vru:
            return m.free_acc()
        return super().other_acc(m, t)

    def ego_acc(self, t):
        acc = self.ego_follow()
        m = self.vru
        if m.active:
            seen = self.sees(m)
            y = m.xy()[1]
            if seen:
                self.memory = (t, y)
                if not self.was_seen:
                    self.event("vru_reappears" if self.first("vru_seen") else "vru_seen", m.aid)
            elif self.was_seen and not self.first("vru_occluded") and y < self.y_lo + 0.5:
                self.event("vru_occluded", m.aid)
            self.was_seen = seen
            if y > self.y_lo and not self.first("vru_enters_road"):
                self.event("vru_enters_road", m.aid)
        # yield while the remembered VRU has not been seen past the ego lane (memory persists when hidden)
        if self.memory is not None and self.memory[1] < self.w / 2 + 0.5:
            gap = self.x_cross - 2.0 - (self.ego.xy()[0] + EGO_LWH[0] / 2)
            if gap > -1.0:
                a = stop_acc(self.ego.v, gap, self.ego.b_comf)
                if a < acc:
                    if not self.first("ego_yields"):
                        self.event("ego_yields", m.aid)
                    acc = a
        elif self.memory is not None and self.first("ego_yields") and not self.first("vru_clears_ego_lane"):
            self.event("vru_clears_ego_lane", m.aid)
        return acc

    def check(self):
        end = self.window_end_s - 0.8
        need = ["vru_seen", "vru_enters_road", "ego_yields"] + (["vru_occluded", "vru_reappears"]
                                                                 if self.variant == "occluded_ped" else [])
        for k in need:
            e = self.first(k)
            if e is None or e["t_s"] > end:
                raise SceneSkip("event_missing", f"{self.variant}: no {k} in the clip")
