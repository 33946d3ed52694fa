"""Rule-based curation of all-way-stop clips from tracks (App. D.1).

Input: a :class:`~admemo.schema.Clip` with ego poses and other agents' cuboid tracks (no simulator
internals), so the same code runs on real data. Output: the clip with keyframes (reference memory,
CoT, future trajectory) and the arrival-order MCQ, or :class:`CurationSkip` with a named reason.

Rules: a stop is speed <= 0.3 m/s for >= 0.2 s (speeds of agents by finite differences at 10 Hz).
A vehicle's *arrival at the crossing* is the start of its last stop; its *go* is that stop's end.
Clip filter: (1) the ego stops; (2) another vehicle stops with its stop period no more than 1 s
apart from the ego's; (3) at most one vehicle is already stopped when the clip starts.
Roles (ahead / left / right) come from each vehicle's heading relative to the ego's.
Memory entry of keyframe i describes the interval (t_{i-1}, t_i] with one of six states per
vehicle: moving towards / almost arrives at / arrives at the crossing, stays still (ego: is
stopping), seems to start moving, is passing the crossing.
"""

from __future__ import annotations

import dataclasses
import itertools
import zlib
from dataclasses import dataclass

import numpy as np

from admemo.schema.clip import DT_S, FUTURE_STEPS, HISTORY_STEPS, KEYFRAME_STRIDE, MCQ, Clip, ClipError, Keyframe
from admemo.trajectory.frames import wrap_angle
from admemo.trajectory.views import future_xy

V_STOP_MPS, MIN_STOP_S, PAIR_GAP_S, TIE_S, ALMOST_S = 0.3, 0.2, 1.0, 0.5, 1.2


class CurationSkip(Exception):
    """The clip is not used; ``reason`` is a short key (counted by the builder), ``detail`` says why."""

    def __init__(self, clip_id: str, reason: str, detail: str = ""):
        self.clip_id, self.reason, self.detail = clip_id, reason, detail
        super().__init__(f"clip {clip_id!r} skipped: {reason}" + (f" ({detail})" if detail else ""))


@dataclass(frozen=True)
class VehicleEvents:
    """Stop/go events of one vehicle (times in s on the clip timeline; arrive None = never stopped)."""

    name: str  # "the car ahead", "the left car", "the ego vehicle", ...
    short: str  # "car ahead", "left car", "ego"
    arrive_s: float | None
    go_s: float | None
    stopped_at_start: bool
    first_s: float
    last_s: float


def stop_runs(speed: np.ndarray, valid: np.ndarray | None = None) -> list[tuple[int, int]]:
    """All runs [start, end) of speed <= 0.3 m/s lasting >= 0.2 s."""
    slow = speed <= V_STOP_MPS
    if valid is not None:
        slow &= valid
    runs, k, n = [], 0, len(slow)
    min_len = int(round(MIN_STOP_S / DT_S))
    while k < n:
        if slow[k]:
            e = k
            while e < n and slow[e]:
                e += 1
            if e - k >= min_len:
                runs.append((k, e))
            k = e
        else:
            k += 1
    return runs


def _agent_speed(xy: np.ndarray) -> np.ndarray:
    v = np.zeros(len(xy))
    v[1:] = np.linalg.norm(np.diff(xy, axis=0), axis=1) / DT_S
    v[0] = v[1] if len(v) > 1 else 0.0
    return v


def _role(rel_heading: float) -> str:
    r = float(wrap_angle(rel_heading))
    if abs(r) > 3 * np.pi / 4:
        return "ahead"
    if abs(r) < np.pi / 4:
        return "same"
    return "right" if r > 0 else "left"  # heading +90 deg from the ego's: it comes from the right


