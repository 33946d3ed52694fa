"""Test oracle: a straightforward per-keyframe, per-rollout Python implementation of the App. B.1 metrics.

Written independently of :mod:`admemo.metrics.core` and :mod:`admemo.geometry` (loops, no shared
kernels: its own speeds, stop runs and box corners) to cross-check them in tests and to be the
baseline of ``benchmarks/bench_metrics.py``. It lives in ``tests/`` so that ``src/`` holds one
stop-run and one box-corner implementation. Slow; not for evaluation.
"""

from __future__ import annotations

import math

from admemo.metrics.core import MetricsConfig


def _stop(xy, dt, cfg):
    """(start_s, end_s, to_horizon, start_pos) of the first valid stop, or None."""
    rule = cfg.stop_rule
    slow = (lambda v: v <= rule.v_stop_mps) if rule.inclusive else (lambda v: v < rule.v_stop_mps)
    prev = (0.0, 0.0)
    speeds = []
    for p in xy:
        speeds.append(math.hypot(p[0] - prev[0], p[1] - prev[1]) / dt)
        prev = p
    k = 0
    while k < len(speeds):
        if slow(speeds[k]):
            e = k
            while e < len(speeds) and slow(speeds[e]):
                e += 1
            if (e - k) * dt >= rule.min_duration_s - 1e-9:
                pos = (0.0, 0.0) if k == 0 else tuple(xy[k - 1])
                return k * dt, e * dt, e == len(speeds), pos
            k = e
        else:
            k += 1
    return None


def _heading(xy):
    out, cur, prev = [], 0.0, (0.0, 0.0)
    for p in xy:
        dx, dy = p[0] - prev[0], p[1] - prev[1]
        if math.hypot(dx, dy) >= 1e-3:
            cur = math.atan2(dy, dx)
        out.append(cur)
        prev = p
    return out


def reference_metrics(pred_xy, gt_xy, logp=None, dt=0.1, cfg: MetricsConfig | None = None) -> dict[str, float]:
    cfg = cfg or MetricsConfig()
    acc = {k: [0.0, 0] for k in ("min_ade", "avg_ade", "ml_ade", "min_fde", "avg_fde", "ml_fde", "corner",
                                 "stop_sr", "go_sr", "roll", "d_pos", "d_dur")}

    def add(k, v):
        acc[k][0] += v
        acc[k][1] += 1

    l, w, _ = cfg.box_lwh_m
    offs = [(sx * l / 2, sy * w / 2) for sx in (1, -1) for sy in (1, -1)]
    for n in range(len(gt_xy)):
        gt = gt_xy[n].tolist()
        preds = pred_xy[n].tolist()
        ades, fdes = [], []
        for pr in preds:
            d = [math.hypot(a[0] - b[0], a[1] - b[1]) for a, b in zip(pr, gt)]
            ades.append(sum(d) / len(d))
            fdes.append(d[-1])
        add("min_ade", min(ades)); add("min_fde", min(fdes))
        for a, f in zip(ades, fdes):
            add("avg_ade", a); add("avg_fde", f)
        if logp is not None:
            cands = [i for i in range(len(preds)) if math.isfinite(logp[n][i])]
            if cands:  # a NaN log-prob only removes that rollout from the argmax
                i = max(cands, key=lambda j: logp[n][j])
                add("ml_ade", ades[i]); add("ml_fde", fdes[i])
        gh, phs = _heading(gt), [_heading(pr) for pr in preds]
        tot = 0.0
        for j in range(len(gt)):
            for ox, oy in offs:
                cg = (gt[j][0] + math.cos(gh[j]) * ox - math.sin(gh[j]) * oy, gt[j][1] + math.sin(gh[j]) * ox + math.cos(gh[j]) * oy)
                best = min(math.hypot(pr[j][0] + math.cos(ph[j]) * ox - math.sin(ph[j]) * oy - cg[0],
                                      pr[j][1] + math.sin(ph[j]) * ox + math.cos(ph[j]) * oy - cg[1])
                           for pr, ph in zip(preds, phs))
                tot += best
        add("corner", tot / (4 * len(gt)))
        gs = _stop(gt, dt, cfg)
        if gs is None or gs[0] <= 0:
            continue
        for pr in preds:
            ps = _stop(pr, dt, cfg)
            add("roll", float(ps is None))
            add("stop_sr", float(ps is not None and gs[0] - 2 * cfg.eps_stop_s - 1e-9 <= ps[0] <= gs[0] + cfg.eps_stop_s + 1e-9))
            if gs[2]:
                go = ps is not None and ps[2]
            else:
                go = ps is not None and not ps[2] and gs[1] - cfg.eps_early_s - 1e-9 <= ps[1] <= gs[1] + cfg.eps_late_s + 1e-9
            add("go_sr", float(go))
            pp = ps[3] if ps is not None else pr[-1]
            add("d_pos", math.hypot(pp[0] - gs[3][0], pp[1] - gs[3][1]))
            add("d_dur", abs(((ps[1] - ps[0]) if ps else 0.0) - (gs[1] - gs[0])))
    return {k: (s / c if c else float("nan")) for k, (s, c) in acc.items()}
