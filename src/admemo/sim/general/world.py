"""The general-scene world: a scene (map, ego, other movers, lights) stepped at 10 Hz, then a Clip.

:class:`Scene` is the base of every family (:mod:`.scenes_road`, :mod:`.scenes_junction`): it holds
the map, the ego expert and the other agents, steps them (each family gives the ego's and the
others' accelerations and lateral plans), records simulator-truth events and finally checks that
the family's defining event happened (else :class:`SceneSkip`, counted by the builder).

Timeline (as the all-way-stop world): keyframes every 0.4 s from index 15 (a full 1.6 s history) to
``end_index - 4``; the VQA frame is ``end_index``; the simulation runs 6.4 s past it so the last
keyframes have their futures. Deterministic per seed (one numpy Generator).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from admemo.schema.clip import DT_S, FUTURE_STEPS, HISTORY_STEPS, KEYFRAME_STRIDE, AgentTracks, Clip, EgoTrack, Keyframe
from admemo.sim.general.agents import LIGHT_LWH, Light, Mover
from admemo.sim.general.road import RoadMap


EXTRA_KEYFRAMES = 6
"""A clip may be extended by up to this many keyframes (2.4 s) past its sampled length to hold its events."""


class SceneSkip(RuntimeError):
    """A sampled scene that does not show its family's defining event (or did not finish)."""

    def __init__(self, reason: str, detail: str = ""):
        self.reason, self.detail = reason, detail
        super().__init__(f"{reason}: {detail}" if detail else reason)


@dataclass(frozen=True)
class Scenario:
    """A simulated scene: 10 Hz tracks of the ego (row 0) and every other mover, light states, events."""

    seed: int
    family: str
    variant: str
    map: RoadMap
    ego_lane: str
    t_s: np.ndarray  # (T,)
    ids: tuple[str, ...]  # "ego" first, then movers, then lights
    classes: tuple[str, ...]
    size_lwh_m: np.ndarray  # (N, 3)
    xyz_m: np.ndarray  # (N, T, 3) box centres
    yaw_rad: np.ndarray  # (N, T)
    speed_mps: np.ndarray  # (N, T)
    valid: np.ndarray  # (N, T)
    states: np.ndarray  # (N, T) int8 codes into AGENT_STATES
    end_index: int
    events: tuple[dict, ...]


