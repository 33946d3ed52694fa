"""The driving check of the general-scene world: does the model drive better than a constant-velocity and an IDM
baseline, per scene family (the floor "drives" has to beat)?

Baselines (every keyframe of every clip, one prediction each, ego frame at t0, 64 waypoints at 10 Hz):

* **constant velocity** (:func:`constant_velocity`): straight ahead at the speed at t0;
* **IDM along the lane** (:func:`idm_along_lane`): the ego follows the centre line of the lane it is in at t0
  (``clip.meta["map"]``; its offset from the line held), IDM (:func:`admemo.sim.dynamics.idm`, the worlds' own
  law; stepped as :func:`admemo.sim.dynamics.integrate` but without its snap to rest) behind the nearest road
  user ahead on that lane as the frame at t0 shows it (position and speed from the tracks at t0 - 0.1 s and t0,
  then constant speed) and in front of a red or yellow light's stop line. Desired
  speed: the highest speed the ego drove up to t0, at least :data:`V_MIN` (the world's slowest cruise speed).
  It uses the present only, as a driver without memory could; no lane change, no nudge, no waiting for gaps.

Also the **action-space floor** (:func:`tokenizer_floor`): the ground truth encoded into the model's trajectory
tokens and decoded again (what the trajectory vocabulary alone costs).

The check (:func:`driving_check`) compares each model row's Avg. ADE / minADE with both baselines over the same
clips (paired clip bootstrap), per family and overall. Not in the paper.
"""

from __future__ import annotations

import numpy as np

from admemo.metrics.bootstrap import align_clips, paired_bootstrap, ratio
from admemo.metrics.predictions import clip_metric_sums, load_predictions
from admemo.schema.clip import DT_S, FUTURE_STEPS
from admemo.sim.dynamics import idm

V_MIN = 8.0
"""Lowest desired speed of the IDM baseline (m/s): the world's slowest cruise speed (GeneralWorldConfig.cruise_mps)."""
IDM = dict(a=1.5, b=2.5, s0=2.0, headway=1.2)
"""IDM parameters of the baseline (m/s^2, m/s^2, m, s)."""
ROAD_USERS = ("car", "truck", "pedestrian", "cyclist")
LOOKAHEAD_M = 60.0


def _t(m: int = FUTURE_STEPS) -> np.ndarray:
    return DT_S * np.arange(1, m + 1)


def constant_velocity(clip) -> np.ndarray:
    """(n_keyframes, 64, 2): straight ahead at the ego's speed at each keyframe's t0."""
    v = np.asarray(clip.ego.speed_mps, float)[[kf.index for kf in clip.keyframes]]
    out = np.zeros((len(v), FUTURE_STEPS, 2))
    out[..., 0] = v[:, None] * _t()[None]
    return out


def _to_ego(clip, i: int, xy: np.ndarray) -> np.ndarray:
    p0, yaw = clip.ego.xyz_m[i, :2], float(clip.ego.yaw_rad[i])
    c, s = np.cos(yaw), np.sin(yaw)
    d = np.asarray(xy, float) - p0
    return np.stack([c * d[..., 0] + s * d[..., 1], -s * d[..., 0] + c * d[..., 1]], -1)


class _Line:
    """A polyline with arc length: projection and points at arc lengths (extrapolated past the ends)."""

    def __init__(self, pts):
        self.p = np.asarray(pts, float)
        seg = np.diff(self.p, axis=0)
        self.len = np.linalg.norm(seg, axis=1)
        self.s = np.concatenate([[0.0], np.cumsum(self.len)])
        self.u = seg / np.maximum(self.len, 1e-9)[:, None]

    def project(self, xy) -> tuple[float, float]:
        """(arc length, signed lateral offset, left positive) of the nearest point."""
        a, ab = self.p[:-1], self.p[1:] - self.p[:-1]
        f = np.clip(((xy - a) * ab).sum(1) / np.maximum((ab * ab).sum(1), 1e-12), 0.0, 1.0)
        q = a + f[:, None] * ab
        j = int(np.argmin(np.linalg.norm(q - xy, axis=1)))
        d = xy - q[j]
        return float(self.s[j] + f[j] * self.len[j]), float(self.u[j, 0] * d[1] - self.u[j, 1] * d[0])

    def at(self, s: np.ndarray, offset: float = 0.0) -> np.ndarray:
        j = np.clip(np.searchsorted(self.s, s, side="right") - 1, 0, len(self.len) - 1)
        pts = self.p[j] + (s - self.s[j])[:, None] * self.u[j]
        normal = np.stack([-self.u[j, 1], self.u[j, 0]], -1)
        return pts + offset * normal


def _ego_line(clip, i: int):
    from admemo.sim.general.groundtruth import lane_at
    lanes = {ln["id"]: ln for ln in clip.meta["map"]["lanes"]}
    lid = lane_at(clip, clip.ego.xyz_m[i, :2]) or clip.meta.get("ego_lane")
    return (lid, lanes[lid]) if lid in lanes else (None, None)


