"""Every metric of App. B.1, vectorised over keyframes N, rollouts K and waypoints M.

Each metric is registered by name and computes, per keyframe, a *sum* and a *count* over its
eligible (keyframe, rollout) pairs (or over keyframes for the min/ML metrics). Aggregates are
``sum / count`` over all keyframes, so chunked evaluation, bootstrap resampling and the RL reward
share one implementation. A metric with no eligible sample is NaN, never 0.

Choices (docs/design.md): speeds by finite differences with the origin before waypoint 1
(:func:`admemo.geometry.speeds_from_waypoints`); a stop is App. B.1's, ``geometry.METRICS``: a
maximal run of speed < 0.5 m/s lasting >= 0.2 s (:mod:`admemo.geometry.stops`); stop metrics use
keyframes whose ground-truth stop starts after t0 (``MetricsConfig.stop_phase="waiting"``: keyframes at which
the ego is already at rest, admemo's co-waiting keyframes); a predicted stop that lasts to the horizon has no
departure (Go SR fails when the ground truth departs). Corner distance uses a fixed ego box centred
on the waypoint (corners from :mod:`admemo.geometry.boxes`). Most-likely ADE/FDE: the argmax of the
response log-probability over the rollouts that decoded *and* have a finite log-probability; a
keyframe counts when at least one such candidate remains.
"""

from __future__ import annotations

import os
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import Callable, Literal

import numpy as np

from admemo.geometry import METRICS as APP_B1_STOP
from admemo.geometry import StopRule, box_corner_offsets, first_stop, speeds_from_waypoints
from admemo.trajectory.frames import heading_vectors


@dataclass(frozen=True)
class MetricsConfig:
    """Thresholds of App. B.1 (defaults as the paper)."""

    stop_rule: StopRule = APP_B1_STOP
    """What a stop is: speed < 0.5 m/s (strict) lasting >= 0.2 s (App. B.1)."""
    eps_stop_s: float = 0.7
    """Stop SR window: t_gt - 2 eps <= t_pred <= t_gt + eps."""
    eps_early_s: float = 0.7
    """Go SR window, early side (s): t_go_pred >= t_go_gt - eps_early."""
    eps_late_s: float = 0.7
    """Go SR window, late side (s): t_go_pred <= t_go_gt + eps_late."""
    box_lwh_m: tuple[float, float, float] = (4.8, 2.0, 1.7)
    """Ego box for the corner distance (length, width, height)."""
    stop_phase: Literal["ahead", "waiting"] = "ahead"
    """Which keyframes the stop metrics count. "ahead" (App. B.1): the ground-truth stop starts after t0 (the
    keyframes before the stop). "waiting": the ego is already at rest at t0 (the ground-truth future's first stop
    starts at its first sample): Go SR is then whether the prediction departs when the expert does, Delta_dur the
    error of the remaining wait. Not in the paper: admemo's co-waiting keyframes (docs/metrics.md)."""

    def __post_init__(self):
        if self.stop_phase not in ("ahead", "waiting"):
            raise ValueError(f"stop_phase must be 'ahead' or 'waiting', got {self.stop_phase!r}")


@dataclass
class Batch:
    """One chunk of predictions. pred (n, K, M, 2), gt (n, M, 2), logp (n, K) or None, valid (n, K)."""

    pred: np.ndarray
    gt: np.ndarray
    logp: np.ndarray | None
    valid: np.ndarray
    pred_yaw: np.ndarray | None
    gt_yaw: np.ndarray | None
    dt: float
    cfg: MetricsConfig
    _cache: dict

    def get(self, key: str, fn: Callable[[], np.ndarray]) -> np.ndarray:
        if key not in self._cache:
            self._cache[key] = fn()
        return self._cache[key]

    @property
    def dist(self) -> np.ndarray:  # (n, K, M)
        return self.get("dist", lambda: np.hypot(self.pred[..., 0] - self.gt[:, None, :, 0],
                                                 self.pred[..., 1] - self.gt[:, None, :, 1]))