def vehicle_events(clip: Clip) -> list[VehicleEvents]:
    """Events of the ego (first) and every other vehicle; raises CurationSkip on bad tracks."""
    cid, t = clip.clip_id, clip.ego.t_s
    if not clip.ego.valid.all():
        raise CurationSkip(cid, "ego_gap", "ego track has invalid samples")
    runs = stop_runs(clip.ego.speed_mps)
    if not runs:
        raise CurationSkip(cid, "ego_never_stops")
    ks, ke = runs[-1]
    ego_yaw = clip.ego.yaw_rad[ks]
    out = [VehicleEvents("the ego vehicle", "ego", float(t[ks]), float(t[ke]) if ke < len(t) else None, ks == 0,
                         float(t[0]), float(t[-1]))]
    roles: dict[str, int] = {}
    a = clip.agents
    raw = []
    for j in range(a.num):
        v = a.valid[j]
        if not v.any() or a.classes[j] not in ("car", "vehicle", "truck"):
            continue
        idx = np.flatnonzero(v)
        if (np.diff(idx) > 1).any():
            gap = idx[np.argmax(np.diff(idx) > 1)]
            raise CurationSkip(cid, "track_gap", f"agent {a.ids[j]!r} has a gap after t={t[gap]:.1f}s")
        xy = a.xyz_m[j, idx, :2]
        if not np.isfinite(xy).all():
            raise CurationSkip(cid, "nan_track", f"agent {a.ids[j]!r} has NaN positions")
        sp = _agent_speed(xy)
        r = stop_runs(sp)
        if not r:
            if idx[0] == 0 or (t[idx[-1]] >= t[-1] - 3.0 and t[idx[0]] >= t[ks]):
                # moving when the clip starts (its stop, if any, came before), or appears while the ego waits
                # and is still approaching at the end: not involved
                continue
            raise CurationSkip(cid, "vehicle_never_stops", f"agent {a.ids[j]!r} never stops (rolls through)")
        s0, s1 = r[-1]
        role = _role(a.yaw_rad[j, idx[s0]] - ego_yaw)
        roles[role] = roles.get(role, 0) + 1
        raw.append((role, float(t[idx[s0]]), float(t[idx[s1]]) if s1 < len(idx) else None, idx[s0] == 0,
                    float(t[idx[0]]), float(t[idx[-1]])))
    order: dict[str, int] = {}
    for role, arr, go, at0, f, l in sorted(raw, key=lambda r: r[1]):
        base = {"ahead": "car ahead", "left": "left car", "right": "right car", "same": "car in the ego lane"}[role]
        if roles[role] > 1:
            order[role] = order.get(role, 0) + 1
            base = f"{['first', 'second', 'third', 'fourth'][order[role] - 1]} {base}"
        out.append(VehicleEvents(f"the {base}", base, arr, go, at0, f, l))
    return out


def check_filter(clip: Clip, ev: list[VehicleEvents]) -> list[VehicleEvents]:
    """Apply the three rules of App. D.1; returns the vehicles paired with the ego."""
    ego = ev[0]
    if ego.stopped_at_start:
        raise CurationSkip(clip.clip_id, "ego_stopped_at_start")
    ego_end = ego.go_s if ego.go_s is not None else ego.last_s
    paired = []
    for v in ev[1:]:
        end = v.go_s if v.go_s is not None else v.last_s
        gap = max(v.arrive_s - ego_end, ego.arrive_s - end, 0.0)
        if gap <= PAIR_GAP_S:
            paired.append(v)
    if not paired:
        raise CurationSkip(clip.clip_id, "no_cowait", "no other vehicle stops within 1 s of the ego's stop")
    if sum(v.stopped_at_start for v in ev) > 1:
        raise CurationSkip(clip.clip_id, "several_stopped_at_start")
    return paired


STATE_TEXT = ("moving towards the crossing", "almost arrives at the crossing", "arrives at the crossing",
              "stays still", "seems to start moving", "passing the crossing")


def state_at(v: VehicleEvents, t_prev: float, t_cur: float) -> int | None:
    """State index of a vehicle in the interval (t_prev, t_cur]; None when not seen yet / any more."""
    if t_cur < v.first_s or t_prev > v.last_s:
        return None
    if v.stopped_at_start and (v.go_s is None or t_cur < v.go_s):
        return 3
    if t_cur < v.arrive_s:
        return 1 if v.arrive_s - t_cur <= ALMOST_S else 0
    if t_prev < v.arrive_s <= t_cur:
        return 2
    if v.go_s is not None and t_prev < v.go_s <= t_cur:
        return 4
    if v.go_s is not None and t_cur > v.go_s:
        return 5
    return 3


def _phrase(v: VehicleEvents, state: int, plural: bool = False) -> str:
    if state == 3 and v.short == "ego":
        return "is stopping"
    if state == 0:
        return "are moving towards the crossing" if plural else "is moving towards the crossing"
    if state == 5:
        return "are passing the crossing" if plural else "is passing the crossing"
    return STATE_TEXT[state]


