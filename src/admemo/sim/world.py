"""Procedural all-way-stop world: vehicles on lane paths with IDM longitudinal control.

Every vehicle (the ego included: it is the expert whose future is the label) approaches its stop
line, brakes to a full stop (the line is a virtual standing obstacle for the Intelligent Driver
Model), dwells, waits for its turn and departs after a reaction delay. Right of way is
first-come-first-served by the time a vehicle came to rest at its line; arrivals within
``tie_s`` = 0.5 s are a tie, broken by yielding to the vehicle on the right; nobody is granted the
box while another vehicle holds it (granted and not yet out of the box). Queues form behind a
vehicle waiting at the line (IDM car following). Deterministic per seed (numpy Generator).

Output: :class:`Scenario` with 10 Hz tracks of every vehicle; :func:`scenario_to_clip` turns
it into a :class:`~admemo.schema.Clip` without labels (the curation adds them from tracks).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from admemo.schema.clip import DT_S, FUTURE_STEPS, AgentTracks, Clip, EgoTrack
from admemo.sim.geometry import MANEUVERS, Intersection, Path, paths_conflict


@dataclass(frozen=True)
class WorldConfig:
    """Randomisation ranges of the generator (speeds m/s, accelerations m/s^2, times s)."""

    n_others_probs: tuple[float, ...] = (0.55, 0.25, 0.12, 0.08)
    """Probabilities of 1, 2, 3, 4 other vehicles per clip."""
    queue_prob: float = 0.15
    """Chance that an extra vehicle queues behind another one (not in the ego's lane)."""
    prestopped_prob: float = 0.15
    """Chance that one vehicle already stands at its line when the clip starts."""
    cruise_mps: tuple[float, float] = (7.0, 12.0)
    arrival_spread_s: float = 2.5
    """Other vehicles reach their line within +-spread of the ego (co-waiting is common)."""
    dwell_s: tuple[float, float] = (0.6, 2.5)
    reaction_s: tuple[float, float] = (0.3, 1.0)
    comfort_decel: tuple[float, float] = (1.5, 2.8)
    max_accel: tuple[float, float] = (1.5, 3.0)
    tie_s: float = 0.5
    end_after_ego_go_s: tuple[float, float] = (1.0, 4.0)
    """The clip (its VQA frame) ends this long after the ego departs."""
    lead_in_s: tuple[float, float] = (3.0, 5.0)
    """The clip starts this long before the ego comes to rest."""
    max_sim_s: float = 90.0


@dataclass
class Vehicle:
    vid: str
    approach: int
    maneuver: str
    path: Path
    size_lwh: np.ndarray
    v_cruise: float
    a_max: float
    b_comf: float
    dwell: float
    reaction: float
    spawn_t: float
    s: float = 0.0
    v: float = 0.0
    arrived_t: float | None = None  # came to rest at the line
    granted_t: float | None = None
    cleared: bool = False  # left the box
    active: bool = False
    rows: list = field(default_factory=list)  # (t_index, arc length s m, speed m/s)


@dataclass(frozen=True)
class Scenario:
    seed: int
    intersection: Intersection
    t_s: np.ndarray  # (T,)
    ids: tuple[str, ...]  # "ego" first
    approach: tuple[int, ...]
    maneuver: tuple[str, ...]
    size_lwh_m: np.ndarray  # (V, 3)
    xy_m: np.ndarray  # (V, T, 2) vehicle centres
    yaw_rad: np.ndarray  # (V, T)
    speed_mps: np.ndarray  # (V, T)
    valid: np.ndarray  # (V, T)
    arrived_s: tuple[float | None, ...]  # simulator truth, for tests only (the curation never reads it)
    granted_s: tuple[float | None, ...]
    end_index: int  # last index with frames (the VQA frame)


def _idm(v, gap, dv, v0, a, b, s0=2.0, headway=1.2):
    s_star = s0 + max(0.0, v * headway + v * dv / (2 * np.sqrt(a * b)))
    return a * (1 - (v / max(v0, 0.1)) ** 4 - (s_star / max(gap, 0.05)) ** 2)


def _sample_vehicles(rng, inter: Intersection, cfg: WorldConfig) -> list[Vehicle]:
    def make(vid, approach, spawn_t):
        man = str(rng.choice(MANEUVERS, p=[0.5, 0.25, 0.25]))
        size = np.array([rng.uniform(4.2, 5.2), rng.uniform(1.8, 2.0), rng.uniform(1.4, 1.9)])
        return Vehicle(vid, approach, man, inter.path(approach, man), size, rng.uniform(*cfg.cruise_mps),
                       rng.uniform(*cfg.max_accel), rng.uniform(*cfg.comfort_decel), rng.uniform(*cfg.dwell_s),
                       rng.uniform(*cfg.reaction_s), spawn_t)

    ego = make("ego", 0, 0.0)
    ego.s = float(max(0.0, ego.path.s_line - rng.uniform(18, 35)))
    ego.v = ego.v_cruise
    # time the ego needs to its line, roughly: cruise then brake
    t_ego = (ego.path.s_line - ego.s) / ego.v_cruise + ego.v_cruise / (2 * ego.b_comf)
    n = 1 + int(rng.choice(len(cfg.n_others_probs), p=np.asarray(cfg.n_others_probs) / sum(cfg.n_others_probs)))
    approaches = list(rng.permutation([1, 2, 3])) + [int(rng.integers(1, 4)) for _ in range(max(0, n - 3))]
    vehicles = [ego]
    for i in range(n):
        a = approaches[i]
        target = t_ego + rng.uniform(-cfg.arrival_spread_s, cfg.arrival_spread_s)
        v = make(f"car{i + 1}", a, 0.0)
        travel = (v.path.s_line - 0.0) / v.v_cruise + v.v_cruise / (2 * v.b_comf)
        v.spawn_t = max(0.0, target - travel)
        v.s = max(0.0, travel - target) * v.v_cruise * 0.8 if target < travel else 0.0
        v.v = v.v_cruise
        vehicles.append(v)
    same = [v for v in vehicles[1:] if sum(u.approach == v.approach for u in vehicles) > 1]
    for k, v in enumerate(sorted(same, key=lambda u: u.vid)[1:]):  # later ones on a shared approach follow
        v.spawn_t += 2.0 + k
        v.s = 0.0
    if rng.random() < cfg.queue_prob:
        lead = vehicles[int(rng.integers(1, len(vehicles)))]
        v = make(f"car{len(vehicles)}", lead.approach, lead.spawn_t + rng.uniform(1.5, 3.0))
        v.v = v.v_cruise
        vehicles.append(v)
    if rng.random() < cfg.prestopped_prob and len(vehicles) > 1:
        pv = vehicles[1]
        if not any(u.approach == pv.approach for u in vehicles[2:]):
            pv.spawn_t, pv.s, pv.v = 0.0, pv.path.s_line - pv.size_lwh[0] / 2 - 0.3, 0.0
            pv.arrived_t = -rng.uniform(0.5, 3.0)  # stood still before the clip began
    return vehicles


def _conflict(a: Vehicle, b: Vehicle, cache: dict) -> bool:
    """Do the paths of a and b conflict inside the box? Cached per scenario by vehicle ids."""
    if a.approach == b.approach:
        return True
    key = (a.vid, b.vid)
    if key not in cache:
        cache[key] = paths_conflict(a.path, b.path)
    return cache[key]


def _step(vehicles: list[Vehicle], t: float, cfg: WorldConfig, dt: float, conflicts: dict) -> None:
    act = [v for v in vehicles if v.active]
    # --- right of way: FCFS by arrival, ties (<= tie_s) yield to the right; one vehicle in the box at a time
    holders = [v for v in act if v.granted_t is not None and not v.cleared]
    waiting = sorted((v for v in act if v.arrived_t is not None and v.granted_t is None), key=lambda v: v.arrived_t)
    if waiting:
        # ties with the earliest arrival yield to the right, following the chain (a full cycle: earliest goes)
        tied = [w for w in waiting if w.arrived_t - waiting[0].arrived_t <= cfg.tie_s]
        cand, seen = waiting[0], {id(waiting[0])}
        while True:
            right = [w for w in tied if w.approach == (cand.approach + 1) % 4 and id(w) not in seen]
            if not right:
                break
            cand = right[0]
            seen.add(id(cand))
        if t - cand.arrived_t >= cand.dwell and not any(_conflict(cand, h, conflicts) for h in holders):
            cand.granted_t = t
    # --- longitudinal control (IDM): leader on the same approach, and the stop line until granted
    for v in act:
        go_t = None if v.granted_t is None else v.granted_t + v.reaction
        if go_t is not None and t < go_t:
            acc = -v.b_comf if v.v > 0 else 0.0  # reaction delay: stay put
        else:
            acc = _idm(v.v, 1e3, 0.0, v.v_cruise, v.a_max, v.b_comf)
            front = v.s + v.size_lwh[0] / 2
            if v.granted_t is None:
                gap = v.path.s_line - front
                acc = min(acc, _idm(v.v, gap, v.v, v.v_cruise, v.a_max, v.b_comf, s0=0.3))
            for u in act:
                if u is not v and u.approach == v.approach and u.s > v.s and u.s - v.s < 80:
                    gap = (u.s - u.size_lwh[0] / 2) - front
                    acc = min(acc, _idm(v.v, gap, v.v - u.v, v.v_cruise, v.a_max, v.b_comf))
        acc = float(np.clip(acc, -8.0, v.a_max))
        v_new = max(0.0, v.v + acc * dt)
        v.s += 0.5 * (v.v + v_new) * dt
        v.v = v_new
        if v.arrived_t is None and v.granted_t is None and v.v < 0.05 and v.path.s_line - (v.s + v.size_lwh[0] / 2) < 1.0:
            v.arrived_t = t
        if v.granted_t is not None and v.s - v.size_lwh[0] / 2 > v.path.s_box_out:
            v.cleared = True


def simulate(seed: int, cfg: WorldConfig | None = None) -> Scenario:
    """Run one all-way-stop scenario to 6.4 s past its VQA frame."""
    cfg = cfg or WorldConfig()
    rng = np.random.default_rng(seed)
    inter = Intersection.sample(rng)
    vehicles = _sample_vehicles(rng, inter, cfg)
    ego = vehicles[0]
    n_max = int(cfg.max_sim_s / DT_S)
    end_index = None
    end_delay = rng.uniform(*cfg.end_after_ego_go_s)
    conflicts: dict = {}
    for k in range(n_max):
        t = k * DT_S
        for v in vehicles:
            if not v.active and t >= v.spawn_t - 1e-9 and v.s < v.path.length:
                v.active = True
            if v.active and v.s >= v.path.length - 1.0:
                v.active = False
        if end_index is None and ego.granted_t is not None and t >= ego.granted_t + ego.reaction + end_delay:
            end_index = k
        for v in vehicles:
            if v.active:
                v.rows.append((k, v.s, v.v))  # poses are looked up once per vehicle after the run
        if end_index is not None and k >= end_index + FUTURE_STEPS + 1:
            break
        _step(vehicles, t, cfg, DT_S, conflicts)
    else:
        raise RuntimeError(f"seed {seed}: scenario did not finish in {cfg.max_sim_s} s (deadlock?)")
    # the clip starts 3-5 s before the ego comes to rest (earlier simulated time is burn-in)
    k0 = 0 if ego.arrived_t is None else max(0, int(round((ego.arrived_t - rng.uniform(*cfg.lead_in_s)) / DT_S)))
    n_t = k + 1
    V = len(vehicles)
    xy, yaw, spd, valid = np.zeros((V, n_t, 2)), np.zeros((V, n_t)), np.zeros((V, n_t)), np.zeros((V, n_t), bool)
    for i, v in enumerate(vehicles):
        if not v.rows:
            continue
        rows = np.array(v.rows)
        kk = rows[:, 0].astype(int)
        keep = kk < n_t
        p, h = v.path.pose(rows[keep, 1])
        xy[i, kk[keep]], yaw[i, kk[keep]], spd[i, kk[keep]], valid[i, kk[keep]] = p, h, rows[keep, 2], True
    keep = [i for i in range(V) if valid[i, k0:].any()]
    sl = (keep, slice(k0, None))
    shift = lambda t: None if t is None else t - k0 * DT_S  # noqa: E731
    return Scenario(seed, inter, np.arange(n_t - k0) * DT_S, tuple(vehicles[i].vid for i in keep),
                    tuple(int(vehicles[i].approach) for i in keep), tuple(vehicles[i].maneuver for i in keep),
                    np.stack([vehicles[i].size_lwh for i in keep]), xy[sl], yaw[sl], spd[sl], valid[sl],
                    tuple(shift(vehicles[i].arrived_t) for i in keep), tuple(shift(vehicles[i].granted_t) for i in keep),
                    end_index - k0)


def scenario_to_clip(sc: Scenario, clip_id: str) -> Clip:
    """Tracks only (no frames, no labels): the input of the curation."""
    ego = EgoTrack(sc.t_s, np.concatenate([sc.xy_m[0], np.zeros((len(sc.t_s), 1))], 1), sc.yaw_rad[0],
                   sc.speed_mps[0], sc.valid[0])
    o = slice(1, None)
    z = np.broadcast_to(sc.size_lwh_m[o, None, 2:3] / 2, sc.xy_m[o].shape[:2] + (1,))
    agents = AgentTracks(sc.ids[o], ("car",) * (len(sc.ids) - 1), sc.size_lwh_m[o],
                         np.where(sc.valid[o, :, None], np.concatenate([sc.xy_m[o], z], 2), 0.0),
                         sc.yaw_rad[o], sc.valid[o])
    meta = {"generator": "admemo.sim.allway", "seed": sc.seed, "lane_width_m": sc.intersection.lane_width_m,
            "box_half_m": sc.intersection.box_half_m, "stop_line_dist_m": sc.intersection.stop_line_dist_m,
            "end_index": sc.end_index}
    return Clip(clip_id, ego, agents, (), (), None, sc.end_index, meta)
