"""The reproduction's claims: paired differences between rows on the same test clips.

A claims table is a list of comparisons ``a - b`` (row, row, metric), each with a bootstrap over the clips (one
training run per row: :func:`admemo.metrics.bootstrap.clip_comparison`) or, where a row has several training seeds,
over seeds and clips (:func:`admemo.metrics.bootstrap.seed_comparison`, a hierarchical bootstrap), and
Holm-Bonferroni over the table (:func:`admemo.metrics.bootstrap.holm_table`): the verdict states a direction only
where the corrected interval excludes 0. :data:`CLAIM_TABLES` groups the reproduction's claims into three tables
(memory: C1, C3 and the question that needs memory; driving: C2, at equal epochs and at matched optimiser steps;
Da Capo: vs its SFT model, GRPO and Capo), each corrected on its own; :func:`claims_section` writes them.

Two keyframe sets, one mechanism (each row's eval directory, per-clip metric sums):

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
from admemo.metrics.bootstrap import Comparison, align_clips, clip_comparison, holm_table, seed_comparison
from admemo.metrics.core import MetricsConfig
from admemo.metrics.predictions import clip_metric_sums, load_predictions, metrics_from_predictions
from admemo.metrics.table import RATE_KEYS, markdown_table

Claim = tuple[str, str, tuple[str, ...]]
"""(row a, row b, metrics): row a minus row b on the same test clips."""

STEPS_ROW = "No mem. (SFT only, steps matched)"
"""The no-memory row trained for as many optimiser steps as AD-Memo (c1 > 0 adds memory-writing samples)."""
C1_0_ROW = "AD-Memo (SFT only, c1 = 0)"
"""AD-Memo without eq. 2's memory-writing samples (the paper's all-way setting; as many steps as No mem.)."""
STEPS_RL_ROW = "No mem. (steps matched, SFT+Da Capo)"
"""Da Capo from the step-matched no-memory model."""
RULE_ROW, CHANCE_ROW, BLANK_ROW = "Frames-only rule", "Chance", "No mem. (SFT only), blank frames"
"""Rows of the frames-only baselines (:mod:`admemo.eval.frames_rule`; blank: the no-memory model's answers with
every frame black)."""
DACAPO_ROW = "Da Capo (Ours)"
"""AD-Memo's Da Capo runs from the base SFT model only (its RL seeds): Table 2's variants all start from that model."""
MEM_METRICS = ("mcq_acc", "mcq_acc_wait")
DRIVE_METRICS = ("avg_ade", "go_sr")
CLAIM_TABLES: dict[str, tuple[Claim, ...]] = {
    "Memory (C1, C3; mcq_acc: the paper's end-of-clip question, mcq_acc_wait: the question that needs memory)": (
        ("AD-Memo (SFT+ref. mem)", "No mem. (SFT only)", MEM_METRICS),                  # C3
        ("AD-Memo (SFT only)", "No mem. (SFT only)", MEM_METRICS),                      # C1 after SFT
        ("AD-Memo (Ours)", "No mem. (SFT+Da Capo)", MEM_METRICS),                       # C1 after Da Capo
        ("AD-Memo (SFT+ref. mem)", RULE_ROW, ("mcq_acc_wait",)),                        # memory is needed
        ("AD-Memo (SFT only)", RULE_ROW, ("mcq_acc_wait",)),
        ("AD-Memo (Ours)", RULE_ROW, ("mcq_acc_wait",)),
    ),
    "Driving (C2; keyframes before the GT stop; equal epochs, then matched optimiser steps)": (
        ("AD-Memo (SFT only)", "No mem. (SFT only)", DRIVE_METRICS),                    # C2 after SFT, equal epochs
        ("AD-Memo (SFT only)", STEPS_ROW, DRIVE_METRICS),                               # ... matched steps
        (C1_0_ROW, "No mem. (SFT only)", DRIVE_METRICS),                                # ... c1 = 0: same steps
        ("AD-Memo (Ours)", "No mem. (SFT+Da Capo)", DRIVE_METRICS),                     # C2 after Da Capo
        ("AD-Memo (Ours)", STEPS_RL_ROW, DRIVE_METRICS),                                # ... from step-matched SFT
    ),
    "Da Capo (Table 2; the variants from the same SFT model: Da Capo (Ours) is AD-Memo (Ours)'s runs from it)": (
        ("AD-Memo (Ours)", "AD-Memo (SFT only)", ("avg_ade", "go_sr", "mcq_acc")),      # does Da Capo help?
        (DACAPO_ROW, "GRPO (traj-level reward)", ("avg_ade", "stop_sr", "go_sr", "mcq_acc")),
        (DACAPO_ROW, "Capo (no std)", ("avg_ade", "stop_sr", "go_sr", "mcq_acc")),
    ),
}
FRAMES_CLAIMS: tuple[Claim, ...] = (  # are the frames-only baselines near chance?
    (RULE_ROW, CHANCE_ROW, MEM_METRICS),
    ("No mem. (SFT only)", CHANCE_ROW, MEM_METRICS),
    (BLANK_ROW, CHANCE_ROW, MEM_METRICS),
    ("No mem. (SFT only)", BLANK_ROW, MEM_METRICS),
)
CLAIMS: tuple[Claim, ...] = (  # Table 1 / 2 rows, keyframes before the ground-truth stop (one table)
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
    """One markdown table of every claim's paired differences, Holm-corrected over the table (``table``:
    :func:`aligned_rows`)."""
    comps = [clip_comparison(a, b, m, table[a][m], table[b][m], n_boot, seed)
             for a, b, ms in claims for m in ms if m in table[a] and m in table[b]]
    return holm_table(comps, RATE_KEYS)


Units = dict[str, list[list[dict]]]
"""row -> its evaluations as SFT seeds x RL seeds, each the :func:`~admemo.metrics.predictions.clip_metric_sums`
of one evaluation (a row of one training run: ``[[sums]]``)."""


def comparisons(units: Units, claims: tuple[Claim, ...], n_boot: int = 1000, seed: int = 0) -> list[Comparison]:
    """The claims' comparisons over the rows present (both rows, and the metric in both): the paired clip
    bootstrap where both rows are one run, else the hierarchical bootstrap over seeds and clips."""
    out = []
    for a, b, ms in claims:
        if a not in units or b not in units:
            continue
        for m in ms:
            evals = [e for r in (a, b) for outer in units[r] for e in outer]
            if not all(m in e for e in evals):
                continue
            aligned = iter(align_clips(*(e[m] for e in evals)))
            nested = {r: [[next(aligned) for _ in outer] for outer in units[r]] for r in (a, b)}
            if sum(map(len, nested[a])) == 1 and sum(map(len, nested[b])) == 1:
                out.append(clip_comparison(a, b, m, nested[a][0][0], nested[b][0][0], n_boot, seed))
            else:
                out.append(seed_comparison(a, b, m, nested[a], nested[b], n_boot, seed))
    return out


def claims_section(units: Units, n_boot: int = 4000, seed: int = 0, tables: dict | None = None,
                   records: dict | None = None) -> str:
    """The claims tables (:data:`CLAIM_TABLES` by default), each Holm-corrected on its own; ``records``: a dict
    that gets each table's rows (:func:`~admemo.metrics.bootstrap.holm_rows`) under its title."""
    parts = []
    for title, claims in (tables or CLAIM_TABLES).items():
        comps = comparisons(units, claims, n_boot, seed)
        if comps:
            rows: list = []
            parts.append(f"### {title}\n\n{holm_table(comps, RATE_KEYS, records=rows)}")
            if records is not None:
                records[title] = rows
    return "\n\n".join(parts) if parts else "No claim compares two rows that were run."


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


