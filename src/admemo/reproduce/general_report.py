"""The general-driving reproduction's report: OUT/general/tables.md and results.json of a finished run.

Tables: the Table 3 analogue with clip-bootstrap 95% CIs and paired differences vs no memory; the per-scene table
(AD-Memo (Ours) minus No mem. (SFT+Da Capo), gains positive = better, as the paper's Table "Which Scene Does AD-Memo
Benefit the Most?"); the easy-vs-hard question check; the decision-graph ablation; the capability checks and
portability where they ran. Each is one function below; :func:`write_tables` puts them together.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

from admemo.eval.evaluate import GENERAL_KEYS
from admemo.metrics.bootstrap import NO_DIFF, align_clips, difference_table, paired_bootstrap
from admemo.metrics.predictions import clip_metric_sums, load_predictions
from admemo.metrics.table import RATE_KEYS, markdown_table
from admemo.reproduce.allway_report import pct
from admemo.reproduce.general import GeneralRun
from admemo.reproduce.rows import GENERAL_ROWS, TABLE3_ROWS, tags
from admemo.atomic import write_json

TAGS = tags(GENERAL_ROWS)
"""Row name -> eval tag."""
TABLE3 = [r.name for r in TABLE3_ROWS]
TABLE3_KEYS = [k for k in GENERAL_KEYS if k != "decode_rate"]
VS_NO_MEMORY = (("CoT mem. (SFT only)", "No mem. (SFT only)"), ("AD-Memo (SFT only)", "No mem. (SFT only)"),
                ("AD-Memo (SFT+ref. mem)", "No mem. (SFT only)"), ("AD-Memo (Ours)", "No mem. (SFT+Da Capo)"))
SCENE_PAIR = ("AD-Memo (Ours)", "No mem. (SFT+Da Capo)")
SCENE_KEYS = ("min_ade", "avg_ade", "ml_ade", "min_fde", "avg_fde", "ml_fde")
OVERFIT_ROWS = (("AD-Memo, train easy -> test easy", "AD-Memo (SFT only), test easy"),
                ("AD-Memo, train easy -> test hard", "AD-Memo (SFT only)"),
                ("AD-Memo, train hard -> test hard", "AD-Memo (SFT only), train hard"),
                ("AD-Memo, train hard -> test easy", "AD-Memo (SFT only), train hard, test easy"),
                ("No mem., train easy -> test hard", "No mem. (SFT only)"))
OVERFIT_PAIRS = {"train hard - train easy (test hard)": ("AD-Memo (SFT only), train hard", "AD-Memo (SFT only)"),
                 "test easy - test hard (train easy)": ("AD-Memo (SFT only), test easy", "AD-Memo (SFT only)")}
GRAPH_PAIR = ("AD-Memo (SFT only)", "AD-Memo (SFT only), no decision graph")
SCENE_MIN_CLIPS = 5
"""A scene's paired CI is read (``*``) only with at least this many test clips (a bootstrap over 1-4 clips is no test)."""


def _row_metrics(out: Path, tag: str) -> tuple[dict, dict, dict]:
    r = json.loads((out / "eval" / tag / "metrics.json").read_text())
    return r["metrics"], r["ci95"], r


def _sums(out: Path, tag: str) -> dict:
    return clip_metric_sums(load_predictions(out / "eval" / tag / "predictions.npz"))


def paired(out: Path, a: str, b: str, metrics, n_boot: int, seed: int, clips: np.ndarray | None = None) -> dict:
    """Row a minus row b per metric with the paired clip bootstrap: {metric: PairedDiff.to_dict()}; ``clips``
    restricts both rows to those clip indices (a scene)."""
    sa, sb = _sums(out, TAGS[a]), _sums(out, TAGS[b])
    res = {}
    for m in metrics:
        if m not in sa or m not in sb:
            continue
        ra, rb = sa[m], sb[m]
        if clips is not None:
            ra, rb = (tuple(x[np.isin(r[0], clips)] for x in r) for r in (ra, rb))
        (ua, ub) = align_clips(ra, rb)
        if not len(ua[0]):
            continue
        res[m] = paired_bootstrap(ua, ub, n_boot, seed).to_dict()
    return res


