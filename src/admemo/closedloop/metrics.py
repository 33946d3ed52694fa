"""Closed-loop metrics of an all-way-stop episode: pure functions over arrays (docs/closed-loop.md).

Inputs are 10 Hz tracks in the world frame of the intersection (centre at the origin, approach
``a`` rotated by ``a * 90 deg`` from the south approach, :mod:`admemo.sim.geometry`): positions
``(T, 2)`` / ``(V, T, 2)`` m, headings rad, speeds m/s, ``valid`` masks. Each metric follows a
trusted simulator's definition; the numbers below are those simulators' (or, where marked,
choices of this module):

- stop sign (CARLA leaderboard ``RunningStopTest``): the ego is *affected* while any point from its
  centre to its front (0.5 m steps, CARLA's ``WAYPOINT_STEP``) lies in the stop zone; the stop is
  completed when its speed drops below 0.1 m/s (``SPEED_THRESHOLD``) while affected; leaving the
  zone without it is one infraction. The zone (CARLA: the sign's trigger volume) is the ego's lane,
  ``STOP_ZONE_M`` = 3 m deep, ending at the stop line (choice).
- right of way (this library's FCFS rule, the rule the simulated drivers follow): the ego's front
  enters the box while another vehicle waits with precedence: it arrived (stopped in its zone, as
  above) before the ego's entry and has not entered the box yet, and it arrived more than 0.5 s
  before the ego (or the ego never stopped), or within 0.5 s and on the ego's right.
- collisions: the separating-axis test on the oriented boxes; at fault as nuPlan
  (``no_ego_at_fault_collisions``): the ego moves (> 0.05 m/s, nuPlan's stopped threshold) and the
  other is stopped or ahead (its centre within 30 deg of the ego's heading seen from the ego's rear
  axle, taken 0.3 L behind the box centre; nuPlan's lateral collisions are not at fault here: no lanes).
- TTC (nuPlan ``time_to_collision_within_bound``): while the ego moves, the ego and every agent not
  behind it (> 150 deg off its heading) and not already overlapping are projected at constant
  velocity for 0.1 ... 0.9 s (every step below 0.95 s); any overlap is a violation.
- progress (nuPlan ``ego_progress_along_expert_route``): arc length gained along the expert's path,
  divided by the expert's own; 1 when the expert moves less than 2 m; clipped to [0, 1], rounded to 1e-4;
  ``making progress`` (nuPlan ``ego_is_making_progress``) is ratio >= 0.2.
- time to clear: from the episode start until the ego's box, after its front has entered the box,
  no longer overlaps it; never cleared = "stuck".
- comfort (nuPlan ``ego_is_comfortable``): longitudinal acceleration in [-4.05, 2.40] m/s^2, |lateral
  acceleration| <= 4.89 m/s^2, |yaw rate| <= 0.95 rad/s, |yaw acceleration| <= 1.93 rad/s^2,
  |longitudinal jerk| <= 4.13 m/s^3, |jerk| <= 8.37 m/s^3; derivatives by a Savitzky-Golay filter
  (order 2, window 5 samples), as nuPlan's ``approximate_derivatives``.
- score (nuPlan / NAVSIM PDM style): ``no at-fault collision x no stop infraction x no right-of-way
  violation x making progress x (5 progress + 5 TTC + 2 comfort) / 12`` (NAVSIM's weights).
"""

from __future__ import annotations

import math

import numpy as np

STOP_SPEED_MPS = 0.1
STOP_ZONE_M = 3.0
POINT_STEP_M = 0.5
TIE_S = 0.5
STOPPED_MPS = 0.05
AHEAD_DEG, BEHIND_DEG = 30.0, 150.0
REAR_AXLE_FRAC = 0.3
TTC_S, TTC_STEP_S = 0.95, 0.1
MIN_EXPERT_PROGRESS_M, MAKING_PROGRESS = 2.0, 0.2
COMFORT = {"min_lon_accel": -4.05, "max_lon_accel": 2.40, "max_abs_lat_accel": 4.89, "max_abs_yaw_rate": 0.95,
           "max_abs_yaw_accel": 1.93, "max_abs_lon_jerk": 4.13, "max_abs_mag_jerk": 8.37}