PHASE_CLAIMS: tuple[Claim, ...] = (  # where the memory rows' stops differ (C2's bottleneck, docs/design.md 8e)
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


def frames_only_section(sums: Units, clips, train_clips, results: dict[str, dict], n_boot: int = 4000,
                        seed: int = 0, records: dict | None = None) -> str:
    """tables.md section "The question that needs memory": the frames-only baselines beside the model rows, on the
    paper's end-of-clip question and on the question that needs memory (:mod:`admemo.eval.question_time`), and
    :data:`FRAMES_CLAIMS` (are they near chance?). Adds the rows :data:`RULE_ROW` (the best
    :mod:`admemo.eval.frames_rule` rule at each moment, chosen on ``train_clips``: the SFT split), :data:`CHANCE_ROW`
    and :data:`BLANK_ROW` (from the no-memory row's blank-frame answers) to ``sums`` for the claims.
    ``clips``: the evaluated clips in the evaluation's order; ``results``: model row -> its metrics."""
    from admemo.eval.frames_rule import RULES, best_rule, rule_sums
    from admemo.metrics.bootstrap import bootstrap_cis, ratio
    best = {w: best_rule(train_clips, w) for w in ("end", "wait")}
    key = {"end": "mcq_acc", "wait": "mcq_acc_wait"}
    sums[CHANCE_ROW] = [[{key[w]: rule_sums(None, clips, w) for w in key}]]
    sums[RULE_ROW] = [[{key[w]: rule_sums(best[w], clips, w) for w in key}]]
    none = sums.get("No mem. (SFT only)")
    if none and all("mcq_acc_blank" in e and "mcq_acc_wait_blank" in e for outer in none for e in outer):
        sums[BLANK_ROW] = [[{"mcq_acc": e["mcq_acc_blank"], "mcq_acc_wait": e["mcq_acc_wait_blank"]}
                            for e in outer] for outer in none]
    n_q = {w: len(rule_sums(None, clips, w)[0]) for w in key}
    lines = ["| row | MCQ, end of clip (paper) | MCQ, while the asked vehicles wait (needs memory) |", "|---|---|---|"]

    def cell(pair):
        if pair is None or not pair[2].sum():
            return "N/A"
        _, s_, c_ = pair
        lo, hi = bootstrap_cis({"m": (s_, c_)}, n_boot, seed)["m"]
        return f"{100 * ratio(s_, c_):.1f}% [{100 * lo:.1f}, {100 * hi:.1f}]"

    def row(name, per):
        lines.append(f"| {name} | {cell(per.get('mcq_acc'))} | {cell(per.get('mcq_acc_wait'))} |")
    row(f"{CHANCE_ROW} (mean of #correct / #options)", sums[CHANCE_ROW][0][0])
    for r in RULES:
        tag = " **(best on SFT, end)**" * (r == best["end"]) + " **(best on SFT, wait)**" * (r == best["wait"])
        row(f"rule: {r.name}{tag}", {key[w]: rule_sums(r, clips, w) for w in key})
    if BLANK_ROW in sums:
        row(BLANK_ROW, sums[BLANK_ROW][0][0])
    for n in results:
        if n in sums:
            row(n, sums[n][0][0])
    claims = claims_section(sums, n_boot, seed, {"Frames-only baselines vs chance": FRAMES_CLAIMS}, records)
    if records is not None:
        records["frames_only_rules"] = {w: best[w].name for w in best}
        records["questions"] = {**n_q, "clips": len(clips)}
    return ("## The question that needs memory, and the frames-only baselines (not in the paper)\n\n"
            f"The paper asks its question at the end of the clip ({n_q['end']} questions here), when an earlier arriver "
            "has usually moved off. Asked instead at the last keyframe at which every asked vehicle still waits "
            f"(its arrival already in memory; {n_q['wait']} of the {len(clips)} clips have such a keyframe), the "
            "frames show who stands, not who came first. Frames-only baselines: rules that see only each asked "
            "vehicle's phase at question time (approaching / waiting / left; the best of six chosen on the SFT "
            "split, per moment) and the no-memory model with every frame black (blank frames). Model rows: their "
            f"base seed's run. 95% bootstrap CIs over clips.\n\n" + "\n".join(lines) + "\n\n" + claims + "\n\n")
