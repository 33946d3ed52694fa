"""Reference memory curated on the fly from an episode's own tracks (memory mode "reference").

The curation's writer (:mod:`admemo.curation.allway`: stops by ``CURATION`` on finite-difference
speeds, arrival = start of the last stop, roles from headings, the six states of ``state_at``,
the entry grammar of ``format_entry``) applied at each keyframe to the tracks recorded *so far*.
Causal departures from the offline curation (docs/closed-loop.md): "almost arrives" needs the time
of a future arrival, so a vehicle that has not stopped yet "approaches"; ordinals are counted
over the vehicles seen so far; roles are taken relative to the ego's heading at the clip start;
statements are not filtered by visibility.
"""

from __future__ import annotations

import numpy as np

from admemo.curation.allway import ORDINALS, VehicleEvents, _role, cot_text, state_at
from admemo.curation.memory import EGO, format_entry, vehicle_name
from admemo.geometry import CURATION, stop_runs, track_speeds
from admemo.schema.clip import DT_S, KEYFRAME_STRIDE

_BASE = {"ahead": "ahead car", "left": "left car", "right": "right car", "same": "ego-lane car"}


def _events(t: np.ndarray, speed: np.ndarray, valid: np.ndarray, name: str, track: int) -> VehicleEvents | None:
    idx = np.flatnonzero(valid)
    if not len(idx):
        return None
    runs = stop_runs(speed[idx], CURATION)
    if runs:
        s0, s1 = runs[-1]
        arrive, go, at0 = float(t[idx[s0]]), (float(t[idx[s1]]) if s1 < len(idx) else None), bool(idx[s0] == 0)
    else:
        arrive, go, at0 = float("inf"), None, False
    return VehicleEvents(name, arrive, go, at0, float(t[idx[0]]), float(t[idx[-1]]), track)


def causal_events(world, k: int) -> list[VehicleEvents]:
    """Events of the ego (first) and the other vehicles from the episode's tracks at clip indices 0..k."""
    t = np.arange(k + 1) * DT_S
    rec = world.rec
    ego_speed = np.asarray(rec["ego_speed"][: k + 1], float)
    out = [_events(t, ego_speed, np.ones(k + 1, bool), EGO, -1)]
    ego_yaw0 = float(rec["ego_yaw"][0])
    xy = np.stack(rec["xy"][: k + 1], 1) if len(world.ids) else np.zeros((0, k + 1, 2))
    yaw = np.stack(rec["yaw"][: k + 1], 1) if len(world.ids) else np.zeros((0, k + 1))
    valid = np.stack(rec["valid"][: k + 1], 1) if len(world.ids) else np.zeros((0, k + 1), bool)
    seen = []
    for j in range(len(world.ids)):
        idx = np.flatnonzero(valid[j])
        if not len(idx):
            continue
        spd = np.zeros(k + 1)
        spd[idx] = track_speeds(xy[j, idx])
        seen.append((int(idx[0]), j, _role(yaw[j, idx[0]] - ego_yaw0), spd))
    counts: dict[str, int] = {}
    for _, j, role, _ in seen:
        counts[role] = counts.get(role, 0) + 1
    order: dict[str, int] = {}
    for _, j, role, spd in sorted(seen):  # numbered by first appearance
        name = _BASE[role]
        if counts[role] > 1:
            order[role] = order.get(role, 0) + 1
            name = vehicle_name(name, min(order[role], len(ORDINALS)))
        ev = _events(t, spd, valid[j], name, j)
        if ev is not None:
            out.append(ev)
    return out


def causal_entry(world, k: int, kind: str = "memory") -> str:
    """The reference memory entry (or CoT, ``kind="cot"``) of the interval (t_k - 0.4 s, t_k]."""
    ev = causal_events(world, k)
    t_prev, t_cur = (k - KEYFRAME_STRIDE) * DT_S, k * DT_S
    if kind == "cot":
        return cot_text(ev, t_cur, t_prev)
    return format_entry({v.name: s for v in ev if (s := state_at(v, t_prev, t_cur)) is not None})