def _verdict(d: dict, a: str) -> str:
    if not d["significant"]:
        return NO_DIFF
    return f"{a} {'higher' if d['diff'] > 0 else 'lower'}"


def collect(out: Path) -> tuple[dict, dict, dict]:
    """(metrics, CIs, eval info) of every row."""
    results, cis, info = {}, {}, {}
    for name, tag in TAGS.items():
        results[name], cis[name], r = _row_metrics(out, tag)
        info[name] = {k: r.get(k) for k in ("clips", "keyframes_evaluated", "questions_missing", "question")}
    return results, cis, info


def per_row_sums(out: Path) -> dict:
    """Row -> metric -> the clips' sums, aligned across the rows that have the metric."""
    rows = {n: _sums(out, TAGS[n]) for n in TAGS}
    per_row = {n: {} for n in TAGS}
    for m in TABLE3_KEYS:
        have = [n for n in TAGS if m in rows[n]]
        for n, pair in zip(have, align_clips(*(rows[n][m] for n in have))):
            per_row[n][m] = pair
    return per_row


def scene_section(out: Path, test: list, n_boot: int, seed: int) -> tuple[dict, str]:
    """The per-scene table (the paper's gains: no memory minus AD-Memo, positive = AD-Memo better)."""
    scenes = np.array([c.meta.get("scene", "others") for c in test])
    per_scene, lines = {}, ["| scene | ADE gain (min / Avg. / ML) | FDE gain (min / Avg. / ML) | share | clips |",
                            "|---|---|---|---|---|"]
    for sc in sorted(set(scenes), key=lambda s: (-(scenes == s).sum(), s)):
        idx = np.flatnonzero(scenes == sc)
        d = paired(out, SCENE_PAIR[1], SCENE_PAIR[0], SCENE_KEYS, n_boot, seed, clips=idx)
        tested = len(idx) >= SCENE_MIN_CLIPS
        per_scene[sc] = {"gain": d, "share": float(len(idx) / len(test)), "clips": int(len(idx)), "tested": tested}
        cell = lambda ks: " / ".join(f"{d[k]['diff']:+.3f}{'*' if tested and d[k]['significant'] else ''}"  # noqa: E731
                                     if k in d else "N/A" for k in ks)
        lines.append(f"| {sc} | {cell(SCENE_KEYS[:3])} | {cell(SCENE_KEYS[3:])} | {100 * len(idx) / len(test):.1f}% | {len(idx)} |")
    return per_scene, "\n".join(lines)


def overfit_section(out: Path, results: dict, cis: dict, info: dict, n_boot: int, seed: int) -> tuple[dict, str]:
    """Easy vs hard questions (the paper's overfitting check)."""
    chance = _chance(out, TAGS[OVERFIT_ROWS[1][1]])
    lines = ["| training -> test questions | MCQ Acc. [95% CI] | questions |", "|---|---|---|"]
    for label, row in OVERFIT_ROWS:
        n_q = info[row]["clips"] - (info[row]["questions_missing"] or 0)
        lines.append(f"| {label} | {_fmt_rate(results[row].get('mcq_acc'), cis[row].get('mcq_acc'))} | {n_q} |")
    lines.append(f"| chance (hard test questions: correct options / options) | {100 * chance:.2f}% | |")
    overfit = {"rows": {label: {"row": row, "mcq_acc": results[row].get("mcq_acc"), "ci95": cis[row].get("mcq_acc")}
                        for label, row in OVERFIT_ROWS}, "chance_hard": chance,
               **{k: paired(out, a, b, ["mcq_acc"], n_boot, seed).get("mcq_acc") for k, (a, b) in OVERFIT_PAIRS.items()}}
    for k in OVERFIT_PAIRS:
        d = overfit[k]
        if d:
            lines.append(f"| paired: {k} | {100 * d['diff']:+.2f} pp [{100 * d['ci95'][0]:+.1f}, {100 * d['ci95'][1]:+.1f}] "
                         f"({_verdict(d, k.split(' - ')[0])}) | {d['n_clips']} |")
    return overfit, "\n".join(lines)


