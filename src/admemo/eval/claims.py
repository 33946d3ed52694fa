"""The reproduction's claims: paired differences between rows on the same test clips (issue 10 item 6).

Two keyframe sets, one mechanism (each row's eval directory, per-clip metric sums, the paired clip bootstrap of
:func:`admemo.metrics.bootstrap.paired_bootstrap`):

- ``predictions.npz``: the paper's keyframes before the ground-truth stop (App. B.1; Table 1 / 2 and :data:`CLAIMS`);
- ``predictions_waiting.npz``: the *co-waiting keyframes* (:func:`admemo.eval.evaluate.waiting_mask`: the ego at
  rest at its line, before it departs), scored with ``MetricsConfig(stop_phase="waiting")`` (Go SR: departs when
  the expert does; Delta_dur: error of the remaining wait) and :data:`WAITING_CLAIMS`. Not in the paper: in the
  embedded world every vehicle that stands at its line before the ego stops is in the current frames, so on the
  paper's keyframes the order of arrival is mostly visible and memory has little to add to driving; once the ego
  stands too, who arrived first is in memory only (App. D.1's proxy: "when two vehicles are waiting
  simultaneously, the current frame alone may not reveal which arrived first").
"""

from __future__ import annotations

from pathlib import Path

from admemo.eval.evaluate import WAITING_KEYS, WAITING_METRICS
from admemo.metrics.bootstrap import align_clips, difference_table
from admemo.metrics.core import MetricsConfig
from admemo.metrics.predictions import clip_metric_sums, load_predictions, metrics_from_predictions
from admemo.metrics.table import RATE_KEYS, markdown_table

Claim = tuple[str, str, tuple[str, ...]]
"""(row a, row b, metrics): row a minus row b on the same test clips."""

CLAIMS: tuple[Claim, ...] = (  # Table 1 / 2 rows, keyframes before the ground-truth stop
    ("AD-Memo (SFT+ref. mem)", "No mem. (SFT only)", ("mcq_acc",)),                    # C3
    ("AD-Memo (SFT only)", "No mem. (SFT only)", ("mcq_acc", "avg_ade", "go_sr")),     # C1 (SFT), C2
    ("AD-Memo (Ours)", "No mem. (SFT+Da Capo)", ("mcq_acc", "avg_ade", "go_sr")),      # C1 (RL), C2
    ("AD-Memo (Ours)", "AD-Memo (SFT only)", ("avg_ade", "mcq_acc")),                  # does Da Capo help?
    ("AD-Memo (Ours)", "GRPO (traj-level reward)", ("avg_ade", "mcq_acc")),            # Table 2
    ("AD-Memo (Ours)", "Capo (no std)", ("avg_ade", "mcq_acc")),
)
WAITING_CLAIMS: tuple[Claim, ...] = (  # C2 where memory can decide: the co-waiting keyframes
    ("AD-Memo (SFT only)", "No mem. (SFT only)", ("avg_ade", "go_sr", "d_dur")),
    ("AD-Memo (SFT+ref. mem)", "No mem. (SFT only)", ("avg_ade", "go_sr", "d_dur")),
    ("AD-Memo (Ours)", "No mem. (SFT+Da Capo)", ("avg_ade", "go_sr", "d_dur")),
    ("AD-Memo (SFT+ref. mem)", "AD-Memo (SFT only)", ("avg_ade", "go_sr")),            # own vs reference memory
)
WAITING_FILE = "predictions_waiting.npz"


def aligned_rows(sums: dict[str, dict], metrics) -> dict[str, dict[str, tuple]]:
    """row -> metric -> per-clip (sums, counts) over the clips of every row that has the metric
    (``sums``: row -> :func:`~admemo.metrics.predictions.clip_metric_sums`), ready for the paired bootstrap."""
    table: dict[str, dict] = {n: {} for n in sums}
    for m in set(metrics):
        have = [n for n in sums if m in sums[n]]
        for n, pair in zip(have, align_clips(*(sums[n][m] for n in have))):
            table[n][m] = pair
    return table


def claims_markdown(table: dict[str, dict], claims: tuple[Claim, ...], n_boot: int = 1000, seed: int = 0) -> str:
    """One markdown table of every claim's paired differences (``table``: :func:`aligned_rows`)."""
    parts = [difference_table(table, [(a, b)], list(ms), n_boot, seed, RATE_KEYS) for a, b, ms in claims]
    return parts[0] + "".join("\n" + "\n".join(p.splitlines()[2:]) for p in parts[1:])


def claims_table(out: Path, row_tags: dict[str, str], claims: tuple[Claim, ...] = CLAIMS,
                 file: str = "predictions.npz", config: MetricsConfig | None = None, n_boot: int = 1000,
                 seed: int = 0, rows: set[str] | None = None, preds: dict[str, dict] | None = None) -> str:
    """Markdown table of ``claims`` from ``OUT/eval/<row_tags[row]>/<file>``; ``rows``: the rows that were run
    (claims about other rows are left out), None = all; ``config``: the metric thresholds of that keyframe set;
    ``preds``: rows whose predictions the caller has already loaded (row -> predictions dict)."""
    claims = tuple(c for c in claims if rows is None or (c[0] in rows and c[1] in rows))
    if not claims:
        return "No claim compares two rows that were run."
    preds = preds or {}
    names = {n for a, b, _ in claims for n in (a, b)}
    sums = {n: clip_metric_sums(preds[n] if n in preds else load_predictions(out / "eval" / row_tags[n] / file), config)
            for n in names}
    return claims_markdown(aligned_rows(sums, [m for _, _, ms in claims for m in ms]), claims, n_boot, seed)


