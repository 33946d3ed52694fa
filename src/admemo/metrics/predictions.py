"""The predictions file: what ``admemo eval`` writes and ``admemo metrics`` reads (``.npz``).

Arrays (see ``docs/format.md``)::

    pred_xy      (N, K, M, 2) float   predicted waypoints, ego frame at t0, m
    gt_xy        (N, M, 2)    float   ground-truth waypoints
    logp         (N, K)       float   total response log-probability (optional)
    pred_valid   (N, K)       bool    trajectory decoded (optional, default all True)
    clip_index   (N,)         int     clip of each keyframe (optional; for bootstrap CIs)
    mcq_chosen   (C, K)       int     chosen option per clip and rollout, -1 = unparsed (optional)
    mcq_correct  (C, O)       bool    correct options per clip (optional; integer indices are refused)
    mcq_clip_index (C,)       int     clip of each MCQ row (optional)
    mcq_chosen_<v>, mcq_correct_<v>, mcq_clip_index_<v>   the same for question variant v (optional):
                                      ``wait`` (the question asked while every asked vehicle still waits,
                                      :func:`admemo.curation.allway.waiting_question`), ``blank`` / ``wait_blank``
                                      (the end / wait question with blank frames), ``letter`` (the end
                                      question's answers by the letter alone, general world); metrics ``mcq_acc_<v>``
    decode_ok    (D,)         bool    every decoded part of every output (optional)
    traj_nll_tf  (N,)         float   teacher-forced NLL per trajectory token, nats (optional;
                                      ``admemo eval --teacher-forced``, :mod:`admemo.eval.teacher_forced`)
"""

from __future__ import annotations

import os
import zipfile
import zlib
from pathlib import Path

import numpy as np

from admemo.errors import AdmemoError, MissingFileError

from admemo.metrics.bootstrap import PairedDiff, align_clips, bootstrap_cis, clip_sums, paired_bootstrap
from admemo.metrics.core import MetricsConfig, aggregate, per_keyframe_metrics
from admemo.metrics.language import decode_success_rate, mcq_accuracy, mcq_correct

REQUIRED = ("pred_xy", "gt_xy")
MCQ_VARIANTS = ("", "_wait", "_blank", "_wait_blank", "_letter")
"""Suffixes of the MCQ key groups: the paper's end-of-clip question (""), the question that needs memory
("_wait"), both with blank frames, and the end-of-clip answers by the letter after ``Answer:`` alone ("_letter",
general world: the scored answer is the restated option, :func:`admemo.agent.prompts.answer_choice`)."""
OPTIONAL = ("logp", "pred_valid", "clip_index", "decode_ok", "traj_nll_tf") + tuple(
    f"{k}{v}" for v in MCQ_VARIANTS for k in ("mcq_chosen", "mcq_correct", "mcq_clip_index"))
"""Every key a predictions file may hold; any other key is refused (a misspelt key would be ignored)."""


class PredictionsError(AdmemoError, ValueError):
    """A predictions file (or dict) that breaks the format; the message names the file and the key."""


def _kind(a: np.ndarray) -> str:
    return "bool" if a.dtype == np.bool_ else "int" if np.issubdtype(a.dtype, np.integer) else \
        "float" if np.issubdtype(a.dtype, np.floating) else str(a.dtype)


