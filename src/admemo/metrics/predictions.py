"""The predictions file: what ``admemo eval`` writes and ``admemo metrics`` reads (``.npz``).

Arrays (see ``docs/format.md``)::

    pred_xy      (N, K, M, 2) float   predicted waypoints, ego frame at t0, m
    gt_xy        (N, M, 2)    float   ground-truth waypoints
    logp         (N, K)       float   total response log-probability (optional)
    pred_valid   (N, K)       bool    trajectory decoded (optional, default all True)
    clip_index   (N,)         int     clip of each keyframe (optional; for bootstrap CIs)
    mcq_chosen   (C, K)       int     chosen option per clip and rollout, -1 = unparsed (optional)
    mcq_correct  (C, O)       bool    correct options per clip (optional)
    decode_ok    (D,)         bool    every decoded part of every output (optional)
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from admemo.metrics.core import MetricsConfig, aggregate, per_keyframe_metrics
from admemo.metrics.language import decode_success_rate, mcq_accuracy, mcq_correct

REQUIRED = ("pred_xy", "gt_xy")


def save_predictions(path: str | os.PathLike, **arrays) -> Path:
    missing = [k for k in REQUIRED if k not in arrays]
    if missing:
        raise ValueError(f"predictions need {missing}")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp.npz")
    np.savez_compressed(tmp, **{k: np.asarray(v) for k, v in arrays.items() if v is not None})
    os.replace(tmp, path)
    return path


def load_predictions(path: str | os.PathLike) -> dict[str, np.ndarray]:
    with np.load(path) as z:
        d = {k: z[k] for k in z.files}
    missing = [k for k in REQUIRED if k not in d]
    if missing:
        raise ValueError(f"{path}: predictions file lacks {missing}")
    return d


def metrics_from_predictions(d: dict[str, np.ndarray], config: MetricsConfig | None = None,
                             n_boot: int = 0, seed: int = 0) -> tuple[dict[str, float], dict[str, tuple[float, float]]]:
    """All metrics of a predictions dict, and bootstrap 95% CIs over clips when ``n_boot > 0``."""
    per = per_keyframe_metrics(d["pred_xy"], d["gt_xy"], d.get("logp"), pred_valid=d.get("pred_valid"), config=config)
    res = aggregate(per)
    mcq = None
    if "mcq_chosen" in d and "mcq_correct" in d:
        mcq = mcq_correct(d["mcq_chosen"], d["mcq_correct"]).astype(float)
        res["mcq_acc"] = mcq_accuracy(d["mcq_chosen"], d["mcq_correct"])
    if "decode_ok" in d:
        res["decode_rate"] = decode_success_rate(d["decode_ok"])
    cis: dict[str, tuple[float, float]] = {}
    if n_boot > 0:
        clip = d.get("clip_index", np.arange(len(d["gt_xy"])))
        cis = bootstrap_ci(per, clip, mcq, n_boot, seed)
    return res, cis


def bootstrap_ci(per: dict, clip_index: np.ndarray, mcq: np.ndarray | None, n_boot: int = 1000,
                 seed: int = 0) -> dict[str, tuple[float, float]]:
    """Percentile 95% CIs resampling clips with replacement (keyframes of a clip move together)."""
    rng = np.random.default_rng(seed)
    clips, inv = np.unique(clip_index, return_inverse=True)
    n_c = len(clips)
    sums = {k: (np.bincount(inv, s, n_c), np.bincount(inv, c, n_c)) for k, (s, c) in per.items()}
    draws = {k: [] for k in sums}
    if mcq is not None:
        draws["mcq_acc"] = []
    for _ in range(n_boot):
        idx = rng.integers(0, n_c, n_c)
        for k, (s, c) in sums.items():
            tot = c[idx].sum()
            draws[k].append(s[idx].sum() / tot if tot > 0 else np.nan)
        if mcq is not None:  # per-clip MCQ rows resample with their clip when aligned
            j = idx if len(mcq) == n_c else rng.integers(0, len(mcq), len(mcq))
            draws["mcq_acc"].append(mcq[j].mean())
    out = {}
    for k, v in draws.items():
        v = np.asarray(v, float)
        v = v[np.isfinite(v)]
        out[k] = (float(np.percentile(v, 2.5)), float(np.percentile(v, 97.5))) if len(v) else (np.nan, np.nan)
    return out