def _join(names: list[str]) -> str:
    return names[0] if len(names) == 1 else ", ".join(names[:-1]) + ", and " + names[-1] if len(names) > 2 else " and ".join(names)


def memory_text(vehicles: list[VehicleEvents], t_prev: float, t_cur: float) -> str:
    """One sentence per vehicle (ego last); vehicles moving towards the crossing are merged."""
    items = [(v, state_at(v, t_prev, t_cur)) for v in vehicles[1:] + vehicles[:1]]
    items = [(v, s) for v, s in items if s is not None]
    moving = [v for v, s in items if s == 0]
    sents = []
    if len(moving) > 1:
        names = [v.name for v in moving]
        sents.append(f"{_join(names)[0].upper()}{_join(names)[1:]} are moving towards the crossing.")
    for v, s in items:
        if s == 0 and len(moving) > 1:
            continue
        sents.append(f"{v.name[0].upper()}{v.name[1:]} {_phrase(v, s)}.")
    return " ".join(sents)


def cot_text(vehicles: list[VehicleEvents], t_cur: float) -> str:
    """Short ego-centric reasoning about what the ego does next and why."""
    ego = vehicles[0]
    s = state_at(ego, t_cur - KEYFRAME_STRIDE * DT_S, t_cur)
    if s in (0,):
        return "Keep driving toward the intersection and prepare to stop at the stop sign."
    if s in (1, 2):
        return "Decelerate to stop at the stop line because of the stop sign."
    if s == 3:
        busy = any(v.go_s is not None and v.go_s <= t_cur + 1e-9 and t_cur - v.go_s < 4.0 for v in vehicles[1:])
        if busy:
            return "Stay stopped to yield to the vehicle crossing the intersection."
        waiting_first = any(v.arrive_s < ego.arrive_s and (v.go_s is None or v.go_s > t_cur) for v in vehicles[1:])
        if waiting_first:
            return "Stay stopped and wait for the turn at the all-way stop."
        return "Stay stopped to complete the stop before entering the intersection."
    if s == 4:
        return "Start moving into the intersection because it is clear to go."
    return "Continue through the intersection and accelerate."


def _order_ok(order: tuple[int, ...], times: list[float]) -> bool:
    """Does 'a >= b >= c ...' hold: each event no later than the next, ties within 0.5 s allowed?"""
    return all(times[a] - times[b] <= TIE_S + 1e-9 for a, b in zip(order, order[1:]))


def arrival_mcq(paired: list[VehicleEvents], ego: VehicleEvents, t_vqa: float, rng: np.random.Generator) -> MCQ:
    """The arrival-order question of App. D.1 (two vehicles: who arrived first; three+: six orders)."""
    vs = [ego] + paired
    times = [v.arrive_s if not v.stopped_at_start else v.first_s for v in vs]
    ago = [t_vqa - x for x in times]
    if len(vs) == 2:
        o = vs[1]
        d = times[0] - times[1]
        opts = ["The ego vehicle arrived at the crossing earlier.", f"{o.name[0].upper()}{o.name[1:]} arrived at the crossing earlier.",
                "Both arrived at the crossing within 0.5 seconds of each other."]
        truth = [d < -TIE_S, d > TIE_S, abs(d) <= TIE_S]
        perm = rng.permutation(3)
        options = tuple(opts[i] for i in perm)
        correct = tuple(int(k) for k, i in enumerate(perm) if truth[i])
        question = ("Which vehicle arrived at the crossing earlier, the ego vehicle or " + o.name
                    + "? Arrivals within 0.5 seconds of each other count as simultaneous.")
        rel = "=" if abs(d) <= TIE_S else (">" if d < 0 else "<")
        rationale = (f"According to the history, the ego vehicle arrives at the crossing {ago[0]:.1f} seconds ago and "
                     f"{o.name} arrives at the crossing {ago[1]:.1f} seconds ago, so ego {rel} {o.short}.")
    else:
        ev_order = rng.permutation(len(vs))  # numbering of the events in the question
        num = {int(v): k + 1 for k, v in enumerate(ev_order)}
        lines = [f"{k + 1}. {vs[v].short} arrives at the crossing" for k, v in enumerate(ev_order)]
        perms = list(itertools.permutations(range(len(vs))))
        good = [p for p in perms if _order_ok(p, times)]
        bad = [p for p in perms if not _order_ok(p, times)]
        if len(perms) <= 6:
            chosen = perms
        else:  # 4+ vehicles: six options, one or two of them correct when possible
            n_g = min(len(good), max(1, 6 - len(bad)), 2) if len(bad) >= 4 else 6 - len(bad)
            g = [good[i] for i in rng.choice(len(good), n_g, replace=False)]
            b = [bad[i] for i in rng.choice(len(bad), 6 - len(g), replace=False)]
            chosen = g + b
        chosen = [chosen[i] for i in rng.permutation(len(chosen))]
        options = tuple(" >= ".join(str(num[v]) for v in p) for p in chosen)
        correct = tuple(k for k, p in enumerate(chosen) if _order_ok(p, times))
        question = ("Determine the chronological arrival order of the following vehicles at the crossing. Here, "
                    "'>' means that the event on the left occurred more than 0.5 seconds earlier, while '=' means that "
                    "the two events occurred within 0.5 seconds of each other; '>=' means 'no later than' and allows "
                    "either relation. If multiple answers apply, choose any correct one. " + " ".join(lines))
        srt = sorted(range(len(vs)), key=lambda i: times[i])
        rel = " ".join(f"{num[a]} {'=' if times[b] - times[a] <= TIE_S else '>'}" for a, b in zip(srt, srt[1:]))
        facts = ", ".join(f"{vs[i].name} arrives at the crossing ({num[i]}) {ago[i]:.1f} seconds ago" for i in srt[::-1])
        rationale = f"According to the history, {facts}. So the order is {rel} {num[srt[-1]]}."
    letters = ", ".join(MCQ.letter(i) for i in correct)
    return MCQ(question, options, correct, rationale + f" Thus, the answer is {letters.split(', ')[0]}.")