WEIGHTS = {"progress": 5.0, "ttc": 5.0, "comfort": 2.0}


# -- geometry -----------------------------------------------------------------------------------
def obb_overlap(c1, yaw1, lw1, c2, yaw2, lw2) -> np.ndarray:
    """Separating-axis test of oriented rectangles, broadcast over leading axes.

    c: (..., 2) centres m; yaw: (...) rad; lw: (..., 2) length, width m. True where they overlap
    (touching counts). Four candidate axes: the two edge normals of each box."""
    c1, c2 = np.asarray(c1, float), np.asarray(c2, float)
    lw1, lw2 = np.asarray(lw1, float), np.asarray(lw2, float)
    yaw1, yaw2 = np.asarray(yaw1, float), np.asarray(yaw2, float)
    u1 = np.stack([np.cos(yaw1), np.sin(yaw1)], -1)
    v1 = np.stack([-np.sin(yaw1), np.cos(yaw1)], -1)
    u2 = np.stack([np.cos(yaw2), np.sin(yaw2)], -1)
    v2 = np.stack([-np.sin(yaw2), np.cos(yaw2)], -1)
    d = c2 - c1
    h1l, h1w, h2l, h2w = lw1[..., 0] / 2, lw1[..., 1] / 2, lw2[..., 0] / 2, lw2[..., 1] / 2
    sep = np.zeros(np.broadcast_shapes(d.shape[:-1], h1l.shape, h2l.shape), bool)
    for ax in (u1, v1, u2, v2):
        r1 = h1l * np.abs((u1 * ax).sum(-1)) + h1w * np.abs((v1 * ax).sum(-1))
        r2 = h2l * np.abs((u2 * ax).sum(-1)) + h2w * np.abs((v2 * ax).sum(-1))
        sep |= np.abs((d * ax).sum(-1)) > r1 + r2
    return ~sep


def heading(yaw) -> np.ndarray:
    yaw = np.asarray(yaw, float)
    return np.stack([np.cos(yaw), np.sin(yaw)], -1)


def front_points(xy, yaw, length_m: float, step_m: float = POINT_STEP_M) -> np.ndarray:
    """(..., P, 2) points from the box centre to its front, ``step_m`` apart (the front included)."""
    n = int(np.ceil(length_m / 2 / step_m)) + 1
    u = np.minimum(np.arange(n) * step_m, length_m / 2)
    return np.asarray(xy, float)[..., None, :] + u[:, None] * heading(yaw)[..., None, :]


def stop_zone(approach: int, lane_width_m: float, stop_line_dist_m: float, depth_m: float = STOP_ZONE_M):
    """The stop zone of ``approach`` as (centre (2,), yaw, (length, width)): the inbound lane,
    ``depth_m`` deep, ending at the stop line (the long side along the lane)."""
    c, s = np.cos(approach * np.pi / 2), np.sin(approach * np.pi / 2)
    centre = np.array([lane_width_m / 2, -stop_line_dist_m - depth_m / 2]) @ np.array([[c, s], [-s, c]])
    return centre, np.pi / 2 + approach * np.pi / 2, np.array([depth_m, lane_width_m])


def in_rect(points, centre, yaw, lw) -> np.ndarray:
    """Are points (..., 2) inside the rectangle (centre (2,), yaw, (length, width))? (borders inside)."""
    d = np.asarray(points, float) - np.asarray(centre, float)
    u, v = heading(yaw), heading(yaw + np.pi / 2)
    return (np.abs(d @ u) <= lw[0] / 2 + 1e-9) & (np.abs(d @ v) <= lw[1] / 2 + 1e-9)


def in_zone(xy, yaw, length_m: float, zone) -> np.ndarray:
    """(T,) bool: some point from centre to front is in the zone (CARLA's ``is_actor_affected_by_stop``)."""
    return in_rect(front_points(xy, yaw, length_m), *zone).any(-1)


