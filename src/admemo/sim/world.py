"""Procedural all-way-stop world: vehicles on lane paths with IDM longitudinal control.

Every vehicle (the ego included: it is the expert whose future is the label) approaches its stop
line, brakes to a full stop (a constant-deceleration stop 0.3 m before the line), dwells, waits
for its turn and departs after a reaction delay. Right of way is first-come-first-served by the
time a vehicle came to rest at its line; arrivals within ``tie_s`` = 0.5 s are a tie, broken by
yielding to the vehicle on the right; a vehicle is not granted while a granted vehicle on a
conflicting path has not yet passed the conflict zone (its centre 1 m beyond the last point where
the two paths come within 2.5 m). Queues form behind a vehicle waiting at the line (IDM car
following). Deterministic per seed (numpy Generator).

Scenario design (the statistics of App. D.1; docs/allway.md): the ego and 1-3 *asked* vehicles whose
arrivals are placed relative to the ego's (earlier / tie / later, balanced), plus background
vehicles arriving after the ego has left; each arrival is placed exactly by simulating the vehicle
alone first. The clip is cut 2.5-4 s before the first asked / ego arrival and ends 0.4-1.6 s after
the ego departs (and >= 0.8 s after the last asked arrival). docs/allway.md has the numbers.

Output: :class:`Scenario` with 10 Hz tracks of every vehicle; :func:`scenario_to_clip` turns
it into a :class:`~admemo.schema.Clip` without labels (the curation adds them from tracks).

A :class:`Vehicle` is a :class:`admemo.sim.dynamics.PathState` (the state along its lane path); IDM, the
line stop and the integrator are :mod:`admemo.sim.dynamics`'s, shared with the general world
(:mod:`admemo.sim.general`). This module holds the all-way rules: the scenario design, right of way,
:func:`setup` / :func:`activate` / :func:`step_vehicles` (the closed-loop world replays with them).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from admemo.geometry import CURATION
from admemo.schema.clip import DT_S, FUTURE_STEPS, AgentTracks, Clip, EgoTrack
from admemo.sim.dynamics import PathState, integrate, stop_acc
from admemo.sim.geometry import MANEUVERS, Intersection, conflict_clear_s


@dataclass(frozen=True)
class WorldConfig:
    """Randomisation ranges of the generator (speeds m/s, accelerations m/s^2, times s).

    A scenario has the ego, 1-3 *asked* vehicles (their arrival is placed relative to the ego's so
    that they co-wait with it: the question is about them) and 0-2 *background* vehicles that
    arrive after the ego has (most likely) left. Arrival times are placed exactly: each vehicle's
    time from spawn to its stop at the line is simulated alone first (nothing interacts with a
    vehicle before it reaches its line, except a leader in its lane).
    """

    n_asked_probs: tuple[float, ...] = (0.85, 0.11, 0.04)
    """Probabilities of 1, 2, 3 asked vehicles (co-waiting with the ego)."""
    relation_probs: tuple[float, float, float] = (0.36, 0.30, 0.34)
    """Asked vehicle arrives clearly earlier / within ``tie_offset_s`` / clearly later than the ego."""
    earlier_s: tuple[float, float] = (1.2, 2.4)
    """How much earlier (s) than the ego an 'earlier' vehicle arrives."""
    later_s: tuple[float, float] = (1.2, 2.0)
    """How much later (s) a 'later' vehicle arrives (it must stop within 1 s of the ego's stop end)."""
    tie_offset_s: float = 0.3
    """A 'within' vehicle arrives at most this far (s) from the ego's arrival."""
    n_background_probs: tuple[float, ...] = (0.5, 0.35, 0.15)
    """Probabilities of 0, 1, 2 background vehicles (on free approaches)."""
    background_s: tuple[float, float] = (5.0, 9.0)
    """Background vehicles arrive this long after the ego."""
    queue_prob: float = 0.1
    """Chance that an extra vehicle queues behind another one (not in the ego's lane)."""
    cruise_mps: tuple[float, float] = (7.0, 12.0)
    """Cruise (desired) speed range, m/s."""
    dwell_s: tuple[float, float] = (0.5, 1.5)
    """Minimum standstill at the line before a vehicle may be granted the right of way, s."""
    reaction_s: tuple[float, float] = (0.3, 0.8)
    """Delay between being granted the right of way and moving off, s."""
    comfort_decel: tuple[float, float] = (1.5, 2.8)
    """Braking deceleration of the approach to the line, m/s^2."""
    max_accel: tuple[float, float] = (2.0, 3.0)
    """Maximum acceleration (IDM a), m/s^2."""
    tie_s: float = 0.5
    """Arrivals within this many seconds of the earliest are a tie (yield to the right)."""
    end_after_ego_go_s: tuple[float, float] = (0.4, 1.6)
    """The clip (its VQA frame) ends this long after the ego departs ..."""
    end_after_arrival_s: float = 0.8
    """... and no earlier than this after the last asked vehicle's arrival (so it is in memory)."""
    lead_in_s: tuple[float, float] = (2.5, 4.0)
    """The clip starts this long before the first arrival of the ego or an asked vehicle."""
    max_sim_s: float = 90.0
    """Simulation time limit per scenario, s (a scenario that does not finish is skipped)."""
    cameras: tuple[str, ...] = ("camera_front_wide_120fov", "camera_cross_left_120fov", "camera_cross_right_120fov")
    """Rig cameras to render (sim.camera.RIG; the first is clip.cameras[0])."""
    side_frames: int = 1
    """Frames per keyframe of the cameras other than the front one (1 = t0 only, 4 = every frame)."""

    def __post_init__(self):
        """Ranges that make every scenario fail (or mean nothing) are refused before a build starts."""
        from admemo import checks
        from admemo.limits import MAX_SPEED_MPS
        checks.weights(self, "n_asked_probs", 1, 3)
        checks.weights(self, "relation_probs", 3, 3)
        checks.weights(self, "n_background_probs", 1, 3)
        checks.unit_range(self, "cruise_mps", 0.0, MAX_SPEED_MPS, strict_lo=True)
        checks.unit_range(self, "comfort_decel", 0.0, strict_lo=True)
        checks.unit_range(self, "max_accel", 0.0, strict_lo=True)
        for name in ("earlier_s", "later_s", "background_s", "dwell_s", "reaction_s", "end_after_ego_go_s", "lead_in_s"):
            checks.unit_range(self, name, 0.0)
        checks.at_least(self, 0, "tie_offset_s", "tie_s", "end_after_arrival_s")
        checks.unit_closed(self, "queue_prob")
        checks.positive(self, "max_sim_s")
        from admemo.sim.camera import check_rig
        check_rig(self)


@dataclass
class Vehicle(PathState):
    """One vehicle of the all-way stop (the ego too): its :class:`~admemo.sim.dynamics.PathState` (path, box,
    ``s``, ``v``, ``v_des`` = cruise speed, ``a_max``, ``b_comf``; keyword-only) plus its approach (0-3, the
    ego's is 0), maneuver, the stop's dwell and reaction times (s), spawn time (s) and the right-of-way state."""

    vid: str
    approach: int
    maneuver: str
    dwell: float
    reaction: float
    spawn_t: float
    arrived_t: float | None = None  # came to rest at the line
    granted_t: float | None = None
    cleared: bool = False  # left the box
    asked: bool = False  # placed to co-wait with the ego
    stop_t: float | None = None  # first slowed to <= 0.3 m/s before its line (the curation's arrival)
    active: bool = False
    rows: list = field(default_factory=list)  # (t_index, arc length s m, speed m/s)
    external: bool = False  # driven from outside (closed loop): step_vehicles leaves s, v, arrived_t, cleared alone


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
    stop_s: tuple[float | None, ...] = ()  # first slowed to <= 0.3 m/s at the line (simulator truth, tests only)
    asked: tuple[bool, ...] = ()  # placed to co-wait with the ego (the question is meant to be about them)
    start_index: int = 0  # simulation step of t_s[0] (the burn-in cut off; closed loop replays from step 0)


def _long_acc(v: Vehicle, line_gap_m: float | None) -> float:
    """Free-road IDM acceleration, limited by the stop line ``line_gap_m`` ahead (None: granted): a
    constant-deceleration stop 0.3 m before it (:func:`admemo.sim.dynamics.stop_acc`)."""
    acc = v.free_acc()
    if line_gap_m is not None:
        acc = min(acc, stop_acc(v.v, line_gap_m, v.b_comf))
    return acc


def _solo_stop_s(v: Vehicle, dt: float, v_stop: float = CURATION.v_stop_mps) -> float:
    """Time (s) from spawn (s = 0, cruise speed) until the vehicle, alone, slows to <= 0.3 m/s at its
    line: the curation's arrival (the start of its stop)."""
    probe = Vehicle(v.vid, v.approach, v.maneuver, v.dwell, v.reaction, 0.0, path=v.path, size_lwh=v.size_lwh,
                    v_des=v.v_des, a_max=v.a_max, b_comf=v.b_comf, s=0.0, v=v.v_des)
    for k in range(1, 2000):
        integrate(probe, _long_acc(probe, probe.path.s_line - (probe.s + probe.size_lwh[0] / 2)), dt)
        if probe.v <= v_stop:
            return k * dt
    raise RuntimeError(f"{v.vid} never stops at its line")


def _sample_vehicles(rng, inter: Intersection, cfg: WorldConfig) -> list[Vehicle]:
    def make(vid, approach):
        man = str(rng.choice(MANEUVERS, p=[0.5, 0.25, 0.25]))
        size = np.array([rng.uniform(4.2, 5.2), rng.uniform(1.8, 2.0), rng.uniform(1.4, 1.9)])
        path, v_des = inter.path(approach, man), rng.uniform(*cfg.cruise_mps)
        a_max, b_comf, dwell = rng.uniform(*cfg.max_accel), rng.uniform(*cfg.comfort_decel), rng.uniform(*cfg.dwell_s)
        v = Vehicle(vid, approach, man, dwell, rng.uniform(*cfg.reaction_s), 0.0, path=path, size_lwh=size,
                    v_des=v_des, a_max=a_max, b_comf=b_comf)
        v.v = v.v_des
        return v

    ego = make("ego", 0)
    n_asked = 1 + int(rng.choice(len(cfg.n_asked_probs), p=np.asarray(cfg.n_asked_probs) / sum(cfg.n_asked_probs)))
    n_bg = int(rng.choice(len(cfg.n_background_probs), p=np.asarray(cfg.n_background_probs) / sum(cfg.n_background_probs)))
    approaches = [int(a) for a in rng.permutation([1, 2, 3])]
    vehicles, offsets = [ego], [0.0]  # target arrival relative to the ego's
    rel_p = np.asarray(cfg.relation_probs) / sum(cfg.relation_probs)
    for i in range(min(3, n_asked + n_bg)):
        v = make(f"car{i + 1}", approaches[i])
        if i < n_asked:
            v.asked = True
            rel = int(rng.choice(3, p=rel_p))
            offsets.append(-rng.uniform(*cfg.earlier_s) if rel == 0 else rng.uniform(*cfg.later_s) if rel == 2
                           else rng.uniform(-cfg.tie_offset_s, cfg.tie_offset_s))
        else:
            offsets.append(rng.uniform(*cfg.background_s))
        vehicles.append(v)
    solo = [_solo_stop_s(v, DT_S) for v in vehicles]
    t_ego = max(s - d for s, d in zip(solo, offsets))  # earliest ego arrival with every spawn time >= 0
    for v, s, d in zip(vehicles, solo, offsets):
        v.spawn_t = t_ego + d - s
    if rng.random() < cfg.queue_prob:
        lead = vehicles[int(rng.integers(1, len(vehicles)))]
        v = make(f"car{len(vehicles)}", lead.approach)
        v.spawn_t = lead.spawn_t + rng.uniform(1.5, 3.0)
        vehicles.append(v)
    return vehicles


def _blocks(holder: Vehicle, cand: Vehicle, cache: dict) -> bool:
    """Does ``holder`` (granted, not out of the box) still block ``cand``? It does until its centre is
    1 m past the end of the conflict zone of the two paths (same approach: until it leaves the box).
    Conflict zones are cached per scenario by vehicle ids."""
    if holder.approach == cand.approach:
        return True
    key = (holder.vid, cand.vid)
    if key not in cache:
        cache[key] = conflict_clear_s(holder.path, cand.path)
    s_clear = cache[key]
    return s_clear is not None and holder.s < s_clear + 1.0


def step_vehicles(vehicles: list[Vehicle], t: float, cfg: WorldConfig, dt: float, conflicts: dict) -> None:
    """One step of ``dt`` s from time ``t`` s: right of way, then each active (not external) vehicle's IDM /
    stop-line acceleration, integrated (:func:`admemo.sim.dynamics.integrate`), and its stop / arrival /
    cleared state. ``conflicts``: the scenario's cache of conflict zones (an empty dict at the start)."""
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
        if t - cand.arrived_t >= cand.dwell and not any(_blocks(h, cand, conflicts) for h in holders):
            cand.granted_t = t
    # --- longitudinal control (IDM): leader on the same approach, and the stop line until granted
    for v in act:
        if v.external:
            continue
        go_t = None if v.granted_t is None else v.granted_t + v.reaction
        if go_t is not None and t < go_t:
            acc = -v.b_comf if v.v > 0 else 0.0  # reaction delay: stay put
        else:
            front = v.s + v.size_lwh[0] / 2
            acc = _long_acc(v, v.path.s_line - front if v.granted_t is None else None)
            for u in act:
                if u is not v and u.approach == v.approach and u.s > v.s and u.s - v.s < 80:
                    gap = (u.s - u.size_lwh[0] / 2) - front
                    acc = min(acc, v.follow_acc(gap, u.v))
        integrate(v, acc, dt)
        near_line = v.path.s_line - (v.s + v.size_lwh[0] / 2) < 3.0
        if v.stop_t is None and v.granted_t is None and v.v <= CURATION.v_stop_mps and near_line:
            v.stop_t = t + dt  # the state after this step is the one at t + dt
        if v.arrived_t is None and v.granted_t is None and v.v < 0.05 and v.path.s_line - (v.s + v.size_lwh[0] / 2) < 1.0:
            v.arrived_t = t + dt
        if v.granted_t is not None and v.s - v.size_lwh[0] / 2 > v.path.s_box_out:
            v.cleared = True


def activate(vehicles: list[Vehicle], t: float) -> None:
    """Spawn the vehicles whose time has come at ``t`` (s) and retire those at the end of their path."""
    for v in vehicles:
        if not v.active and t >= v.spawn_t - 1e-9 and v.s < v.path.length:
            v.active = True
        if v.active and v.s >= v.path.length - 1.0:
            v.active = False


def setup(seed: int, cfg: WorldConfig) -> tuple[np.random.Generator, Intersection, list[Vehicle]]:
    """The seeded draws of a scenario before its first step: (rng, intersection, vehicles, ego first)."""
    rng = np.random.default_rng(seed)
    inter = Intersection.sample(rng)
    return rng, inter, _sample_vehicles(rng, inter, cfg)


def simulate(seed: int, cfg: WorldConfig | None = None) -> Scenario:
    """Run one all-way-stop scenario to 6.4 s past its VQA frame."""
    cfg = cfg or WorldConfig()
    rng, inter, vehicles = setup(seed, cfg)
    ego = vehicles[0]
    n_max = int(cfg.max_sim_s / DT_S)
    end_index = None
    end_delay = rng.uniform(*cfg.end_after_ego_go_s)
    conflicts: dict = {}
    for k in range(n_max):
        t = k * DT_S
        activate(vehicles, t)
        if end_index is None and ego.granted_t is not None and t >= ego.granted_t + ego.reaction + end_delay:
            arr = [v.stop_t for v in vehicles if v.asked]
            if all(a is not None for a in arr) and t >= max(arr, default=0.0) + cfg.end_after_arrival_s:
                end_index = k
            elif t >= ego.granted_t + ego.reaction + end_delay + 6.0:  # an asked vehicle is stuck: stop anyway
                end_index = k
        for v in vehicles:
            if v.active:
                v.rows.append((k, v.s, v.v))  # poses are looked up once per vehicle after the run
        if end_index is not None and k >= end_index + FUTURE_STEPS + 1:
            break
        step_vehicles(vehicles, t, cfg, DT_S, conflicts)
    else:
        raise RuntimeError(f"seed {seed}: scenario did not finish in {cfg.max_sim_s} s (deadlock?)")
    # the clip starts 2.5-4 s before the first arrival of the ego or an asked vehicle (earlier: burn-in)
    first = [v.stop_t for v in vehicles if (v is ego or v.asked) and v.stop_t is not None]
    k0 = 0 if not first else max(0, int(round((min(first) - rng.uniform(*cfg.lead_in_s)) / DT_S)))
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
                    end_index - k0, tuple(shift(vehicles[i].stop_t) for i in keep),
                    tuple(vehicles[i].asked for i in keep), k0)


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
