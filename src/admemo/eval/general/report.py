"""Markdown of the general world's capability checks (``OUT/general/tables.md``, "Capability checks"), each with a
plain verdict: what the check shows, and when it fails, that the tables depending on it cannot hold."""

from __future__ import annotations

import math

from admemo.atomic import num
from admemo.metrics.bootstrap import NO_DIFF


def _finite(*vs) -> bool:
    """Every value a finite number (None: a NaN as the JSON reports hold it)."""
    return all(math.isfinite(num(v)) for v in vs)


def _pct(v, ci=None) -> str:
    if not _finite(v):
        return "N/A"
    return f"{100 * v:.1f}%" + (f" [{100 * ci[0]:.1f}, {100 * ci[1]:.1f}]" if ci and _finite(*ci) else "")


def _pp(d: dict) -> str:
    if not _finite(d["diff"], *d["ci95"]):
        return "N/A"
    return f"{100 * d['diff']:+.1f} pp [{100 * d['ci95'][0]:+.1f}, {100 * d['ci95'][1]:+.1f}]"


def _m(d: dict) -> str:
    if not _finite(d["diff"], *d["ci95"]):
        return "N/A"
    return f"{d['diff']:+.2f} m [{d['ci95'][0]:+.2f}, {d['ci95'][1]:+.2f}]"


def _sig(d: dict) -> bool:
    return bool(d.get("significant"))


def perception_md(r: dict) -> str:
    """The perception check per family (:func:`admemo.eval.general.perception.perception_by_family` + ``clips``)."""
    lines = ["| family | clips | object states, frames | blank frames | gain (paired) | all states, frames | blank |",
             "|---|---|---|---|---|---|---|"]
    for fam, x in r["rows"].items():
        f, b, g = x["frames"], x["blank"], x["gain"]["object_acc"]
        lines.append(f"| {fam} | {f['clips']} | {_pct(f['object_acc'], f['ci95'].get('object_acc'))} | "
                     f"{_pct(b['object_acc'])} | {_pp(g)}{'' if _sig(g) else ' (' + NO_DIFF + ')'} | "
                     f"{_pct(f['state_acc'])} | {_pct(b['state_acc'])} |")
    g = r["rows"]["all"]["gain"]["object_acc"]
    verdict = ("the model states the objects from its frames" if _sig(g) and g["diff"] > 0 else
               "**the frames make no significant difference to the objects it writes: the model does not see them** "
               "(the memory rows cannot carry what the cameras show)")
    return (f"Model `{r.get('model', '?')}`; perception prompts (empty memory) on {r['clips']} test clips, {r['keyframes']} keyframes, greedy; entries "
            f"scored against the keyframe's own curated draft (the unmerged entry: every object the frame shows) in the general grammar; *object states* = the non-ego statements. "
            f"Verdict: {verdict}.\n\n" + "\n".join(lines))


def reading_md(r: dict) -> str:
    """The learnability check on hard questions (``learnability.json``)."""
    q = r.get("question") or "mcq"
    return (f"Trained on {r['train_clips']} SFT clips' {r.get('train_question') or q} questions, tested on {r['eval_clips']} "
            f"test clips' {q} questions (six options), reference memory vs none, same model, init and budget: "
            f"**{r['verdict']}**; decode rate {_pct(r['decode_rate']['reference'])} / {_pct(r['decode_rate']['none'])}; "
            f"the memory alone answers {_pct(r['reader_acc_reference'])} (the curation's verifier on the prompt's window).")


def writing_md(rows: dict[str, dict]) -> str:
    """Memory fidelity of each row's own memory per family (``{row: writing_check(...)}``)."""
    fams = list(next(iter(rows.values())))
    lines = ["| row | family | clips | states right | object states right | exact entries | invented statements |",
             "|---|---|---|---|---|---|---|"]
    for name, r in rows.items():
        for fam in fams:
            x = r[fam]
            lines.append(f"| {name} | {fam} | {x['clips']} | {_pct(x['state_acc'], x['ci95'].get('state_acc'))} | "
                         f"{_pct(x['object_acc'], x['ci95'].get('object_acc'))} | {_pct(x['exact'])} | "
                         f"{_pct(x['invented'], x['ci95'].get('invented'))} |")
    return ("The memory each row wrote in its rollouts (K per clip, every keyframe) against the curated memory of the "
            "same keyframe, in the general grammar (`admemo.eval.general.memory`).\n\n" + "\n".join(lines))


def driving_md(r: dict, floor: dict | None = None) -> str:
    """The driving check (:func:`admemo.eval.general.driving.driving_check`); ``floor``: the token round trip's
    Avg. ADE per group."""
    rows, base = r["rows"], r["baselines"]
    head = "| family | clips | " + " | ".join(f"{n} Avg. ADE" for n in rows + base) + \
           (" | token round trip" if floor else "") + " | " + " | ".join(f"{a} − {b}" for a in rows for b in base) + " |"
    lines = [head, "|" + "---|" * (2 + len(rows) + len(base) + bool(floor) + len(rows) * len(base))]
    for g, v in r["groups"].items():
        vals = " | ".join(f"{v['values'][n]['avg_ade']:.2f}" for n in rows + base)
        fl = f" | {floor[g]:.2f}" if floor else ""
        vs = " | ".join(f"{_m(v['vs'][f'{a} - {b}']['avg_ade'])}{'*' if _sig(v['vs'][f'{a} - {b}']['avg_ade']) else ''}"
                        for a in rows for b in base)
        lines.append(f"| {g} | {v['clips']} | {vals}{fl} | {vs} |")
    verdicts = []
    for a in rows:
        for b in base:
            d = r["groups"]["all"]["vs"][f"{a} - {b}"]["avg_ade"]
            verdicts.append(f"{a} drives {'closer to the expert than' if _sig(d) and d['diff'] < 0 else 'farther from the expert than' if _sig(d) else 'no differently from'} "
                            f"{b} ({_m(d)})")
    return ("Avg. ADE (m) on every test keyframe; baselines: `admemo.eval.general.driving` (constant velocity; IDM along "
            "the lane behind what the frame at t0 shows, stopping for red lights); * = the paired 95% CI over the "
            f"family's clips excludes 0. Verdict: {'; '.join(verdicts)}.\n\n" + "\n".join(lines))