def _obstacles(clip, i: int, line: _Line, lane: dict, lid: str, s0: float) -> list[tuple[float, float]]:
    """(arc length of the rear bumper / stop line, speed along the lane) of what stands ahead in the lane at t0."""
    from admemo.sim.general.groundtruth import light_state
    a, out = clip.agents, []
    half = lane["width_m"] / 2
    for j in range(a.num):
        if a.classes[j] not in ROAD_USERS or not a.valid[j, i]:
            continue
        s, d = line.project(a.xyz_m[j, i, :2])
        if not 0 < s - s0 <= LOOKAHEAD_M or abs(d) > half + a.size_lwh_m[j, 1] / 2:
            continue
        prev = i - 1 if i > 0 and a.valid[j, i - 1] else i
        v = (s - line.project(a.xyz_m[j, prev, :2])[0]) / (DT_S * max(1, i - prev)) if prev != i else 0.0
        out.append((s - a.size_lwh_m[j, 0] / 2, max(0.0, v)))
    for L in clip.meta["map"].get("lights", []):
        if lid in L.get("lanes", ()) and light_state(clip, L["id"], i) in ("red", "yellow"):
            stop = next((sl for sl in clip.meta["map"].get("stop_lines", []) if sl["id"] == L.get("stop_line")), None)
            if stop is not None:
                s, _ = line.project(np.mean(np.asarray(stop["pts"], float), 0))
                if 0 < s - s0 <= LOOKAHEAD_M:
                    out.append((s, 0.0))
    return out


def idm_along_lane(clip) -> np.ndarray:
    """(n_keyframes, 64, 2): the IDM baseline of the module docstring (straight ahead where the ego is on no lane)."""
    out = constant_velocity(clip)
    v_hist = np.asarray(clip.ego.speed_mps, float)
    for k, kf in enumerate(clip.keyframes):
        i = kf.index
        lid, lane = _ego_line(clip, i)
        line = _Line(lane["pts"]) if lane is not None else None
        s0, off = line.project(clip.ego.xyz_m[i, :2]) if line is not None else (0.0, 0.0)
        obst = _obstacles(clip, i, line, lane, lid, s0) if line is not None else []
        v_des = max(V_MIN, float(v_hist[:i + 1].max()))
        s, v, ss = s0, float(v_hist[i]), []
        for n in range(FUTURE_STEPS):
            ahead = [(b + vb * n * DT_S, vb) for b, vb in obst]
            ahead = [(b, vb) for b, vb in ahead if b > s - 0.5]
            if ahead:
                b, vb = min(ahead)
                acc = idm(v, b - s, v - vb, v_des, IDM["a"], IDM["b"], IDM["s0"], IDM["headway"])
            else:
                acc = idm(v, 1e3, 0.0, v_des, IDM["a"], IDM["b"], IDM["s0"], IDM["headway"])
            v_new = max(0.0, v + float(np.clip(acc, -8.0, IDM["a"])) * DT_S)
            s += 0.5 * (v + v_new) * DT_S
            v = v_new
            ss.append(s)
        if line is not None:
            out[k] = _to_ego(clip, i, line.at(np.asarray(ss), off))
        else:
            out[k, :, 0] = np.asarray(ss) - s0
    return out


def tokenizer_floor(clip, action_space) -> np.ndarray:
    """(n_keyframes, 64, 2): each keyframe's ground-truth future through the model's trajectory tokens and back."""
    gt = np.stack([kf.future_xy_m for kf in clip.keyframes])
    v0 = np.asarray(clip.ego.speed_mps, float)[[kf.index for kf in clip.keyframes]]
    return action_space.decode(action_space.encode(gt, v0), v0)


BASELINES = {"constant velocity": constant_velocity, "IDM along the lane": idm_along_lane}


def baseline_predictions(clips, fn) -> dict[str, np.ndarray]:
    """A predictions dict (:mod:`admemo.metrics.predictions`, K = 1) of ``fn(clip)`` on every keyframe; clip
    indices as ``admemo eval`` numbers them (the order of ``clips``)."""
    pred, gt, cidx = [], [], []
    for c, clip in enumerate(clips):
        pred.append(fn(clip)[:, None])
        gt.append(np.stack([kf.future_xy_m for kf in clip.keyframes]))
        cidx.append(np.full(len(clip.keyframes), c))
    return {"pred_xy": np.concatenate(pred), "gt_xy": np.concatenate(gt), "clip_index": np.concatenate(cidx)}


CHECK_KEYS = ("avg_ade", "min_ade")


def driving_check(rows: dict, clips, baselines: dict | None = None, n_boot: int = 1000, seed: int = 0,
                  keys=CHECK_KEYS) -> dict:
    """Each row (name -> predictions file or dict, every keyframe of ``clips`` in order) and each baseline, per
    family and overall: ``{"groups": {group: {"clips", "values": {row: {metric: value}}, "vs": {"row - baseline":
    {metric: paired}}}}}`` (paired clip bootstrap over the group's clips)."""
    baselines = dict(BASELINES if baselines is None else baselines)
    preds = {n: (load_predictions(p) if not isinstance(p, dict) else p) for n, p in rows.items()}
    preds.update({n: baseline_predictions(clips, fn) for n, fn in baselines.items()})
    sums = {n: clip_metric_sums(d) for n, d in preds.items()}
    fam = np.asarray([c.meta.get("family", "?") for c in clips])
    groups = {"all": np.arange(len(clips)), **{f: np.flatnonzero(fam == f) for f in dict.fromkeys(fam.tolist())}}
    out = {}
    for g, idx in groups.items():
        per = {}
        for n in preds:
            per[n] = {}
            for m in keys:
                ids, s, c = sums[n][m]
                keep = np.isin(ids, idx)
                per[n][m] = (ids[keep], s[keep], c[keep])
        values = {n: {m: ratio(*per[n][m][1:]) for m in keys} for n in preds}
        vs = {}
        for r in rows:
            for b in baselines:
                vs[f"{r} - {b}"] = {m: paired_bootstrap(*align_clips(per[r][m], per[b][m]), n_boot, seed).to_dict()
                                    for m in keys}
        out[g] = {"clips": int(len(idx)), "values": values, "vs": vs}
    return {"groups": out, "rows": list(rows), "baselines": list(baselines)}