def validate_predictions(d: dict, where: str = "predictions") -> dict[str, np.ndarray]:
    """Check keys, shapes, dtypes and values of a predictions dict; returns it as arrays.

    Rules (N keyframes, K rollouts, M waypoints, C questions, O options): ``pred_xy`` (N, K, M, 2)
    float, finite where ``pred_valid``; ``gt_xy`` (N, M, 2) float, finite; ``logp`` (N, K) float
    (NaN / inf allowed: that rollout leaves the argmax); ``pred_valid`` (N, K) bool; ``clip_index``
    (N,) int >= 0; ``mcq_chosen`` (C, K') int in -1..O-1 (-1 = unparsed) and ``mcq_correct`` (C, O)
    **bool** mask with at least one True per row, both or neither. ``mcq_correct`` given as integer
    option indices is refused, never read as a mask (convert with
    :func:`admemo.metrics.language.correct_mask`). ``mcq_clip_index`` (C,) int >= 0; ``decode_ok``
    (D,) bool. Raises :class:`PredictionsError` ``"<where>: <key> ..."``.
    """
    def err(key, msg):
        return PredictionsError(f"{where}: {key} {msg}")

    unknown = sorted(k for k in d if k not in REQUIRED + OPTIONAL)
    if unknown:
        raise err(unknown[0], f"is not a predictions key (known: {', '.join(REQUIRED + OPTIONAL)})")
    missing = [k for k in REQUIRED if k not in d or d[k] is None]
    if missing:
        raise err(missing[0], "is missing (required: pred_xy, gt_xy)")
    a = {k: np.asarray(v) for k, v in d.items() if v is not None}
    for k, v in a.items():
        if v.dtype == object:
            raise err(k, "holds Python objects; expected a numeric array")

    def want(key, ndim, kind, shape=None):
        v = a[key]
        if v.ndim != ndim:
            raise err(key, f"has shape {v.shape}, expected {ndim} dimensions {shape or ''}".rstrip())
        if kind == "float" and _kind(v) not in ("float", "int") or kind != "float" and _kind(v) != kind:
            raise err(key, f"has dtype {v.dtype}, expected {kind}")
        if shape is not None:
            for got, exp in zip(v.shape, shape):
                if exp is not None and got != exp:
                    raise err(key, f"has shape {v.shape}, expected {tuple('*' if e is None else e for e in shape)}")
        return v

    pred = want("pred_xy", 4, "float")
    n, k, m, two = pred.shape
    if two != 2 or k < 1 or m < 1:
        raise err("pred_xy", f"has shape {pred.shape}, expected (N, K>=1, M>=1, 2)")
    gt = want("gt_xy", 3, "float", (n, m, 2))
    if not np.isfinite(gt).all():
        raise err(f"gt_xy[{tuple(int(i) for i in np.argwhere(~np.isfinite(gt))[0])}]", "is NaN or infinite")
    valid = want("pred_valid", 2, "bool", (n, k)) if "pred_valid" in a else np.ones((n, k), bool)
    bad = ~np.isfinite(pred).all(axis=(2, 3)) & valid
    if bad.any():
        raise err(f"pred_xy[{tuple(int(i) for i in np.argwhere(bad)[0])}]",
                  "is NaN or infinite where pred_valid is True (mark undecoded rollouts invalid)")
    if "logp" in a:
        lp = want("logp", 2, "float", (n, k))
        if np.isposinf(lp).any():
            raise err("logp", "has +inf (a log-probability is <= 0)")
    if "clip_index" in a and (want("clip_index", 1, "int", (n,)) < 0).any():
        raise err("clip_index", "has negative clip indices")
    if "traj_nll_tf" in a:
        tf = want("traj_nll_tf", 1, "float", (n,))
        if not (np.isfinite(tf) & (tf >= 0)).all():
            raise err(f"traj_nll_tf[{int(np.argwhere(~(np.isfinite(tf) & (tf >= 0)))[0][0])}]", "is not a finite NLL >= 0")
    for v in MCQ_VARIANTS:
        _validate_mcq(a, v, err, want)
    if "decode_ok" in a:
        want("decode_ok", 1, "bool")
    return a


def _validate_mcq(a: dict, v: str, err, want) -> None:
    """The MCQ key group with suffix ``v`` (:data:`MCQ_VARIANTS`) of :func:`validate_predictions`."""
    ch, co, ci = f"mcq_chosen{v}", f"mcq_correct{v}", f"mcq_clip_index{v}"
    if (ch in a) != (co in a):
        raise err(ch if co in a else co, f"is missing: {ch} and {co} go together")
    if co in a:
        corr = a[co]
        if corr.dtype != np.bool_:
            raise err(co, f"has dtype {corr.dtype}: it must be a (C, O) bool mask of the correct options; "
                      "integer option indices are not read as a mask (convert them with "
                      "admemo.metrics.language.correct_mask(indices, n_options))")
        corr = want(co, 2, "bool")
        c, o = corr.shape
        if c and not corr.any(1).all():
            raise err(f"{co}[{int(np.argmin(corr.any(1)))}]", "has no correct option")
        chosen = want(ch, 2, "int", (c, None))
        if chosen.size and (chosen.min() < -1 or chosen.max() >= o):
            i = tuple(int(x) for x in np.argwhere((chosen < -1) | (chosen >= o))[0])
            raise err(f"{ch}[{i}]", f"= {int(chosen[i])} is not an option index in -1..{o - 1} (-1 = unparsed)")
        if ci in a and (want(ci, 1, "int", (c,)) < 0).any():
            raise err(ci, "has negative clip indices")
    elif ci in a:
        raise err(ci, f"given without {ch} / {co}")


def save_predictions(path: str | os.PathLike, **arrays) -> Path:
    """Validate (:func:`validate_predictions`) and write the arrays atomically as ``.npz``."""
    path = Path(path)
    a = validate_predictions({k: v for k, v in arrays.items() if v is not None}, str(path))
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp.npz")
    np.savez_compressed(tmp, **a)
    os.replace(tmp, path)
    return path


def load_predictions(path: str | os.PathLike) -> dict[str, np.ndarray]:
    """Read and validate a predictions ``.npz``; :class:`AdmemoError` naming the file (and key) otherwise."""
    path = Path(path)
    if not path.exists():
        raise MissingFileError(f"{path}: no such file")
    if path.is_dir():
        raise PredictionsError(f"{path}: is a directory, expected a predictions .npz file")
    try:
        z = np.load(path, allow_pickle=False)
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as e:
        raise PredictionsError(f"{path}: not a readable .npz predictions file ({e})") from e
    if not isinstance(z, np.lib.npyio.NpzFile):
        raise PredictionsError(f"{path}: is a single .npy array, not an .npz predictions file")
    d = {}
    with z:
        for k in z.files:
            try:
                d[k] = z[k]
            except (OSError, ValueError, EOFError, zipfile.BadZipFile, zlib.error) as e:
                raise PredictionsError(f"{path}: {k} is unreadable ({e})") from e
    return validate_predictions(d, str(path))


