"""Issue 29 item 1 reading check, dev world: VQA-only SFT (frames + memory) from the E3c text model on the SFT split's
hard questions, reference (curated) memory vs none (LearnabilityConfig defaults: lr 2e-3, batch 16), answered greedily
on val + test hard clips, scored by the letter and by the restated option; the reference model also with another clip's
memory."""
import json, sys, time
from pathlib import Path
import numpy as np
import torch
from admemo.agent.memory import prompt_memory
from admemo.agent.prompts import STOP, ClipFrames, answer_target, vqa_prompt
from admemo.schema.io import read_clips
from admemo.training.learnability import LearnabilityConfig, _asked, _build, _vqa_samples, train_vqa
from admemo.training.sft import spec_for
from admemo.training.text_general import answer_breakdown
from admemo.blocks import build

init, out, steps = sys.argv[1], Path(sys.argv[2]), int(sys.argv[3])
cfg = build(LearnabilityConfig, data=Path("runs/dev101/data"), init=Path(init), question="hard", window=30, steps=steps)
train = _asked(read_clips(cfg.io.data / "sft.parquet"), "hard")
ev = _asked(read_clips(cfg.io.data / "val.parquet"), "hard") + _asked(read_clips(cfg.io.data / "test.parquet"), "hard")
out.mkdir(parents=True, exist_ok=True)
res = {"train_clips": len(train), "eval_clips": len(ev), "steps": steps}

def boot(x, n=10000):
    x = np.asarray(x, float); i = np.random.default_rng(0).integers(0, len(x), (n, len(x)))
    return [float(np.quantile(x[i].mean(1), 0.025)), float(np.quantile(x[i].mean(1), 0.975))]

@torch.no_grad()
def score(model, spec, other=False):
    prompts = [vqa_prompt(spec, c, ClipFrames(c), prompt_memory(spec, ev[(i + 1) % len(ev)] if other else c,
               len((ev[(i + 1) % len(ev)] if other else c).keyframes))) for i, c in enumerate(ev)]
    outs = []
    for b0 in range(0, len(prompts), 32):
        outs += model.generate(prompts[b0:b0 + 32], 0.0, 1.0, 128, STOP["vqa"])
    rows = [answer_breakdown(o.text, c.mcq, answer_target(c)) for o, c in zip(outs, ev)]
    return ([int(r["correct"]) for r in rows],
            [int(r["restated_option"] is not None and r["restated_option"] in c.mcq.correct) for r, c in zip(rows, ev)],
            float(np.mean([r["letter_matches_restated"] for r in rows])))

got = {}
for mode in ("reference", "none"):
    t0 = time.time()
    model = _build(cfg, train)
    spec = spec_for(model, mode, cfg.window, "memory")
    losses = train_vqa(cfg, model, _vqa_samples(spec, train))
    res[f"{mode}_train_s"], res[f"{mode}_final_loss"] = time.time() - t0, float(np.mean(losses[-10:]))
    got[mode] = score(model, spec)
    if mode == "reference":
        got["other"] = score(model, spec, other=True)
    for k in ([mode, "other"] if mode == "reference" else [mode]):
        L, R, M = got[k]
        res[k] = {"acc_letter": float(np.mean(L)), "ci_letter": boot(L), "acc_restated": float(np.mean(R)),
                  "ci_restated": boot(R), "letter_matches_restated": M}
    res[f"{mode}_total_s"] = time.time() - t0
    print(mode, {k: v for k, v in res.items() if k.startswith(mode) or k == "other"}, flush=True)
    json.dump(res, open(out / "reading.json", "w"), indent=1)
for a, b in (("reference", "none"), ("reference", "other")):
    for j, tag in ((0, "letter"), (1, "restated")):
        d = np.array(got[a][j], float) - np.array(got[b][j], float)
        res[f"{a}_minus_{b}_{tag}"] = [float(d.mean()), boot(d)]
print({k: v for k, v in res.items() if "minus" in k}, flush=True)
json.dump(res, open(out / "reading.json", "w"), indent=1)