def graph_section(out: Path, results: dict, cis: dict, per_row: dict, n_boot: int, seed: int) -> tuple[dict, str]:
    """The decision-graph ablation: AD-Memo SFT on memory curated without the decision graph."""
    md = markdown_table({n: results[n] for n in GRAPH_PAIR}, TABLE3_KEYS + ["decode_rate"], {n: cis[n] for n in GRAPH_PAIR})
    diff = difference_table(per_row, [GRAPH_PAIR], TABLE3_KEYS, n_boot, seed, RATE_KEYS)
    words = {v: _memory_words(out / d / "sft.parquet") for v, d in (("graph", "data"), ("no graph", "data_nograph"))}
    return words, (f"## Decision-graph ablation (AD-Memo SFT on memory curated without the decision graph)\n\n{md}\n\n"
                   f"{diff}\n\nMemory words per entry (SFT split): with graph {words['graph']:.1f}, "
                   f"without {words['no graph']:.1f}.\n\n")


def write_tables(run: GeneralRun, times: dict, t0: float) -> dict:
    """The tables of a finished run: OUT/general/tables.md and results.json."""
    from admemo.schema.io import read_clips
    wall = time.perf_counter() - t0
    out, p, seed = run.out, run.p, run.seed
    n_boot = max(int(p.eval.get("bootstrap", 1000)), 200)
    results, cis, info = collect(out)
    t3 = markdown_table({n: results[n] for n in TABLE3}, TABLE3_KEYS + ["decode_rate"], {n: cis[n] for n in TABLE3})
    per_row = per_row_sums(out)
    diffs = difference_table(per_row, list(VS_NO_MEMORY), TABLE3_KEYS, n_boot, seed, RATE_KEYS)
    paired_res = {f"{a} - {b}": paired(out, a, b, TABLE3_KEYS, n_boot, seed) for a, b in VS_NO_MEMORY}
    test = list(read_clips(out / "data" / "test.parquet"))[:info[SCENE_PAIR[0]]["clips"]]
    per_scene, scene_md = scene_section(out, test, n_boot, seed)
    overfit, overfit_md = overfit_section(out, results, cis, info, n_boot, seed)
    words, graph_md = graph_section(out, results, cis, per_row, n_boot, seed)
    checks, checks_md = capability_checks(run, test, n_boot, seed)
    md = (f"# admemo reproduce --preset {run.preset} (general driving)\n\n"
          f"Test split: {len(test)} clips, hard questions (App. D.2), every keyframe; K = {p.eval.get('rollouts')} "
          f"rollouts; 95% bootstrap CIs over clips.\n\n## Table 3 analogue\n\n{t3}\n\n"
          f"## Paired differences vs no memory (same test clips; paired bootstrap)\n\n{diffs}\n\n"
          f"## Per scene: {SCENE_PAIR[0]} vs {SCENE_PAIR[1]}\n\nGain = no memory minus AD-Memo (m; positive = AD-Memo "
          f"better); * = the paired 95% CI excludes 0 (read only for scenes with >= {SCENE_MIN_CLIPS} test clips), otherwise "
          f"{NO_DIFF}.\n\n{scene_md}\n\n## Easy vs hard questions (overfitting check)\n\n{overfit_md}\n\n"
          f"{graph_md}{checks_md}{_portability_md(out)}## Time per stage (s; {run.lanes} lane(s) in parallel)\n\n" +
          "\n".join(f"- {k}: {v:.1f}" for k, v in times.items()) + f"\n- wall time of this call: {wall:.1f}\n")
    (out / "tables.md").write_text(md)
    res = {"results": results, "ci95": cis, "rows": info, "paired_vs_no_memory": paired_res, "per_scene": per_scene,
           "overfit": overfit, "decision_graph": {"paired": paired(out, *GRAPH_PAIR, TABLE3_KEYS, n_boot, seed),
                                                  "memory_words_per_entry": words},
           "stage_seconds": times, "wall_seconds": wall, "preset": run.preset, "test_clips": len(test),
           "capability_checks": checks}
    if (out / "portability" / "portability.json").exists():
        port = json.loads((out / "portability" / "portability.json").read_text())
        res["portability"] = {k: port[k] for k in ("clips", "question", "sources", "rows", "text_training")}
    write_json(out / "results.json", res)
    print(md)
    return res