MetricFn = Callable[[Batch], tuple[np.ndarray, np.ndarray]]
METRICS: dict[str, MetricFn] = {}


def register_metric(name: str):
    def deco(fn: MetricFn) -> MetricFn:
        METRICS[name] = fn
        return fn
    return deco


def _masked_pair_mean(values: np.ndarray, mask: np.ndarray):
    """Per keyframe: sum over valid rollouts and their count."""
    return np.where(mask, values, 0.0).sum(1), mask.sum(1).astype(float)


def _best(values: np.ndarray, valid: np.ndarray):
    """Per keyframe min over valid rollouts; count 1 where any rollout is valid."""
    any_v = valid.any(1)
    return np.where(any_v, np.where(valid, values, np.inf).min(1), 0.0), any_v.astype(float)


def _most_likely(b: Batch, values: np.ndarray):
    """Value of the rollout with the highest log-probability among valid rollouts with a finite one.

    A NaN / infinite log-probability takes that rollout out of the argmax only; the keyframe counts
    while any candidate remains (count 1), else it is skipped (count 0)."""
    if b.logp is None:
        return np.zeros(len(values)), np.zeros(len(values))
    cand = b.valid & np.isfinite(b.logp)
    lp = np.where(cand, b.logp, -np.inf)
    i = lp.argmax(1)
    ok = cand.any(1)
    return np.where(ok, values[np.arange(len(values)), i], 0.0), ok.astype(float)


def ade_per_rollout(pred: np.ndarray, gt: np.ndarray) -> np.ndarray:
    """ADE (..., K) of pred (..., K, M, 2) against gt (..., M, 2), m. Also the RL reward's core."""
    return np.linalg.norm(pred - gt[..., None, :, :], axis=-1).mean(-1)


register_metric("min_ade")(lambda b: _best(b.dist.mean(-1), b.valid))
register_metric("avg_ade")(lambda b: _masked_pair_mean(b.dist.mean(-1), b.valid))
register_metric("ml_ade")(lambda b: _most_likely(b, b.dist.mean(-1)))
register_metric("min_fde")(lambda b: _best(b.dist[..., -1], b.valid))
register_metric("avg_fde")(lambda b: _masked_pair_mean(b.dist[..., -1], b.valid))
register_metric("ml_fde")(lambda b: _most_likely(b, b.dist[..., -1]))


@register_metric("corner")
def _corner(b: Batch):
    pc, ps = heading_vectors(b.pred) if b.pred_yaw is None else (np.cos(b.pred_yaw), np.sin(b.pred_yaw))
    gc, gs = heading_vectors(b.gt) if b.gt_yaw is None else (np.cos(b.gt_yaw), np.sin(b.gt_yaw))
    # corner l of box i minus the same corner of the GT box: dp + (R(yaw_i) - R(yaw_gt)) o_l.
    # The 4 top corners sit over the bottom ones (same xy distance), so 4 corners give the 8-corner mean.
    dx, dy = b.pred[..., 0] - b.gt[:, None, :, 0], b.pred[..., 1] - b.gt[:, None, :, 1]
    dc, ds = pc - gc[:, None], ps - gs[:, None]
    l, w, _ = b.cfg.box_lwh_m
    all_valid = bool(b.valid.all())
    total = 0.0
    along = {}  # the x offset part, shared by the two corners on one end of the box
    for ox, oy in box_corner_offsets(l, w):
        if ox not in along:
            along[ox] = (dx + dc * ox, dy + ds * ox)
        ux, uy = along[ox]
        d2 = np.square(ux - ds * oy) + np.square(uy + dc * oy)
        if not all_valid:
            d2 = np.where(b.valid[:, :, None], d2, np.inf)
        total = total + np.sqrt(d2.min(1))  # min over K per corner and timestep
    ok = b.valid.any(1)
    return np.where(ok, np.where(ok[:, None], total, 0.0).mean(1) / 4, 0.0), ok.astype(float)