def metrics_from_predictions(d: dict[str, np.ndarray], config: MetricsConfig | None = None,
                             n_boot: int = 0, seed: int = 0) -> tuple[dict[str, float], dict[str, tuple[float, float]]]:
    """All metrics of a predictions dict, and bootstrap 95% CIs over clips when ``n_boot > 0``."""
    per = per_keyframe_metrics(d["pred_xy"], d["gt_xy"], d.get("logp"), pred_valid=d.get("pred_valid"), config=config)
    res = aggregate(per)
    for v in MCQ_VARIANTS:
        if f"mcq_chosen{v}" in d and f"mcq_correct{v}" in d:
            res[f"mcq_acc{v}"] = mcq_accuracy(d[f"mcq_chosen{v}"], d[f"mcq_correct{v}"])
    if "decode_ok" in d:
        res["decode_rate"] = decode_success_rate(d["decode_ok"])
    if "traj_nll_tf" in d and len(d["traj_nll_tf"]):
        res["traj_nll_tf"] = float(np.mean(d["traj_nll_tf"]))
    cis: dict[str, tuple[float, float]] = {}
    if n_boot > 0:
        cis = bootstrap_ci(clip_metric_sums(d, config, per), n_boot, seed)
    return res, cis


def clip_metric_sums(d: dict[str, np.ndarray], config: MetricsConfig | None = None,
                     per: dict | None = None) -> dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """Per-clip (clips (C,), sums (C,), counts (C,)) of every ratio metric of a predictions dict.

    Keyframe metrics group by ``clip_index`` (each keyframe its own unit when absent); MCQ accuracy
    groups the K answers of a question by ``mcq_clip_index`` (C,) when present, else row r is clip r
    (what ``admemo eval`` writes: every test clip has a question, in order). Without ``clip_index``
    the MCQ rows are not linked to keyframes and get ids of their own (negative, disjoint).
    """
    if per is None:
        per = per_keyframe_metrics(d["pred_xy"], d["gt_xy"], d.get("logp"), pred_valid=d.get("pred_valid"), config=config)
    has_clips = "clip_index" in d
    clip = np.asarray(d["clip_index"]) if has_clips else np.arange(len(d["gt_xy"]))
    out = {k: clip_sums(s, c, clip) for k, (s, c) in per.items()}
    if "traj_nll_tf" in d:  # a keyframe mean like the ADEs: one count per keyframe
        tf = np.asarray(d["traj_nll_tf"], float)
        out["traj_nll_tf"] = clip_sums(tf, np.ones_like(tf), clip)
    for v in MCQ_VARIANTS:
        if f"mcq_chosen{v}" not in d or f"mcq_correct{v}" not in d:
            continue
        ok = mcq_correct(d[f"mcq_chosen{v}"], d[f"mcq_correct{v}"])
        if f"mcq_clip_index{v}" in d:
            ids = np.asarray(d[f"mcq_clip_index{v}"])
            if ids.shape != (len(ok),):
                raise ValueError(f"mcq_clip_index{v} must be ({len(ok)},), got {ids.shape}")
        elif v:
            raise ValueError(f"mcq_chosen{v} needs mcq_clip_index{v}: a question variant covers some clips only")
        else:
            ids = np.arange(len(ok)) if has_clips else -1 - np.arange(len(ok))
        out[f"mcq_acc{v}"] = clip_sums(ok.sum(1).astype(float), np.full(len(ok), float(ok.shape[1])), ids)
    return out


def bootstrap_ci(sums: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]], n_boot: int = 1000,
                 seed: int = 0) -> dict[str, tuple[float, float]]:
    """Percentile 95% CIs resampling clips with replacement (keyframes and answers of a clip move
    together); one set of clip draws for every metric. ``sums``: :func:`clip_metric_sums`."""
    if not sums:
        return {}
    aligned = align_clips(*sums.values())
    return bootstrap_cis(dict(zip(sums, aligned)), n_boot, seed)


def paired_differences(a: dict[str, np.ndarray], b: dict[str, np.ndarray], metrics: list[str] | None = None,
                       n_boot: int = 1000, seed: int = 0, config: MetricsConfig | None = None) -> dict[str, PairedDiff]:
    """Row a minus row b for each metric (both predictions dicts of the same clips, e.g. the test split),
    with the paired clip bootstrap (:func:`admemo.metrics.bootstrap.paired_bootstrap`)."""
    sa, sb = clip_metric_sums(a, config), clip_metric_sums(b, config)
    out = {}
    for m in metrics or [k for k in sa if k in sb]:
        ra, rb = align_clips(sa[m], sb[m])
        out[m] = paired_bootstrap(ra, rb, n_boot, seed)
    return out
