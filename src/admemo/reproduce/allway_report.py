"""The all-way-stop reproduction's report: OUT/tables.md, OUT/results.json and the figures of a finished run.

Each section of tables.md is one function of the stage outputs it reads (Table 1 and 2 analogues, the claims, the
learnability check, the text pretraining, the perception warm-up, memory use, closed loop, portability, the
compute-matched rows, the rows over seeds, the lambda_VQA ablation, memory fidelity, decode rates, stage times);
:func:`write_tables` puts them together in the order of the page.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from admemo.eval import memory_use
from admemo.eval.claims import (DACAPO_ROW, claims_section, claims_table, frames_only_section, phase_section,
                                waiting_section)
from admemo.eval.memory import MEMORY_KEYS
from admemo.eval.seeds import SeedPlan, per_seed_table
from admemo.metrics.table import markdown_table
from admemo.reproduce.allway import AllwayRun, lam_tag, sweep_modes
from admemo.reproduce.rows import (ABLATION_ROWS, FRAMES_TABLE_ROWS, MATCHED_ROWS, MATCHED_TABLE, MEMORY_ROWS,
                                   QUALITATIVE_ROWS, ROW_TAGS, SFT_ROWS, TABLE1_KEYS, TABLE2_ROWS)
from admemo.atomic import num, write_json
from admemo.training.common import environment

CLAIMS_NOTE = ("Each line: row a − row b on the same clips; the 95% CI and the Holm-corrected CI (at the level "
               "Holm tested the line) are percentile intervals of the paired bootstrap over clips, or, where a row has "
               "several training runs, of the hierarchical bootstrap over seeds and clips (the 'resampled' column); "
               "the verdict states a direction only where the corrected CI excludes 0. Each table is corrected on "
               "its own.")


@dataclass
class Rows:
    """The metrics and 95% CIs of the run's rows (their eval's metrics.json), and the Table 1 rows in order."""

    results: dict
    cis: dict
    table1: list[str]


def metrics_of(out: Path, tag: str) -> tuple[dict, dict]:
    r = json.loads((out / "eval" / tag / "metrics.json").read_text())
    return r["metrics"], r["ci95"]


def collect(run: AllwayRun) -> Rows:
    """The rows the run evaluated: Table 1's SFT and RL rows, Table 2's variants, the compute-matched rows."""
    results, cis = {}, {}
    for row in run.sft_rows + run.rl_rows + (list(MATCHED_ROWS) if run.matched else []):
        results[row.name], cis[row.name] = metrics_of(run.out, row.tag)
    t1 = [r.name for r in run.sft_rows] + [r.name for r in run.rl_rows if r not in ABLATION_ROWS]
    return Rows(results, cis, t1)


def table1(rows: Rows) -> str:
    return markdown_table({n: rows.results[n] for n in rows.table1}, TABLE1_KEYS, {n: rows.cis[n] for n in rows.table1})


def table2(run: AllwayRun, rows: Rows) -> str:
    names = {k: v for k, v in TABLE2_ROWS.items() if v in rows.results or k == DACAPO_ROW}
    md = markdown_table({k: rows.results[v] for k, v in names.items()}, TABLE1_KEYS,
                        {k: rows.cis[v] for k, v in names.items()})
    if not run.p.rl_ablations:
        md = "Not run in this preset (`rl_ablations` is off: 2 RL steps cannot rank the variants).\n\n" + md
    return md


def memory_table(rows: Rows) -> str:
    return markdown_table({n: rows.results[n] for n in MEMORY_ROWS if n in rows.results}, list(MEMORY_KEYS),
                          {n: rows.cis[n] for n in MEMORY_ROWS if n in rows.cis})


def row_units(plan: SeedPlan, results: dict, rl_ablations: bool) -> dict[str, list[list[str]]]:
    """Row -> its eval tags as SFT seeds x RL seeds (one run: the row's own tag)."""
    units = {n: [[ROW_TAGS[n]]] for n in results}
    units.update({"No mem. (SFT only)": plan.sft_units("none"), "AD-Memo (SFT only)": plan.sft_units("ours"),
                  "AD-Memo (SFT+ref. mem)": plan.sft_units("ours", reference=True),
                  "No mem. (SFT+Da Capo)": plan.rl_units("none", "dacapo"),
                  "AD-Memo (Ours)": plan.rl_units("ours", "dacapo")})
    for row in (ABLATION_ROWS if rl_ablations else ()):
        units[row.name] = plan.rl_units("ours", row.variant, over_sft=False)
    units = {n: u for n, u in units.items() if n in results}
    if rl_ablations:
        units[DACAPO_ROW] = plan.rl_units("ours", "dacapo", over_sft=False)
    return units


def unit_labels(plan: SeedPlan, units: dict) -> dict[str, list[list[str]]]:
    """Seed labels parallel to :func:`row_units` (what each run was trained with)."""
    rl = {"No mem. (SFT+Da Capo)", "AD-Memo (Ours)"}
    ablations = {r.name for r in ABLATION_ROWS} | {DACAPO_ROW}
    return {n: plan.labels(rl=n in rl or n in ablations, over_sft=n in rl) for n in units}


def unit_sums(out: Path, units: dict[str, list[list[str]]]) -> dict[str, list[list[dict]]]:
    """Row -> per run, :func:`~admemo.metrics.predictions.clip_metric_sums` of its ``predictions.npz`` (read once)."""
    from admemo.metrics.predictions import clip_metric_sums, load_predictions
    cache: dict[str, dict] = {}

    def get(tag):
        if tag not in cache:
            cache[tag] = clip_metric_sums(load_predictions(out / "eval" / tag / "predictions.npz"))
        return cache[tag]
    return {n: [[get(t) for t in outer] for outer in u] for n, u in units.items()}


def pct(v, spec: str = ".1f") -> str:
    """``100 * v`` formatted with ``spec``; "N/A" for a value a report stores as null (NaN / inf / no value)."""
    x = num(v)
    return f"{100 * x:{spec}}" if math.isfinite(x) else "N/A"


def learnability_section(run: AllwayRun) -> str:
    if run.p.learnability is None:
        return ""
    lr = json.loads((run.out / "learnability" / "learnability.json").read_text())
    return (f"## VQA learnability check (reference memory vs no memory, same budget, {lr['train_clips']} "
            f"training clips, {lr['eval_clips']} test questions)\n\n**{lr['verdict']}**; rule-based reader on the "
            f"same reference memory: {pct(lr['reader_acc_reference'])}%.\n\n")


def pretrain_line(report: dict) -> str:
    """One line of the text-pretraining report (held-out generated questions)."""
    acc = report.get("heldout_mcq_acc", report.get("mcq_acc"))
    parts = [f"{k}: {v}" for k, v in report.items() if k in ("steps", "seconds", "final_loss", "chance_acc")]
    return (f"held-out generated questions, greedy MCQ accuracy {100 * acc:.1f}%" if isinstance(acc, (int, float)) else
            "report: " + json.dumps(report)[:300]) + ("; " + ", ".join(parts) if parts else "")


def pretrain_section(run: AllwayRun) -> str:
    if run.p.pretrain is None:
        return ""
    return f"## Text-only pretraining\n\n{pretrain_line(json.loads((run.out / 'text' / 'pretrain_report.json').read_text()))}\n\n"


def perception_line(r: dict) -> str:
    """The perception check in words: state accuracy with the frames and with blank frames, their paired difference."""
    g = r["frames_gain"]
    verdict = ("the model reads its frames" if g["significant"] and g["diff"] > 0 else
               "**the frames make no significant difference: the model does not see** (memory claims below cannot hold)")
    ci = r.get("ci95", {}).get("state_acc", [None] * 2)
    return (f"Perception prompts on {r['clips']} test clips ({r['keyframes']} keyframes), greedy: state accuracy "
            f"{pct(r['state_acc'])}% [{pct(ci[0])}, {pct(ci[1])}] with the frames, "
            f"{pct(r['state_acc_blank'])}% with blank frames; difference {pct(g['diff'], '+.1f')} pp "
            f"[{pct(g['ci95'][0], '+.1f')}, {pct(g['ci95'][1], '+.1f')}] (paired bootstrap over clips): {verdict}.")


def perception_section(run: AllwayRun) -> str:
    if run.p.perception is None:
        return ""
    check = json.loads((run.out / "perception" / "perception_check.json").read_text())
    return f"## Perception warm-up\n\n{perception_line(check)}\n\n"


def memory_use_section(run: AllwayRun) -> str:
    return memory_use.memory_use_section(run.out, ROW_TAGS, run.seed) if run.p.memory_use else ""


def closed_loop_section(run: AllwayRun) -> str:
    return (run.out / "closed_loop" / "closed_loop.md").read_text() + "\n\n" if run.p.closed_loop is not None else ""


def portability_section(run: AllwayRun) -> str:
    if run.p.portability is None:
        return ""
    return ("## Portability (Table 4 analogue: a text-only answerer given AD-Memo's own memory vs none)\n\n"
            + (run.out / "portability" / "portability.md").read_text() + "\n\n")


def steps_line(out: Path) -> str:
    """The optimiser steps of the SFT rows (their checkpoints' step)."""
    from admemo.training.common import checkpoint_step, find_checkpoint
    names = {r.run: r.name for r in SFT_ROWS + MATCHED_ROWS if r.reference is None and r.variant == "sft"}
    steps = {d: checkpoint_step(c) for d in ("sft_none", "sft_none_steps", "sft_ours", "sft_ours_c1_0")
             if (c := find_checkpoint(out / d)) is not None}
    return ("Optimiser steps: " + ", ".join(f"{names.get(d, d)} {n}" for d, n in steps.items()) +
            ". AD-Memo's memory-writing samples (c1 > 0) add steps that the no-memory row has no data for; the "
            "step-matched row trains as many steps, and AD-Memo at c1 = 0 (the paper's all-way setting) as many as "
            "the equal-epoch no-memory row.")


def matched_section(run: AllwayRun, rows: Rows) -> str:
    if not run.matched:
        return ""
    return ("## Compute-matched rows (beside Table 1's equal-epoch rows; docs/design.md 8g)\n\n"
            f"{steps_line(run.out)}\n\n"
            + markdown_table({n: rows.results[n] for n in MATCHED_TABLE}, TABLE1_KEYS,
                             {n: rows.cis[n] for n in rows.results}) + "\n\n")


def seeds_section(run: AllwayRun, units: dict, sums: dict) -> str:
    multi = {n: u for n, u in units.items() if sum(map(len, u)) > 1 and n != DACAPO_ROW}
    if not multi:
        return ""
    labels = unit_labels(run.plan, multi)
    return ("## Rows over seeds (one training run per line; the claims compare rows over their seeds)\n\n"
            + per_seed_table({n: sums[n] for n in multi}, labels) + "\n\n")


def lams_section(run: AllwayRun) -> str:
    """tables.md section "lambda_VQA ablation" (App.): AD-Memo (Ours) per lambda_VQA, each vs the default."""
    lams = run.lams
    if not lams:
        return ""
    base = f"lambda_VQA = {run.rl(init=run.out, **run.p.rl).lam:g} (AD-Memo (Ours))"
    tags = {base: ROW_TAGS["AD-Memo (Ours)"], **{f"lambda_VQA = {lam:g}": lam_tag(lam) for lam in lams}}
    res, cis = {}, {}
    for n, t in tags.items():
        res[n], cis[n] = metrics_of(run.out, t)
    claims = tuple((n, base, ("avg_ade", "stop_sr", "go_sr", "mcq_acc")) for n in tags if n != base)
    return (f"## lambda_VQA ablation (App.; AD-Memo's Da Capo, same seed and SFT model)\n\n"
            f"{markdown_table(res, TABLE1_KEYS, cis)}\n\n{claims_table(run.out, tags, claims, seed=run.seed)}\n\n")


def decode_table(rows: Rows) -> str:
    return "| Model | Decode success rate |\n|---|---|\n" + "\n".join(
        f"| {n} | {100 * r.get('decode_rate', float('nan')):.2f}% |" for n, r in rows.results.items())


def where_line(run: AllwayRun, n_clips: int) -> str:
    """Which split every evaluation read."""
    if run.split == "test":
        return (f"Every evaluation below is on the **test world** (data seed {run.p.test_seed}, {n_clips} clips; "
                f"the claims' split: no development run used it)")
    return (f"Every evaluation below is on the **validation split** (data seed {run.seed}, {n_clips} clips): a "
            "development run; its numbers choose settings and are not claims")


def times_section(lanes: int, times: dict, wall: float) -> str:
    return (f"## Time per stage (s; {lanes} lane(s) in parallel)\n\n" + "\n".join(f"- {k}: {v:.1f}" for k, v in times.items())
            + f"\n- wall time of this call: {wall:.1f}\n")


def extra_sections(run: AllwayRun, rows: Rows, units: dict, sums: dict) -> str:
    """The sections between Table 2 and the claims, those of the stages the preset runs."""
    return (learnability_section(run) + pretrain_section(run) + perception_section(run) + memory_use_section(run)
            + closed_loop_section(run) + portability_section(run) + matched_section(run, rows)
            + seeds_section(run, units, sums) + lams_section(run))


def read_split(run: AllwayRun, split: str) -> list:
    from admemo.schema.io import read_clips
    return list(read_clips(run.data / f"{split}.parquet", columns_without_frames=True,
                           on_invalid="skip" if run.skip_invalid else "raise"))


def write_tables(run: AllwayRun, times: dict, t_start: float) -> dict:
    """tables.md, results.json and the figures of a finished run; returns the rows' metrics."""
    out, p, seed = run.out, run.p, run.seed
    rows = collect(run)
    hz = {mode: [metrics_of(out, f"horizon_{mode}_T{T}")[0] for T in p.horizons] for mode in sweep_modes(p)}
    t1, t2, memory = table1(rows), table2(run, rows), memory_table(rows)
    units = row_units(run.plan, rows.results, p.rl_ablations)
    sums = unit_sums(out, units)
    test_clips, sft_clips = read_split(run, run.split), read_split(run, "sft")
    records: dict = {}
    frames_md = frames_only_section(sums, test_clips, sft_clips, {n: rows.results[n] for n in FRAMES_TABLE_ROWS
                                                                  if n in rows.results},
                                    seed=seed, records=records)  # adds the frames-only rows to sums
    claims = claims_section(sums, seed=seed, records=records)
    waiting, waiting_json = waiting_section(out, ROW_TAGS, rows.table1, seed=seed)  # C2 where memory can decide
    phases = phase_section(out, ROW_TAGS, test_clips, set(rows.results), seed=seed)  # where the stops differ
    extra = extra_sections(run, rows, units, sums)
    decode = decode_table(rows)
    figures(run, hz)
    wall = time.perf_counter() - t_start
    md = (f"# admemo reproduce --preset {run.preset}\n\n{where_line(run, len(test_clips))}.\n\n## Table 1 analogue "
          f"(all-way stop, keyframes before the GT stop; RL rows: {p.rl['steps']} steps; 95% bootstrap CIs over clips)"
          f"\n\n{t1}\n\n## Table 2 analogue (Da Capo ablation)\n\n{t2}\n\n{waiting}"
          f"{extra}{frames_md}## Claims: paired differences on the same clips, Holm-Bonferroni over each table\n\n"
          f"{CLAIMS_NOTE}\n\n{claims}\n\n{phases}"
          f"## Memory itself (fidelity of the written memory; rule-based reader on own / reference memory)\n\n"
          f"{memory}\n\n## Decode success rate\n\n{decode}\n\n" + times_section(run.lanes, times, wall))
    (out / "tables.md").write_text(md)
    write_json(out / "results.json", {"results": rows.results, "ci95": rows.cis, "eval_split": run.split,
                                      "claims": records, "stage_seconds": times, "horizon": hz,
                                      "horizons": list(p.horizons), "wall_seconds": wall, "environment": environment(),
                                      **({"waiting_keyframes": waiting_json} if waiting_json else {})})
    print(md)
    return rows.results


def figures(run: AllwayRun, hz: dict) -> None:
    """RL curves, the memory-horizon plot and the qualitative figure."""
    from admemo.viz.curves import plot_memory_horizon, plot_runs
    plot_runs({r.run: run.out / r.run for r in run.rl_rows}, run.out / "rl_curves.png")
    plot_memory_horizon(hz, run.p.horizons, run.out / "memory_horizon.png")
    qualitative(run)


def qualitative(run: AllwayRun) -> None:
    """Frames at a co-wait moment, memory timeline, and ML trajectories of the Da Capo models (one per memory mode
    of the run) vs GT."""
    import logging

    from admemo.metrics.predictions import load_predictions
    from admemo.schema.io import read_clips
    from admemo.viz.clip_figure import most_likely_trajectories, qualitative_figure
    out = run.out
    clips = list(read_clips(run.data / f"{run.split}.parquet"))
    preds = {name: load_predictions(out / "eval" / f"rl_{mode}_dacapo" / "predictions_all_keyframes.npz")
             for name, mode in QUALITATIVE_ROWS if mode in run.p.modes}
    # the clip with the longest co-wait; the keyframe is chosen by qualitative_figure (where the rows differ)
    ci = int(np.argmax([c.meta.get("cowait_s", 0) for c in clips]))
    clip = clips[ci]
    per_row = {}
    for name, d in preds.items():
        idx = np.flatnonzero(d["clip_index"] == ci)
        if len(idx) != len(clip.keyframes):
            logging.getLogger(__name__).warning(f"qualitative figure skipped: {name} has {len(idx)} keyframes of clip "
                                                f"{clip.clip_id!r}, the clip has {len(clip.keyframes)}")
            return
        per_row[name] = most_likely_trajectories(d, idx)  # (n_keyframes, 64, 2)
    qualitative_figure(clip, per_row, out / "qualitative.png")