def _stop_state(b: Batch):
    def compute():
        n, k, m, _ = b.pred.shape
        cfg = b.cfg
        ps = first_stop(speeds_from_waypoints(b.pred, b.dt).reshape(n * k, m), cfg.stop_rule, b.dt)
        gs = first_stop(speeds_from_waypoints(b.gt, b.dt), cfg.stop_rule, b.dt)
        # ahead: the ground-truth stop starts after t0 (App. B.1); waiting: the ego is at rest at t0
        eligible = gs.found & ((gs.start >= 1) if cfg.stop_phase == "ahead" else (gs.start == 0))
        pair = eligible[:, None] & b.valid
        return ps, gs, pair
    return b.get("stops", compute)


def _pred_field(ps, name, n, k):
    return getattr(ps, name).reshape(n, k)


@register_metric("stop_sr")
def _stop_sr(b: Batch):
    ps, gs, pair = _stop_state(b)
    n, k = pair.shape
    t_p, t_g = _pred_field(ps, "start", n, k) * b.dt, gs.start[:, None] * b.dt
    e = b.cfg.eps_stop_s
    ok = _pred_field(ps, "found", n, k) & (t_p >= t_g - 2 * e - 1e-9) & (t_p <= t_g + e + 1e-9)
    return _masked_pair_mean(ok.astype(float), pair)


@register_metric("go_sr")
def _go_sr(b: Batch):
    ps, gs, pair = _stop_state(b)
    n, k = pair.shape
    found, hor = _pred_field(ps, "found", n, k), _pred_field(ps, "to_horizon", n, k)
    t_p, t_g = _pred_field(ps, "end", n, k) * b.dt, gs.end[:, None] * b.dt
    departs_ok = found & ~hor & (t_p >= t_g - b.cfg.eps_early_s - 1e-9) & (t_p <= t_g + b.cfg.eps_late_s + 1e-9)
    ok = np.where(gs.to_horizon[:, None], found & hor, departs_ok)
    return _masked_pair_mean(ok.astype(float), pair)


@register_metric("roll")
def _roll(b: Batch):
    ps, _, pair = _stop_state(b)
    return _masked_pair_mean((~_pred_field(ps, "found", *pair.shape)).astype(float), pair)


def _position_at(xy: np.ndarray, idx: np.ndarray) -> np.ndarray:
    """Position at time idx*dt: the origin for idx 0, else waypoint idx (1-based). xy (B, M, 2)."""
    full = np.concatenate([np.zeros_like(xy[:, :1]), xy], 1)
    return full[np.arange(len(xy)), np.minimum(idx, xy.shape[1])]


@register_metric("d_pos")
def _d_pos(b: Batch):
    ps, gs, pair = _stop_state(b)
    n, k, m, _ = b.pred.shape
    flat = b.pred.reshape(n * k, m, 2)
    p_pred = np.where(ps.found[:, None], _position_at(flat, ps.start), flat[:, -1])  # final waypoint if no stop
    p_gt = _position_at(b.gt, gs.start)
    d = np.linalg.norm(p_pred.reshape(n, k, 2) - p_gt[:, None], axis=-1)
    return _masked_pair_mean(d, pair)


@register_metric("d_dur")
def _d_dur(b: Batch):
    ps, gs, pair = _stop_state(b)
    n, k = pair.shape
    d = np.abs(ps.duration_s(b.dt).reshape(n, k) - gs.duration_s(b.dt)[:, None])
    return _masked_pair_mean(d, pair)


METRIC_KEYS = tuple(METRICS)


def _as_array(x, name, dtype=np.float64):
    a = np.asarray(x, dtype=dtype)
    if dtype is not bool and not np.isfinite(a).all():
        raise ValueError(f"{name} contains NaN or infinite values; mark such rollouts invalid with pred_valid")
    return a