def waiting_rows(out: Path, row_tags: dict[str, str], rows: list[str], n_boot: int = 1000,
                 seed: int = 0) -> tuple[dict[str, dict], dict[str, dict], dict[str, dict]]:
    """Each row's metrics and bootstrap 95% CIs over clips on the co-waiting keyframes (``predictions_waiting.npz``
    of its eval directory), and the predictions read; rows whose eval wrote none (an eval from before the file
    existed) are left out."""
    res, cis, preds = {}, {}, {}
    for n in rows:
        path = out / "eval" / row_tags[n] / WAITING_FILE
        if path.exists():
            preds[n] = load_predictions(path)
            res[n], cis[n] = metrics_from_predictions(preds[n], WAITING_METRICS, n_boot, seed)
    return res, cis, preds


def waiting_section(out: Path, row_tags: dict[str, str], rows: list[str], seed: int = 0,
                    n_boot: int = 1000) -> tuple[str, dict]:
    """tables.md section "Table 1b": the Table 1 rows on the co-waiting keyframes and :data:`WAITING_CLAIMS`.
    Returns (markdown, {"results", "ci95", "keyframes"}) for results.json."""
    res, cis, preds = waiting_rows(out, row_tags, rows, n_boot, seed)
    if not res:
        return "", {}
    n_kf = len(next(iter(preds.values()))["gt_xy"])
    md = ("## Table 1b (all-way stop, co-waiting keyframes: the ego at rest at its line, before it departs; not in "
          "the paper)\n\n"
          f"{n_kf} keyframes at which the ground-truth future starts at rest; Go SR: the prediction departs within "
          "0.7 s of the expert (or stays, when the expert stays to the horizon), Delta_dur: error of the remaining "
          "wait (s). Here another vehicle may stand at its line too, and who arrived first (so who goes first) is in "
          "memory, not in the current frame. Rows trained with and without memory differ in more than memory: a "
          "difference here is a memory effect only where the memory-use check (same model, another clip's memory) "
          "shows one on these keyframes. 95% bootstrap CIs over clips.\n\n"
          + markdown_table(res, WAITING_KEYS, cis) + "\n\n"
          + claims_table(out, row_tags, WAITING_CLAIMS, WAITING_FILE, WAITING_METRICS, n_boot, seed, set(res), preds)
          + "\n\n")
    return md, {"results": res, "ci95": cis, "keyframes": n_kf}


PHASE_CLAIMS: tuple[Claim, ...] = (  # where the memory rows' stops differ (C2's bottleneck, issue 10)
    ("AD-Memo (SFT only)", "No mem. (SFT only)", ("roll", "stop_sr")),
    ("AD-Memo (SFT+ref. mem)", "No mem. (SFT only)", ("roll", "stop_sr")),
    ("AD-Memo (Ours)", "No mem. (SFT+Da Capo)", ("roll", "stop_sr")),
)


def ego_phases(clips) -> list[str]:
    """The ego's phase in the curated memory entry ("approaches", "almost arrives", ...; "" when the entry names no
    ego) of every keyframe before the ground-truth stop, in the order of ``predictions.npz`` (clips in order, their
    :func:`~admemo.eval.evaluate.before_stop_mask` keyframes)."""
    from admemo.curation.memory import parse_memory_entry
    from admemo.eval.evaluate import before_stop_mask
    return [parse_memory_entry(kf.memory).get("ego", "") for c in clips
            for kf, keep in zip(c.keyframes, before_stop_mask(c)) if keep]


def phase_section(out: Path, row_tags: dict[str, str], clips, rows: set[str], seed: int = 0, n_boot: int = 1000) -> str:
    """tables.md section: :data:`PHASE_CLAIMS` on the keyframes before the ground-truth stop, split by the ego's
    phase in the curated entry (:func:`ego_phases`; ``clips``: the evaluated test clips, in order). Not in the paper:
    it locates where rows trained with and without memory stop differently."""
    import numpy as np
    phases = np.array(ego_phases(clips))
    claims = tuple(c for c in PHASE_CLAIMS if c[0] in rows and c[1] in rows)
    if not claims:
        return ""
    preds = {n: load_predictions(out / "eval" / row_tags[n] / "predictions.npz") for c in claims for n in c[:2]}
    for n, d in preds.items():
        if len(d["gt_xy"]) != len(phases):
            raise ValueError(f"{row_tags[n]}/predictions.npz has {len(d['gt_xy'])} keyframes, the test clips "
                             f"{len(phases)} before the stop: not the same clips")
    metrics = [m for _, _, ms in claims for m in ms]
    parts = []
    for ph in dict.fromkeys(phases.tolist()):
        keep = phases == ph
        sums = {n: clip_metric_sums({k: v[keep] for k, v in d.items() if k in ("pred_xy", "gt_xy", "logp", "pred_valid",
                                                                               "clip_index")}) for n, d in preds.items()}
        parts.append(f"Ego phase \"{ph or '(none)'}\" ({int(keep.sum())} keyframes):\n\n"
                     + claims_markdown(aligned_rows(sums, metrics), claims, n_boot, seed))
    return ("## Stops by the ego's phase (keyframes before the GT stop, split by the curated entry's ego phase; "
            "not in the paper)\n\n" + "\n\n".join(parts) + "\n\n")