WRITING_ROWS = ("AD-Memo (SFT only)", "AD-Memo (Ours)")
"""Rows whose own memory the writing check scores."""
DRIVING_ROWS = ("No mem. (SFT only)", "No mem. (SFT+Da Capo)")
"""Rows the driving check compares with the baselines."""


def capability_checks(run: GeneralRun, test: list, n_boot: int, seed: int) -> tuple[dict, str]:
    """The capability checks of the run (what ran): perception, reading, writing, driving; (results, markdown)."""
    from admemo.agent.spec import AgentSpec
    from admemo.eval.general import driving, memory, report
    from admemo.models.loading import load_policy
    out, p = run.out, run.p
    res, parts = {}, []
    if (out / "check_perception" / "perception_check.json").exists():
        res["perception"] = json.loads((out / "check_perception" / "perception_check.json").read_text())
        parts.append("### Perception (per scene family)\n\n" + report.perception_md(res["perception"]))
    if (out / "learnability" / "learnability.json").exists():
        res["reading"] = json.loads((out / "learnability" / "learnability.json").read_text())
        parts.append("### Reading (learnability check on hard questions)\n\n" + report.reading_md(res["reading"]))
    if p.checks:
        res["writing"] = {n: memory.writing_check(out / "eval" / TAGS[n], test, n_boot, seed) for n in WRITING_ROWS}
        parts.append("### Writing (own memory vs the curated memory, per scene family)\n\n" + report.writing_md(res["writing"]))
        spec = getattr(load_policy(out / "sft_none" / "model"), "agent_spec", None) or AgentSpec.for_bins(128, 8, 5)
        rows = {n: out / "eval" / TAGS[n] / "predictions_all_keyframes.npz" for n in DRIVING_ROWS}
        d = driving.driving_check(rows, test, n_boot=n_boot, seed=seed)
        fl = driving.driving_check({}, test, {"tokens": lambda c: driving.tokenizer_floor(c, spec.action_space)},
                                   n_boot=0, seed=seed)
        floor = {g: v["values"]["tokens"]["avg_ade"] for g, v in fl["groups"].items()}
        res["driving"] = {**d, "token_round_trip_avg_ade": floor}
        parts.append("### Driving without memory (per scene family, against two baselines)\n\n" + report.driving_md(d, floor))
    if not parts:
        return res, ""
    return res, "## Capability checks (each measured alone)\n\n" + "\n\n".join(parts) + "\n\n"


def _portability_md(out: Path) -> str:
    f = out / "portability" / "portability.md"
    if not f.exists():
        return ""
    return ("## Portability (Table 4 analogue: a text-only answerer given AD-Memo's own memory, the memory of AD-Memo "
            "trained on unmerged memory, or none)\n\n" + f.read_text() + "\n")


def _fmt_rate(v, ci) -> str:
    """A rate with its CI; "N/A" where the report stores null (NaN / no value), the CI left out where it does."""
    rate = pct(v, ".2f")
    if rate == "N/A":
        return rate
    bounds = [pct(c) for c in ci] if ci is not None and len(ci) == 2 else ["N/A"]
    return f"{rate}%" + (f" [{bounds[0]}, {bounds[1]}]" if "N/A" not in bounds else "")


def _chance(out: Path, tag: str) -> float:
    """Expected accuracy of a uniform random answer over the row's questions (correct options / options)."""
    d = load_predictions(out / "eval" / tag / "predictions.npz")
    c = d.get("mcq_correct")
    return float(np.mean(c.sum(1) / c.shape[1])) if c is not None and len(c) else float("nan")


def _memory_words(path: Path) -> float:
    from admemo.schema.io import read_clips
    n = [len(kf.memory.split()) for c in read_clips(path) for kf in c.keyframes if kf.memory]
    return float(np.mean(n)) if n else float("nan")