class Scene:
    """Base of a scene family. Subclasses set ``map``, ``ego``, ``others``, ``lights``, ``ego_lane``,
    ``variant`` in ``__init__`` and implement :meth:`ego_acc` and :meth:`check`."""

    family = ""
    key_events: tuple[str, ...] = ()
    """Event kinds that define the family: the clip is extended (up to ``EXTRA_KEYFRAMES``) to hold them."""

    def __init__(self, rng: np.random.Generator, cfg):
        self.rng, self.cfg = rng, cfg
        self.map: RoadMap
        self.ego: Mover
        self.others: list[Mover] = []
        self.lights: list[Light] = []
        self.events: list[dict] = []
        self.variant = ""
        self.ego_lane = ""
        n_kf = int(rng.integers(cfg.keyframes[0], cfg.keyframes[1] + 1))
        self.end_index = HISTORY_STEPS - 1 + KEYFRAME_STRIDE * n_kf
        self.t = 0.0

    # -- hooks ----------------------------------------------------------------------------------
    def ego_acc(self, t: float) -> float:
        raise NotImplementedError

    def other_acc(self, m: Mover, t: float) -> float:
        """Default: IDM at the desired speed behind the nearest leader on the same path."""
        acc = m.free_acc()
        lead = self.path_leader(m)
        if lead is not None:
            acc = min(acc, m.follow_acc(*lead))
        return acc

    def check(self) -> None:
        """Raise SceneSkip when the defining event of the family did not happen in the clip window."""

    # -- helpers --------------------------------------------------------------------------------
    def event(self, kind: str, agent: str = "", **kw) -> None:
        self.events.append({"t_s": round(self.t, 3), "kind": kind, "agent": agent, **kw})

    def first(self, kind: str, agent: str | None = None) -> dict | None:
        return next((e for e in self.events if e["kind"] == kind and (agent is None or e["agent"] == agent)), None)

    def path_leader(self, m: Mover, movers=None) -> tuple[float, float] | None:
        """(bumper gap m, speed m/s) of the nearest active mover ahead on ``m``'s path, or None."""
        best = None
        for u in movers if movers is not None else [self.ego, *self.others]:
            if u is m or not u.active or u.path is not m.path or u.s <= m.s:
                continue
            gap = (u.s - u.size_lwh[0] / 2) - (m.s + m.size_lwh[0] / 2)
            if best is None or gap < best[0]:
                best = (gap, u.v)
        return best

    @property
    def window_end_s(self) -> float:
        return self.end_index * DT_S

    # -- run ------------------------------------------------------------------------------------
    def run(self, seed: int) -> Scenario:
        max_end = HISTORY_STEPS - 1 + KEYFRAME_STRIDE * (self.cfg.keyframes[1] + EXTRA_KEYFRAMES)
        n_t = max_end + FUTURE_STEPS + 1
        movers = [self.ego, *self.others]
        for k in range(n_t):
            self.t = t = k * DT_S
            for m in movers:
                if not m.active and m.spawn_t <= t + 1e-9 and not m.rows and m.s < m.gone_s:
                    m.active = True
                m.record(k)
            if k == n_t - 1:
                break
            accs = [self.ego_acc(t)] + [self.other_acc(m, t) if m.active else 0.0 for m in self.others]
            for m, a in zip(movers, accs):
                if m.active:
                    m.step(a, DT_S)
            if self.ego.v < 0 or not np.isfinite(self.ego.s):
                raise SceneSkip("sim_failed", f"ego state s={self.ego.s} v={self.ego.v}")
        times = [e["t_s"] for k in self.key_events if (e := self.first(k)) is not None]
        if times:  # extend the clip (keyframe by keyframe) until its defining events are >= 0.8 s inside
            while self.end_index * DT_S < max(times) + 0.8 and self.end_index + KEYFRAME_STRIDE <= max_end:
                self.end_index += KEYFRAME_STRIDE
        self.events = [e for e in self.events if e["t_s"] <= (self.end_index + FUTURE_STEPS) * DT_S + 1e-6]
        self.check()
        n_t = self.end_index + FUTURE_STEPS + 1
        for m in movers:
            m.rows = [r for r in m.rows if r[0] < n_t]
        return self._tracks(seed, n_t, movers)

    def _tracks(self, seed: int, n_t: int, movers: list[Mover]) -> Scenario:
        N = len(movers) + len(self.lights)
        xyz, yaw, spd = np.zeros((N, n_t, 3)), np.zeros((N, n_t)), np.zeros((N, n_t))
        valid, states = np.zeros((N, n_t), bool), np.zeros((N, n_t), np.int8)
        sizes = []
        for i, m in enumerate(movers):
            sizes.append(m.size_lwh)
            if not m.rows:
                continue
            r = np.array(m.rows)
            kk = r[:, 0].astype(int)
            p, h = m.path.pose(r[:, 1])
            d = r[:, 3]
            xyz[i, kk, 0] = p[:, 0] - d * np.sin(h)
            xyz[i, kk, 1] = p[:, 1] + d * np.cos(h)
            xyz[i, kk, 2] = m.size_lwh[2] / 2
            yaw[i, kk] = h + np.arctan(r[:, 4])
            spd[i, kk] = r[:, 2] * np.sqrt(1 + r[:, 4] ** 2)  # ground speed with the lateral slope
            valid[i, kk] = True
        t_s = np.arange(n_t) * DT_S
        for j, L in enumerate(self.lights):
            i = len(movers) + j
            sizes.append(np.array(LIGHT_LWH))
            xyz[i] = L.xyz
            yaw[i] = L.facing_rad
            valid[i] = True
            states[i] = [L.state(t) for t in t_s]
        ids = tuple(m.aid for m in movers) + tuple(L.aid for L in self.lights)
        classes = tuple(m.cls for m in movers) + ("traffic_light",) * len(self.lights)
        return Scenario(seed, self.family, self.variant, self.map, self.ego_lane, t_s, ids, classes,
                        np.stack(sizes), xyz, yaw, spd, valid, states, self.end_index, tuple(self.events))


def scenario_to_clip(sc: Scenario, clip_id: str, scene_category: str) -> Clip:
    """Tracks, light states and keyframes (future_xy_m filled; memory / CoT empty, no MCQ): the input of
    the curation. ``clip.meta`` carries family, scene category, map and events (docs/general.md)."""
    from admemo.trajectory.views import future_xy

    ego = EgoTrack(sc.t_s, sc.xyz_m[0] * np.array([1.0, 1.0, 0.0]), sc.yaw_rad[0], sc.speed_mps[0], sc.valid[0])
    o = slice(1, None)
    agents = AgentTracks(sc.ids[o], sc.classes[o], sc.size_lwh_m[o], np.where(sc.valid[o, :, None], sc.xyz_m[o], 0.0),
                         np.where(sc.valid[o], sc.yaw_rad[o], 0.0), sc.valid[o], sc.states[o])
    meta = {"generator": "admemo.sim.general", "seed": sc.seed, "family": sc.family, "scene": scene_category,
            "variant": sc.variant, "ego_lane": sc.ego_lane, "end_index": sc.end_index,
            "map": sc.map.to_meta(), "events": [dict(e) for e in sc.events]}
    clip = Clip(clip_id, ego, agents, (), (), None, sc.end_index, meta)
    kf_idx = range(HISTORY_STEPS - 1, sc.end_index - KEYFRAME_STRIDE + 1, KEYFRAME_STRIDE)
    kfs = tuple(Keyframe(k, "", "", future_xy(clip, k)) for k in kf_idx)
    return Clip(clip_id, ego, agents, (), kfs, None, sc.end_index, meta)
