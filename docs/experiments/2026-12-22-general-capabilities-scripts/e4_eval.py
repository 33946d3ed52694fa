"""E4 reading of a text-pretrained model on the grid questions (text only, greedy, 128 new tokens, batches of 50).
(A) the run's held-out generated questions (heldout_report's draws: rng [0, 3], 100 easy then 100 hard) with the
episode's own memory, another episode's memory (the next draw's) and no memory block; (B) the dev world's curated
hard questions (val + test clips) with the clip's curated memory, another clip's, and none. Scored by the letter after
"Answer:", by the restated option (right when it is the correct option word for word) and by the scored answer
(agent.prompts.answer_choice: the restated option, else the letter); paired differences, 10,000 bootstrap
resamples. argv: model_dir data_dir out.json"""
import json, sys, time
from pathlib import Path
import numpy as np
from admemo.agent.memory import prompt_memory
from admemo.agent.prompts import STOP, answer_choice, build_vqa, mcq_target
from admemo.eval.general.reading import options_only_option
from admemo.models.base import PromptInput
from admemo.models.loading import load_policy
from admemo.schema.clip import MCQ
from admemo.schema.io import read_clips
from admemo.training.learnability import _asked
from admemo.training.pretrain import text_spec
from admemo.training.sft import spec_for
from admemo.training.text_general import answer_breakdown, draw_general, vqa_sample

NOF = np.zeros((0, 1, 1, 3), np.uint8)
m = load_policy(sys.argv[1]); m.eval()
data = Path(sys.argv[2])
spec, spec_none = text_spec(m, 30), spec_for(m, "none", 30)
t0, out = time.time(), {}


def boot(x, n=10000, seed=0):
    x = np.asarray(x, float); i = np.random.default_rng(seed).integers(0, len(x), (n, len(x))); mm = x[i].mean(1)
    return [round(float(x.mean()), 4), round(float(np.quantile(mm, 0.025)), 4), round(float(np.quantile(mm, 0.975)), 4)]


def answers(prompts, qs, targets):
    outs = []
    for b0 in range(0, len(prompts), 50):
        outs += m.generate(prompts[b0:b0 + 50], 0.0, 1.0, 128, STOP["vqa"])
    rows = []
    for o, q, t in zip(outs, qs, targets):
        r = answer_breakdown(o.text, q, t)
        ch = answer_choice(o.text, q.question, q.options)
        rows.append({"letter": int(ch.letter in q.correct), "restated": int(ch.restated in q.correct),
                     "scored": int(ch.chosen in q.correct), "is_option": int(ch.restated >= 0),
                     "bound": int(r["letter_matches_restated"]), "cites": int(r["cites_exact"]), "answer": r["answer"],
                     "text": o.text})
    return rows


def summary(conds):
    res = {}
    for c, rows in conds.items():
        res[c] = {k: boot([r[k] for r in rows]) for k in ("letter", "restated", "scored")}
        res[c].update({k: float(np.mean([r[k] for r in rows])) for k in ("is_option", "bound", "cites")})
        res[c]["letters"] = {L: sum(r["answer"] == L for r in rows) for L in "ABCDEF"}
    base = conds["own"]
    for c in conds:
        if c != "own":
            for k in ("letter", "restated", "scored"):
                res[f"own_minus_{c}_{k}"] = boot(np.array([r[k] for r in base], float) - np.array([r[k] for r in conds[c]], float))
    return res


def prompts_for(entries_list, qs, sp):
    return [PromptInput(build_vqa(sp, NOF, e, q.question, q.options).text, None) for e, q in zip(entries_list, qs)]


rng = np.random.default_rng([0, 3])
for which in ("easy", "hard"):
    eps = [draw_general(rng, (8, 30), which) for _ in range(100)]
    qs = [MCQ(ep.questions[k].question, ep.questions[k].options, ep.questions[k].correct) for ep, k in eps]
    targets = [vqa_sample(spec, ep, k)[1] for ep, k in eps]
    own = [ep.entries for ep, _ in eps]
    other = [eps[(i + 1) % len(eps)][0].entries for i in range(len(eps))]
    conds = {"own": answers(prompts_for(own, qs, spec), qs, targets),
             "other": answers(prompts_for(other, qs, spec), qs, targets),
             "none": answers(prompts_for([[]] * len(qs), qs, spec_none), qs, targets)}
    res = summary(conds)
    res["options_only_rule"] = boot([options_only_option(q.options) in q.correct for q in qs])
    res["kinds"] = {k: sum(kk == k for _, kk in eps) for k in set(kk for _, kk in eps)}
    res["examples"] = [{"question": q.question, "options": list(q.options), "correct": list(q.correct), "own": r["text"]}
                       for q, r in list(zip(qs, conds["own"]))[:3]]
    out[f"generated_{which}"] = res
    print(which, json.dumps({k: v for k, v in res.items() if k != "examples"}), flush=True)

clips = _asked(read_clips(data / "val.parquet"), "hard") + _asked(read_clips(data / "test.parquet"), "hard")
qs = [c.mcq for c in clips]
targets = [mcq_target(q) for q in qs]
mem = [prompt_memory(spec, c, len(c.keyframes)) for c in clips]
conds = {"own": answers(prompts_for(mem, qs, spec), qs, targets),
         "other": answers(prompts_for([mem[(i + 1) % len(mem)] for i in range(len(mem))], qs, spec), qs, targets),
         "none": answers(prompts_for([[]] * len(qs), qs, spec_none), qs, targets)}
res = summary(conds)
res["options_only_rule"] = boot([options_only_option(q.options) in q.correct for q in qs])
res["clips"] = len(clips)
out["curated_hard_valtest"] = res
print("curated", json.dumps(res), flush=True)
out["seconds"] = time.time() - t0
json.dump(out, open(sys.argv[3], "w"), indent=1, default=str)
print("seconds", out["seconds"])