def front_in_box(xy, yaw, length_m: float, box_half_m: float) -> np.ndarray:
    """(T,) bool: the box's front centre is inside the intersection square |x|, |y| <= box_half_m."""
    f = np.asarray(xy, float) + length_m / 2 * heading(yaw)
    return (np.abs(f) <= box_half_m).all(-1)


def _first(mask) -> int:
    m = np.asarray(mask, bool)
    return int(np.argmax(m)) if m.any() else -1


# -- stop sign, right of way ----------------------------------------------------------------------
def stop_sign_infraction(xy, yaw, speed, length_m: float, zone, valid=None) -> dict:
    """CARLA ``RunningStopTest`` over one track: (T, 2) m, (T,) rad, (T,) m/s.

    Returns {"infraction": left the zone without a stop, "entered": ever affected, "stopped":
    completed the stop, "exit_index": first sample after the affected run (-1: none)}. Only the
    first visit of the zone counts (one sign per approach)."""
    aff = in_zone(xy, yaw, length_m, zone)
    if valid is not None:
        aff &= np.asarray(valid, bool)
    i0 = _first(aff)
    if i0 < 0:
        return {"infraction": False, "entered": False, "stopped": False, "exit_index": -1}
    rest = ~aff[i0:]
    i1 = i0 + _first(rest) if rest.any() else -1
    run = slice(i0, i1 if i1 >= 0 else len(aff))
    stopped = bool((np.asarray(speed, float)[run] < STOP_SPEED_MPS).any())
    return {"infraction": bool(i1 >= 0 and not stopped), "entered": True, "stopped": stopped, "exit_index": i1}


def arrival_index(xy, yaw, speed, length_m: float, zone, valid=None) -> int:
    """First sample at which the vehicle has stopped (< 0.1 m/s) while affected by its stop zone; -1: never."""
    aff = in_zone(xy, yaw, length_m, zone) & (np.asarray(speed, float) < STOP_SPEED_MPS)
    if valid is not None:
        aff &= np.asarray(valid, bool)
    return _first(aff)


def entry_index(xy, yaw, length_m: float, box_half_m: float, valid=None) -> int:
    """First sample with the front in the box; -1: never."""
    m = front_in_box(xy, yaw, length_m, box_half_m)
    if valid is not None:
        m &= np.asarray(valid, bool)
    return _first(m)


def right_of_way_violation(ego_approach: int, ego_arrive: int, ego_entry: int, approaches, arrives, entries,
                           dt: float = 0.1, tie_s: float = TIE_S) -> list[int]:
    """Indices of the vehicles that had precedence over the ego when its front entered the box.

    Sample indices (-1 = never): ``ego_arrive`` / ``arrives`` (V,) the first full stop in the zone,
    ``ego_entry`` / ``entries`` (V,) the first sample with the front in the box. A vehicle waits at
    the ego's entry when it arrived at or before it and enters later (or never); it has precedence
    when it arrived more than ``tie_s`` before the ego, the ego never stopped, or it arrived within
    ``tie_s`` and is on the ego's right (approach ``ego_approach + 1``). Empty list: no violation
    (also when the ego never enters)."""
    if ego_entry < 0:
        return []
    out = []
    for v, (a, arr, ent) in enumerate(zip(approaches, arrives, entries)):
        if arr < 0 or arr > ego_entry or 0 <= ent <= ego_entry:
            continue
        earlier = ego_arrive < 0 or arr < ego_arrive - tie_s / dt - 1e-9
        tied_right = ego_arrive >= 0 and abs(arr - ego_arrive) <= tie_s / dt + 1e-9 and a == (ego_approach + 1) % 4
        if earlier or tied_right:
            out.append(v)
    return out


# -- collisions, TTC ------------------------------------------------------------------------------
def _bearing_deg(ego_xy, ego_yaw, length_m, other_xy) -> np.ndarray:
    """Angle (deg, 0..180) between the ego's heading and the direction from its rear axle to the other."""
    h = heading(ego_yaw)
    rear = np.asarray(ego_xy, float) - REAR_AXLE_FRAC * length_m * h
    d = np.asarray(other_xy, float) - rear
    cosang = (d * h).sum(-1) / np.maximum(np.linalg.norm(d, axis=-1), 1e-9)
    return np.degrees(np.arccos(np.clip(cosang, -1, 1)))


