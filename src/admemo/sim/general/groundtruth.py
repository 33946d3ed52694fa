"""Ground-truth tests from a clip's tracks and ``clip.meta["map"]`` (no simulator internals), for annotators.

All positions are world-frame metres; ``t_index`` is a timeline index. Lanes are the map's polylines
with their widths; a point is in a lane when it is within half the lane width of the polyline (and
not beyond its ends). The conflict zones are the intersection box and the crosswalks.
"""

from __future__ import annotations

import numpy as np

from admemo.schema.clip import AGENT_STATES, DT_S


def _seg_dist(pts: np.ndarray, p: np.ndarray) -> float:
    a, b = pts[:-1], pts[1:]
    ab = b - a
    u = np.clip(((p - a) * ab).sum(1) / np.maximum((ab * ab).sum(1), 1e-12), 0.0, 1.0)
    return float(np.min(np.linalg.norm(a + u[:, None] * ab - p, axis=1)))


def _inside(poly, p) -> bool:
    """Point in polygon (even-odd rule)."""
    poly = np.asarray(poly, float)
    x, y = p
    inside = False
    for (x0, y0), (x1, y1) in zip(poly, np.roll(poly, -1, 0)):
        if (y0 > y) != (y1 > y) and x < x0 + (y - y0) * (x1 - x0) / (y1 - y0):
            inside = not inside
    return inside


def lane_at(clip, xy) -> str | None:
    """Id of the lane whose centre line is nearest to ``xy`` (2,) among those containing it, or None.

    In an intersection several turn lanes overlap; the nearest centre line wins."""
    p = np.asarray(xy, float)[:2]
    best = None
    for ln in clip.meta["map"]["lanes"]:
        d = _seg_dist(np.asarray(ln["pts"], float), p)
        if d <= ln["width_m"] / 2 and (best is None or d < best[0]):
            best = (d, ln["id"])
    return None if best is None else best[1]


def _agent(clip, agent_id: str) -> int:
    try:
        return clip.agents.ids.index(agent_id)
    except ValueError:
        raise KeyError(f"clip {clip.clip_id!r} has no agent {agent_id!r}") from None


def agent_lane(clip, agent_id: str, t_index: int) -> str | None:
    """Lane of an agent's centre at ``t_index`` (None off the lanes or when the agent is not valid then)."""
    j = _agent(clip, agent_id)
    if not clip.agents.valid[j, t_index]:
        return None
    return lane_at(clip, clip.agents.xyz_m[j, t_index, :2])


def in_ego_path(clip, agent_id: str, t_index: int, horizon_s: float = 4.0, margin_m: float = 0.3) -> bool:
    """Is the agent's box (at ``t_index``, held still) within the corridor the ego sweeps over the next
    ``horizon_s`` (its actual future track, ego width 2.0 m + ``margin_m`` each side)?"""
    j = _agent(clip, agent_id)
    a = clip.agents
    if not a.valid[j, t_index]:
        return False
    e = clip.ego
    n = int(round(horizon_s / DT_S))
    path = e.xyz_m[t_index:t_index + n + 1, :2]
    if len(path) < 2 or np.linalg.norm(path[-1] - path[0]) < 0.5:
        return False
    half = 1.0 + margin_m + 0.5 * float(np.hypot(*a.size_lwh_m[j, :2])) * 0.75
    return _seg_dist(path, a.xyz_m[j, t_index, :2]) <= half


def in_conflict_zone(clip, agent_id: str, t_index: int) -> str | None:
    """Id of the conflict zone (intersection ``"box"``, ``"crosswalk<k>"``) holding the agent's centre, or None."""
    j = _agent(clip, agent_id)
    if not clip.agents.valid[j, t_index]:
        return None
    p = clip.agents.xyz_m[j, t_index, :2]
    for z in clip.meta["map"]["conflict_zones"]:
        if _inside(z["polygon"], p):
            return z["id"]
    return None


def light_state(clip, light_id: str, t_index: int) -> str:
    """State name ("red", "yellow", "green"; "" for none) of a light agent at ``t_index``."""
    j = _agent(clip, light_id)
    st = clip.agents.states
    return "" if st is None else AGENT_STATES[int(st[j, t_index])]


def ego_light(clip) -> str | None:
    """Id of the light controlling the ego's starting lane (None when there is none)."""
    lane = clip.meta.get("ego_lane")
    for L in clip.meta["map"]["lights"]:
        if lane in L["lanes"]:
            return L["id"]
    return None