def curate_allway(clip: Clip, seed: int = 0) -> Clip:
    """Label a tracks-only clip; raises CurationSkip (reason) or ClipError (schema)."""
    try:
        clip.validate()
    except ClipError as e:
        raise CurationSkip(clip.clip_id, "invalid_tracks", str(e)) from e
    ev = vehicle_events(clip)
    paired = check_filter(clip, ev)
    t = clip.ego.t_s
    n = len(t)
    end = clip.vqa_index if clip.vqa_index is not None else n - FUTURE_STEPS - 1
    first = HISTORY_STEPS - 1
    kf_idx = list(range(first, min(end, n - FUTURE_STEPS - 1), KEYFRAME_STRIDE))
    if len(kf_idx) < 2:
        raise CurationSkip(clip.clip_id, "too_short", f"{len(kf_idx)} keyframes")
    vqa = kf_idx[-1] + KEYFRAME_STRIDE
    if vqa >= n:
        raise CurationSkip(clip.clip_id, "too_short", "no room for the VQA frame")
    if ev[0].arrive_s > t[kf_idx[-1]]:
        raise CurationSkip(clip.clip_id, "ego_stops_after_last_keyframe")
    vehicles = [ev[0]] + [v for v in ev[1:]]
    kfs = []
    for k in kf_idx:
        tc = float(t[k])
        kfs.append(Keyframe(k, memory_text(vehicles, tc - KEYFRAME_STRIDE * DT_S, tc), cot_text(vehicles, tc),
                            future_xy(clip, k)))
    rng = np.random.default_rng([seed, zlib.crc32(clip.clip_id.encode())])
    mcq = arrival_mcq(paired, ev[0], float(t[vqa]), rng)
    if len(mcq.correct) == len(mcq.options):
        raise CurationSkip(clip.clip_id, "trivial_mcq", "every option is correct (all arrivals tie)")
    meta = dict(clip.meta, n_paired=len(paired), cowait_s=_cowait(ev[0], paired),
                arrivals={v.short: v.arrive_s for v in ev}, goes={v.short: v.go_s for v in ev})
    return dataclasses.replace(clip, keyframes=tuple(kfs), mcq=mcq, vqa_index=vqa, meta=meta).validate()


def _cowait(ego: VehicleEvents, others: list[VehicleEvents]) -> float:
    """Longest time (s) the ego and another vehicle stand still at the same time."""
    e1 = ego.go_s if ego.go_s is not None else ego.last_s
    best = 0.0
    for v in others:
        v0 = v.first_s if v.stopped_at_start else v.arrive_s
        v1 = v.go_s if v.go_s is not None else v.last_s
        best = max(best, min(e1, v1) - max(ego.arrive_s, v0))
    return float(best)