def collisions(ego_xy, ego_yaw, ego_speed, ego_lw, xy, yaw, speed, lw, valid) -> list[dict]:
    """One record per agent the ego touches (first contact): {"agent", "index", "at_fault"}.

    Ego (T, 2), (T,), (T,), (2,); agents (V, T, 2), (V, T), (V, T), (V, 2), valid (V, T)."""
    hit = obb_overlap(ego_xy[None], ego_yaw[None], np.asarray(ego_lw)[None, None], xy, yaw,
                      np.asarray(lw)[:, None]) & np.asarray(valid, bool)
    out = []
    for v in range(hit.shape[0]):
        k = _first(hit[v])
        if k < 0:
            continue
        moving = ego_speed[k] > STOPPED_MPS
        ahead = _bearing_deg(ego_xy[k], ego_yaw[k], ego_lw[0], xy[v, k]) <= AHEAD_DEG
        out.append({"agent": v, "index": k, "at_fault": bool(moving and (speed[v, k] <= STOPPED_MPS or ahead))})
    return out


def ttc_violations(ego_xy, ego_yaw, ego_speed, ego_lw, xy, yaw, speed, lw, valid, step_s: float = TTC_STEP_S,
                   bound_s: float = TTC_S) -> np.ndarray:
    """(T,) bool: a constant-velocity projection finds a collision within ``bound_s`` (steps 0.1 ... < 0.95 s)."""
    ego_xy, xy = np.asarray(ego_xy, float), np.asarray(xy, float)
    taus = np.arange(1, int(np.ceil(bound_s / step_s - 1e-9))) * step_s  # 0.1 ... 0.9
    lw_e, lw_o = np.asarray(ego_lw)[None, None], np.asarray(lw)[:, None]
    now = obb_overlap(ego_xy[None], ego_yaw[None], lw_e, xy, yaw, lw_o)
    behind = _bearing_deg(ego_xy[None], ego_yaw[None], ego_lw[0], xy) > BEHIND_DEG
    cand = np.asarray(valid, bool) & ~now & ~behind & (np.asarray(ego_speed) > STOPPED_MPS)[None]
    out = np.zeros(len(ego_xy), bool)
    ve, vo = ego_speed[:, None] * heading(ego_yaw), speed[..., None] * heading(yaw)
    for tau in taus:
        hit = obb_overlap((ego_xy + tau * ve)[None], ego_yaw[None], lw_e, xy + tau * vo, yaw, lw_o)
        out |= (hit & cand).any(0)
    return out


# -- progress, clearing, comfort ------------------------------------------------------------------
def arc_lengths(path_xy) -> np.ndarray:
    return np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(path_xy, axis=0), axis=1))])


def project_to_path(points, path_xy) -> np.ndarray:
    """Arc length (m) along the polyline ``path_xy`` (P, 2) of the nearest point to each of ``points`` (N, 2)."""
    p = np.asarray(path_xy, float)
    cum = arc_lengths(p)
    a, b = p[:-1], p[1:]
    ab = b - a
    L2 = np.maximum((ab * ab).sum(-1), 1e-12)
    q = np.asarray(points, float)[:, None]
    t = np.clip(((q - a) * ab).sum(-1) / L2, 0, 1)
    d = np.linalg.norm(a + t[..., None] * ab - q, axis=-1)
    i = d.argmin(1)
    return cum[i] + t[np.arange(len(i)), i] * np.sqrt(L2[i])


def progress_ratio(ego_xy, expert_xy) -> float:
    """nuPlan ``ego_progress_along_expert_route``: ego progress / expert progress along the expert's path, in [0, 1]."""
    expert_xy = np.asarray(expert_xy, float)
    keep = np.concatenate([[True], np.linalg.norm(np.diff(expert_xy, axis=0), axis=1) > 1e-6])
    route = expert_xy[keep]
    if len(route) < 2 or arc_lengths(route)[-1] < MIN_EXPERT_PROGRESS_M:
        return 1.0
    s = project_to_path(np.asarray(ego_xy, float)[[0, -1]], route)
    # rounded to 1e-4 (~5 mm over a 50 m route): the action space's quantisation must not read as a difference
    return round(float(np.clip((s[1] - s[0]) / arc_lengths(route)[-1], 0.0, 1.0)), 4)


