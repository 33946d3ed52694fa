"""Closed-loop episodes: the agent drives the ego, batched over episodes (docs/closed-loop.md).

An episode starts from a test clip's scenario seed (``clip.meta["seed"]``; the builder's
``scenario_seed``) at the clip's first keyframe: the world is replayed by the simulator up to
there (so open- and closed-loop numbers are on the same scenes), then at every keyframe (0.4 s)
the driver gets an :class:`Observation` (the rendered frames of the clip's rig, its own past
trajectory, its own memory) and returns a trajectory; the ego executes the first 0.4 s of it
through the unicycle action space of the agent's spec: the trajectory's tokens give (acceleration,
curvature) controls inside the space's limits (``accel_range``, ``curv_range``), integrated at 10 Hz
from the ego's speed (each control held for ``stride`` steps). A trajectory that does not decode
makes the ego brake at 3 m/s^2 straight ahead for that step (counted in ``decode_failures``).

Drivers: :class:`PolicyDriver` (any saved model, any memory mode; one ``generate`` call per
keyframe for all running episodes) and :class:`ScriptedDriver` (a callable ``Observation -> (64, 2)
ego-frame waypoints``, no model, for tests and baselines).

An episode ends ``after_clear_s`` after the ego's box has left the intersection box, or at the end
of the logged scenario (the expert's route and times are compared over the same span). Memory mode
``reference`` is curated on the fly from the episode's own tracks (:mod:`admemo.closedloop.memory`).
There is no end-of-episode question (the logged arrival order no longer holds in closed loop).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from admemo.agent.memory import MemoryMode
from admemo.closedloop.metrics import obb_overlap
from admemo.closedloop.world import ClosedLoopWorld
from admemo.schema.clip import DT_S, HISTORY_STEPS, KEYFRAME_STRIDE, Clip
from admemo.sim.world import Scenario, WorldConfig, simulate
from admemo.trajectory.action_space import UnicycleActionSpace
from admemo.trajectory.frames import ego_to_world, world_to_ego

EXEC_STEPS = KEYFRAME_STRIDE
"""10 Hz steps executed per keyframe (0.4 s)."""
FAIL_BRAKE_MPS2 = -3.0


@dataclass
class Observation:
    """What a driver sees at a keyframe of episode ``episode`` (clip index ``k``, time ``t_s``).

    ego_xy (2,) m, ego_yaw rad, ego_speed m/s: world frame; history_xy (16, 2): past ego positions
    t0-1.5 s ... t0 in the ego frame at t0; memory: the entries this episode wrote, oldest first
    (reference entries in mode "reference"); world: the episode's world (scripted drivers may read
    the log / lane paths; a model driver reads only frames, history and memory)."""

    episode: int
    k: int
    t_s: float
    ego_xy: np.ndarray
    ego_yaw: float
    ego_speed: float
    history_xy: np.ndarray
    memory: list
    world: ClosedLoopWorld


@dataclass
class DriverOutput:
    """A driver's answer: tokens (2 C,) of the trajectory (None: did not decode), the decoded
    trajectory (64, 2) ego frame, and the texts written."""

    tokens: np.ndarray | None
    traj_xy: np.ndarray | None
    cot: str | None = None
    memory: str | None = None
    status: dict = field(default_factory=dict)


@dataclass
class EpisodeLog:
    """A finished episode: 10 Hz tracks on the clip timeline (index 0 = the clip's t = 0), the
    hand-over index ``start``, and one record per keyframe ({"k", "t_s", "pred_xy" (64, 2) world or
    None, "cot", "memory" (written by the driver), "memory_prompt" (the last 8 entries its prompt showed),
    "status", and in memory mode "reference" "reference": the entry curated on the fly})."""

    episode_id: str
    clip_id: str
    seed: int
    reactive: bool
    dt: float
    start: int
    ego_xy: np.ndarray
    ego_yaw: np.ndarray
    ego_speed: np.ndarray
    ego_lw: np.ndarray
    ego_approach: int
    ids: tuple
    xy: np.ndarray
    yaw: np.ndarray
    speed: np.ndarray
    valid: np.ndarray
    lw: np.ndarray
    approach: np.ndarray
    expert_xy: np.ndarray
    expert_yaw: np.ndarray
    lane_width_m: float
    box_half_m: float
    stop_line_dist_m: float
    keyframes: list
    decode_failures: int = 0

    @property
    def n_steps(self) -> int:
        return len(self.ego_xy) - self.start - 1

    def to_dict(self) -> dict:
        """Plain JSON (lists) for the per-episode records."""
        out = {}
        for k, v in self.__dict__.items():
            if isinstance(v, np.ndarray):
                out[k] = v.tolist()
            elif k == "keyframes":
                out[k] = [{**r, "pred_xy": None if r["pred_xy"] is None else np.round(r["pred_xy"], 3).tolist()} for r in v]
            else:
                out[k] = list(v) if isinstance(v, tuple) else v
        return out

    @staticmethod
    def from_dict(d: dict) -> "EpisodeLog":
        arr = {k: np.asarray(d[k]) for k in ("ego_xy", "ego_yaw", "ego_speed", "ego_lw", "xy", "yaw", "speed", "valid",
                                              "lw", "approach", "expert_xy", "expert_yaw")}
        V, T = len(d["ids"]), len(arr["ego_xy"])
        arr["xy"] = arr["xy"].reshape(V, T, 2)
        for k in ("yaw", "speed", "valid"):
            arr[k] = arr[k].reshape(V, T)
        arr["valid"] = arr["valid"].astype(bool)
        arr["lw"] = arr["lw"].reshape(V, 2)
        arr["approach"] = arr["approach"].reshape(V).astype(int)
        kfs = [{**r, "pred_xy": None if r["pred_xy"] is None else np.asarray(r["pred_xy"])} for r in d["keyframes"]]
        rest = {k: d[k] for k in d if k not in arr and k != "keyframes"}
        rest["ids"] = tuple(rest["ids"])
        return EpisodeLog(**rest, **arr, keyframes=kfs)


def integrate(actions: np.ndarray, stride: int, xy, yaw: float, v0: float, n: int = EXEC_STEPS, dt: float = DT_S):
    """Execute unicycle controls (C, 2) [m/s^2, 1/m] for ``n`` 10 Hz steps from a world pose.

    Control ``c`` is held for ``stride`` steps (``stride`` = 1: exactly the action space's integrator).
    Returns positions (n, 2), headings (n,), speeds (n,)."""
    p, th, v = np.asarray(xy, float).copy(), float(yaw), float(v0)
    P, H, S = np.zeros((n, 2)), np.zeros(n), np.zeros(n)
    for i in range(n):
        a, kappa = actions[min(i // stride, len(actions) - 1)]
        v = max(v + a * dt, 0.0)
        th = th + kappa * v * dt
        p = p + v * dt * np.array([np.cos(th), np.sin(th)])
        P[i], H[i], S[i] = p, th, v
    return P, H, S


class ScriptedDriver:
    """A driver from a callable ``Observation -> (64, 2) ego-frame waypoints`` (no model).

    The waypoints are quantised into the action space's tokens (``encode``, within its limits), as a
    model's output would be; ``memory_fn`` (optional) writes a memory text per observation; ``memory_mode``
    "reference" makes the episode curate reference memory on the fly (the observation's ``memory``)."""

    def __init__(self, fn: Callable[[Observation], np.ndarray], action_space: UnicycleActionSpace | None = None,
                 memory_fn: Callable[[Observation], str | None] | None = None,
                 memory_mode: MemoryMode | str | None = None,
                 reference_kind: str = "memory"):
        self.fn, self.A, self.memory_fn = fn, action_space or UnicycleActionSpace(), memory_fn
        self.memory_mode = MemoryMode(memory_mode or (MemoryMode.ours if memory_fn else MemoryMode.none))
        self.reference_kind = reference_kind

    def drive(self, obs: list[Observation]) -> list[DriverOutput]:
        out = []
        for o in obs:
            tok = self.A.encode(np.asarray(self.fn(o), float), o.ego_speed)
            out.append(DriverOutput(tok, self.A.decode(tok, o.ego_speed), None,
                                    self.memory_fn(o) if self.memory_fn else None))
        return out


def scenario_for(clip: Clip, cfg: WorldConfig | None = None) -> Scenario:
    """Re-simulate the scenario of a built clip from ``clip.meta["seed"]`` and check that it is the clip's."""
    from admemo.errors import AdmemoError

    seed = clip.meta.get("seed")
    if seed is None:
        raise AdmemoError(f"clip {clip.clip_id!r}: meta has no scenario 'seed' (not built by admemo data allway)")
    sc = simulate(int(seed), cfg)
    n = min(clip.num_t, sc.xy_m.shape[1])
    err = float(np.abs(sc.xy_m[0, :n] - clip.ego.xyz_m[:n, :2]).max()) if n else np.inf
    if err > 1e-3:
        raise AdmemoError(f"clip {clip.clip_id!r}: re-simulating seed {seed} does not give the clip's ego track "
                          f"(max error {err:.3g} m): world settings differ from the build's (pass the manifest's world)")
    return sc


def _history(world: ClosedLoopWorld, k: int) -> np.ndarray:
    xy = np.stack(world.rec["ego_xy"])
    idx = np.clip(np.arange(k - HISTORY_STEPS + 1, k + 1), 0, len(xy) - 1)
    return world_to_ego(xy[idx], xy[k], float(world.rec["ego_yaw"][k]))


def run_episodes(driver, scenarios: list[Scenario], cfg: WorldConfig, clip_ids: list[str] | None = None,
                 reactive: bool = True, after_clear_s: float = 1.0, start: int | list[int] = HISTORY_STEPS - 1,
                 reference_writer=None, on_keyframe=None) -> list[EpisodeLog]:
    """Run one episode per scenario, all keyframes batched: one ``driver.drive`` call per keyframe.

    driver: :class:`PolicyDriver` or :class:`ScriptedDriver` (anything with ``drive(list[Observation])`` and
    ``memory_mode``). start: clip index of the hand-over (the clip's first keyframe; one for all, or one per
    scenario). reference_writer:
    ``(world, k, kind) -> entry`` for memory mode "reference" (default: :func:`admemo.closedloop.memory.causal_entry`;
    the entry of keyframe k, like a written one, is in the prompts from keyframe k + 1 on).
    """
    from admemo.closedloop.memory import causal_entry

    writer = reference_writer or causal_entry
    clip_ids = clip_ids or [f"seed-{sc.seed}" for sc in scenarios]
    starts = [start] * len(scenarios) if isinstance(start, int) else list(start)
    if len(starts) != len(scenarios):
        raise ValueError(f"run_episodes: {len(starts)} hand-over indices for {len(scenarios)} scenarios")
    worlds = [ClosedLoopWorld(sc, cfg, k, reactive) for sc, k in zip(scenarios, starts)]
    ends = [sc.xy_m.shape[1] - 1 for sc in scenarios]
    memory = [[] for _ in scenarios]
    kf_recs = [[] for _ in scenarios]
    fails = [0] * len(scenarios)
    entered = [False] * len(scenarios)
    clear_k = [None] * len(scenarios)
    A = getattr(driver, "A", UnicycleActionSpace())
    mode = MemoryMode(driver.memory_mode)
    running = list(range(len(scenarios)))
    while running:
        obs = []
        for e in running:
            w = worlds[e]
            xy, yaw, _ = w.ego_state
            hist = _history(w, w.k)
            v0 = float(np.linalg.norm(hist[-1] - hist[-2]) / DT_S)  # as the decoder's v0 (HistoryTokenizer.current_speed)
            obs.append(Observation(e, w.k, w.t_s, xy, yaw, v0, hist, list(memory[e]), w))
        outs = driver.drive(obs)
        for o, out in zip(obs, outs):
            e, w = o.episode, worlds[o.episode]
            if out.tokens is None:
                fails[e] += 1
                actions = np.array([[FAIL_BRAKE_MPS2, 0.0]])
                stride = 1
            else:
                actions, stride = A.tokens_to_action(np.asarray(out.tokens)), A.stride
            if mode.feeds_own_entries:  # the entry of (t - 0.4 s, t], seen from the next keyframe on
                memory[e].append(mode.entry(out.cot, out.memory))
            kf_recs[e].append({"k": o.k, "t_s": o.t_s, "cot": out.cot, "memory": out.memory,
                               "memory_prompt": list(o.memory[-8:]), "status": out.status,
                               "pred_xy": None if out.traj_xy is None else ego_to_world(out.traj_xy, o.ego_xy, o.ego_yaw)})
            if mode is MemoryMode.reference:  # curated from the tracks up to now, like a written entry
                memory[e].append(writer(w, w.k, getattr(driver, "reference_kind", "memory")))
                kf_recs[e][-1]["reference"] = memory[e][-1]
            P, H, S = integrate(actions, stride, o.ego_xy, o.ego_yaw, o.ego_speed)
            for i in range(EXEC_STEPS):
                if w.k >= ends[e]:
                    break
                w.advance(P[i], H[i], S[i])
                over = bool(obb_overlap(P[i], H[i], w.ego_lw, np.zeros(2), 0.0, np.full(2, 2 * w.inter.box_half_m)))
                front = P[i] + w.ego_lw[0] / 2 * np.array([np.cos(H[i]), np.sin(H[i])])
                entered[e] |= bool((np.abs(front) <= w.inter.box_half_m).all())
                if entered[e] and not over and clear_k[e] is None:
                    clear_k[e] = w.k
            if on_keyframe is not None:
                on_keyframe(e, w)
        for e in running:
            if worlds[e].k >= ends[e] or (clear_k[e] is not None and worlds[e].k >= clear_k[e] + round(after_clear_s / DT_S)):
                getattr(getattr(driver, "cameras", None), "forget", lambda w: None)(worlds[e])
        running = [e for e in running if worlds[e].k < ends[e]
                   and not (clear_k[e] is not None and worlds[e].k >= clear_k[e] + round(after_clear_s / DT_S))]
    return [_log(worlds[e], scenarios[e], clip_ids[e], starts[e], kf_recs[e], fails[e]) for e in range(len(scenarios))]


def _log(w: ClosedLoopWorld, sc: Scenario, clip_id: str, start: int, kfs: list, fails: int) -> EpisodeLog:
    a = w.arrays()
    T = len(a["ego_xy"])
    exy, eyaw = sc.xy_m[0, :T], sc.yaw_rad[0, :T]
    I = w.inter
    return EpisodeLog(f"{clip_id}-{'r' if w.reactive else 'nr'}", clip_id, int(sc.seed), w.reactive, DT_S, start,
                      a["ego_xy"], a["ego_yaw"], a["ego_speed"], w.ego_lw, 0, tuple(w.ids), a["xy"], a["yaw"],
                      a["speed"], a["valid"], w.lw, w.approach, exy, eyaw, I.lane_width_m, I.box_half_m,
                      I.stop_line_dist_m, kfs, fails)