def per_keyframe_metrics(pred_xy, gt_xy, logp=None, pred_yaw=None, gt_yaw=None, dt: float = 0.1, *,
                         pred_valid=None, config: MetricsConfig | None = None, chunk: int = 4096,
                         metrics: tuple[str, ...] | None = None, workers: int | None = None) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Per keyframe ``(sum, count)`` arrays (N,) for each metric; see :func:`compute_metrics`."""
    cfg = config or MetricsConfig()
    pred_xy, gt_xy = np.asarray(pred_xy), np.asarray(gt_xy)
    if pred_xy.ndim != 4 or pred_xy.shape[-1] != 2:
        raise ValueError(f"pred_xy must be (N, K, M, 2), got {pred_xy.shape}")
    n, k, m, _ = pred_xy.shape
    if gt_xy.shape != (n, m, 2):
        raise ValueError(f"gt_xy must be (N, M, 2) = {(n, m, 2)}, got {gt_xy.shape}")
    valid = np.ones((n, k), bool) if pred_valid is None else np.asarray(pred_valid, bool)
    if valid.shape != (n, k):
        raise ValueError(f"pred_valid must be (N, K) = {(n, k)}, got {valid.shape}")
    if logp is not None and np.shape(logp) != (n, k):
        raise ValueError(f"logp must be (N, K) = {(n, k)}, got {np.shape(logp)}")
    names = metrics or METRIC_KEYS
    out = {name: (np.zeros(n), np.zeros(n)) for name in names}

    def run(start: int) -> None:
        sl = slice(start, min(n, start + chunk))
        v = valid[sl]
        p = np.where(v[..., None, None], pred_xy[sl], 0.0)  # invalid rollouts may hold NaN
        b = Batch(_as_array(p, "pred_xy", np.float32), _as_array(gt_xy[sl], "gt_xy", np.float32),
                  None if logp is None else np.asarray(logp[sl], np.float64), v,
                  None if pred_yaw is None else np.where(v[..., None], pred_yaw[sl], 0.0),
                  None if gt_yaw is None else np.asarray(gt_yaw[sl]), dt, cfg, {})
        for name in names:
            sm, ct = METRICS[name](b)
            out[name][0][sl], out[name][1][sl] = sm, ct  # float64 accumulators

    starts = range(0, n, chunk)
    workers = max(1, min(workers or os.cpu_count() or 1, len(starts)))
    if workers == 1:
        for st in starts:
            run(st)
    else:  # numpy releases the GIL in its kernels: threads over chunks use every core
        with ThreadPoolExecutor(workers) as ex:
            list(ex.map(run, starts))
    return out


def aggregate(per_kf: dict[str, tuple[np.ndarray, np.ndarray]], index: np.ndarray | None = None) -> dict[str, float]:
    """sum/count over keyframes (optionally a resampled ``index``); NaN where nothing is eligible."""
    res = {}
    for name, (sm, ct) in per_kf.items():
        if index is not None:
            sm, ct = sm[index], ct[index]
        c = ct.sum()
        res[name] = float(sm.sum() / c) if c > 0 else float("nan")
    return res


def compute_metrics(pred_xy, gt_xy, logp=None, pred_yaw=None, gt_yaw=None, dt: float = 0.1, *,
                    pred_valid=None, config: MetricsConfig | None = None, chunk: int = 4096,
                    workers: int | None = None) -> dict[str, float]:
    """All trajectory metrics of App. B.1.

    pred_xy: (N, K, M, 2) predicted waypoints, ego frame, m. gt_xy: (N, M, 2).
    logp: (N, K) total response log-probabilities (for ml_*; NaN metrics without it). A NaN or
    infinite entry removes only that rollout from the ml_* argmax.
    pred_yaw (N, K, M) / gt_yaw (N, M): headings for the corner distance (from positions if None).
    pred_valid: (N, K) rollouts that decoded; others are excluded (a keyframe with none is skipped).
    Returns min_ade avg_ade ml_ade min_fde avg_fde ml_fde corner stop_sr go_sr roll d_pos d_dur.
    Memory stays bounded by ``chunk`` keyframes per worker thread (``workers``: default all cores).
    """
    return aggregate(per_keyframe_metrics(pred_xy, gt_xy, logp, pred_yaw, gt_yaw, dt, pred_valid=pred_valid,
                                          config=config, chunk=chunk, workers=workers))