def clear_index(xy, yaw, lw, box_half_m: float) -> int:
    """First sample after the front entered the box at which the ego's box no longer overlaps it; -1: never."""
    k = entry_index(xy, yaw, lw[0], box_half_m)
    if k < 0:
        return -1
    over = obb_overlap(xy, yaw, np.asarray(lw)[None], np.zeros(2), 0.0, np.array([2 * box_half_m, 2 * box_half_m]))
    after = ~over[k:]
    return k + _first(after) if after.any() else -1


def savgol_derivative(y, window: int, polyorder: int, deriv: int, dt: float) -> np.ndarray:
    """Savitzky-Golay derivative of a 1D signal (numpy only; equals ``scipy.signal.savgol_filter(y, window,
    polyorder, deriv, dt)`` with its default ``mode="interp"``: the edges evaluate the fit of the first / last window)."""
    y = np.asarray(y, float)
    n, half = len(y), window // 2
    if window % 2 == 0 or window > n or polyorder >= window:
        raise ValueError(f"savgol_derivative: need an odd window <= {n} samples above polyorder {polyorder}, got {window}")
    t = np.arange(window) - half
    pinv = np.linalg.pinv(np.vander(t, polyorder + 1, increasing=True))  # (polyorder + 1, window): y -> coefficients
    out = np.empty(n)
    w = math.factorial(deriv) * pinv[deriv] if deriv <= polyorder else np.zeros(window)
    out[half:n - half] = np.convolve(y, w[::-1], "valid")

    def poly_deriv(coef, at):
        if deriv > polyorder:
            return np.zeros(len(at))
        c = np.array([coef[i] * math.factorial(i) / math.factorial(i - deriv) for i in range(deriv, polyorder + 1)])
        return np.polynomial.polynomial.polyval(at, c)

    out[:half] = poly_deriv(pinv @ y[:window], t[:half])
    out[n - half:] = poly_deriv(pinv @ y[n - window:], t[window - half:])
    return out / dt ** deriv


def _deriv(y, dt, order=1):
    n = len(y)
    w = min(5, n if n % 2 else n - 1)
    if w < 3:
        return np.zeros(n)
    return savgol_derivative(y, w, 2, order, dt)


def comfort(xy, yaw, speed, dt: float = 0.1) -> dict:
    """nuPlan comfort quantities (max / min over the episode) and ``comfortable`` (all in COMFORT's bounds)."""
    yaw_u = np.unwrap(np.asarray(yaw, float))
    v = np.asarray(speed, float)
    lon = _deriv(v, dt)
    yaw_rate = _deriv(yaw_u, dt)
    yaw_acc = _deriv(yaw_u, dt, 2) if len(v) >= 5 else np.zeros(len(v))
    lat = v * yaw_rate
    lon_jerk = _deriv(lon, dt)
    mag_jerk = np.hypot(lon_jerk, _deriv(lat, dt))
    q = {"min_lon_accel": float(lon.min(initial=0)), "max_lon_accel": float(lon.max(initial=0)),
         "max_abs_lat_accel": float(np.abs(lat).max(initial=0)), "max_abs_yaw_rate": float(np.abs(yaw_rate).max(initial=0)),
         "max_abs_yaw_accel": float(np.abs(yaw_acc).max(initial=0)), "max_abs_lon_jerk": float(np.abs(lon_jerk).max(initial=0)),
         "max_abs_mag_jerk": float(np.abs(mag_jerk).max(initial=0))}
    ok = all(q[k] >= COMFORT[k] if k.startswith("min") else q[k] <= COMFORT[k] for k in COMFORT)
    return {**q, "comfortable": bool(ok)}


def composite_score(no_collision: bool, no_stop_infraction: bool, no_row_violation: bool, progress: float,
                    ttc_ok: bool, comfortable: bool) -> float:
    """Multiplicative safety terms x (5 progress + 5 TTC + 2 comfort) / 12 (NAVSIM PDM score weights)."""
    safety = float(no_collision and no_stop_infraction and no_row_violation and progress >= MAKING_PROGRESS)
    w = WEIGHTS
    return safety * (w["progress"] * progress + w["ttc"] * float(ttc_ok) + w["comfort"] * float(comfortable)) / sum(w.values())


def episode_metrics(ep) -> dict:
    """Every metric of one episode (:class:`~admemo.closedloop.episode.EpisodeLog`), over the samples
    from the hand-over (``ep.start``) to its end. Rates are 0/1 per episode (averaged over episodes)."""
    s = slice(ep.start, None)
    exy, eyaw, ev = ep.ego_xy[s], ep.ego_yaw[s], ep.ego_speed[s]
    xy, yaw, sp, va = ep.xy[:, s], ep.yaw[:, s], ep.speed[:, s], ep.valid[:, s]
    L, dt = float(ep.ego_lw[0]), float(ep.dt)
    zone = stop_zone(ep.ego_approach, ep.lane_width_m, ep.stop_line_dist_m)
    stop = stop_sign_infraction(exy, eyaw, ev, L, zone)
    # right of way on the whole timeline (a vehicle that stopped before the hand-over keeps its arrival)
    e_arr = arrival_index(ep.ego_xy, ep.ego_yaw, ep.ego_speed, L, zone)
    e_ent = entry_index(ep.ego_xy, ep.ego_yaw, L, ep.box_half_m)
    if 0 <= e_ent < ep.start:  # the expert (log) was already in the box at the hand-over: not the agent's entry
        e_ent = -1
    arrs, ents = [], []
    for v in range(len(ep.ids)):
        z = stop_zone(int(ep.approach[v]), ep.lane_width_m, ep.stop_line_dist_m)
        arrs.append(arrival_index(ep.xy[v], ep.yaw[v], ep.speed[v], float(ep.lw[v, 0]), z, ep.valid[v]))
        ents.append(entry_index(ep.xy[v], ep.yaw[v], float(ep.lw[v, 0]), ep.box_half_m, ep.valid[v]))
    row = right_of_way_violation(ep.ego_approach, e_arr, e_ent, ep.approach, arrs, ents, dt)
    col = collisions(exy, eyaw, ev, ep.ego_lw, xy, yaw, sp, ep.lw, va)
    ttc = ttc_violations(exy, eyaw, ev, ep.ego_lw, xy, yaw, sp, ep.lw, va)
    prog = progress_ratio(exy, ep.expert_xy[s])
    k_clear = clear_index(exy, eyaw, ep.ego_lw, ep.box_half_m)
    expert_clear = clear_index(ep.expert_xy[s], ep.expert_yaw[s], ep.ego_lw, ep.box_half_m)
    comf = comfort(exy, eyaw, ev, dt)
    at_fault = any(c["at_fault"] for c in col)
    score = composite_score(not at_fault, not stop["infraction"], not row, prog, not ttc.any(), comf["comfortable"])
    return {
        "stop_infraction": float(stop["infraction"]), "stop_completed": float(stop["stopped"]),
        "row_violation": float(bool(row)), "row_offenders": [ep.ids[v] for v in row],
        "collision": float(bool(col)), "at_fault_collision": float(at_fault),
        "collisions": [{"agent": ep.ids[c["agent"]], "t_s": round((c["index"] + ep.start) * dt, 6), "at_fault": c["at_fault"]}
                       for c in col],  # t_s on the clip timeline
        "ttc_violation": float(ttc.any()), "progress": prog, "making_progress": float(prog >= MAKING_PROGRESS),
        "cleared": float(k_clear >= 0), "stuck": float(k_clear < 0 and expert_clear >= 0),
        "time_to_clear_s": k_clear * dt if k_clear >= 0 else None,
        "expert_time_to_clear_s": expert_clear * dt if expert_clear >= 0 else None,
        "comfortable": float(comf["comfortable"]), "comfort": {k: comf[k] for k in COMFORT},
        "score": score, "decode_failures": int(ep.decode_failures), "steps": int(ep.n_steps),
    }
