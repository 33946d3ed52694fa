"""E4: options-only floors (centre rule, bigram prior fitted on 2000 generated hard / easy questions) on a dev world's
curated questions, every verified question of each kind in meta["questions"], per split; bootstrap 95% CIs."""
import json, sys
from pathlib import Path
import numpy as np
from admemo.eval.general.reading import OptionPrior, options_only_option
from admemo.schema.clip import MCQ
from admemo.schema.io import read_clips
from admemo.training.text_general import draw_general

def boot(x):
    x = np.asarray(x, float); i = np.random.default_rng(0).integers(0, len(x), (10000, len(x))); m = x[i].mean(1)
    return [round(float(x.mean()), 4), round(float(np.quantile(m, .025)), 4), round(float(np.quantile(m, .975)), 4), len(x)]

data = Path(sys.argv[1])
r3 = np.random.default_rng([7, 8])
prior = {w: OptionPrior([ep.questions[k] for ep, k in (draw_general(r3, (8, 30), w) for _ in range(2000))]) for w in ("easy", "hard")}
out = {}
for split in ("sft", "val", "test"):
    clips = list(read_clips(data / f"{split}.parquet"))
    qs = {}
    for c in clips:
        for kind, q in (c.meta.get("questions") or {}).items():
            qs.setdefault(kind, []).append(MCQ(q["question"], tuple(q["options"]), tuple(q["correct"])))
    qs["hard"] = qs.get("past_anchor", []) + qs.get("multi_hop", [])
    for kind, ql in qs.items():
        if not ql:
            continue
        p = prior["easy" if kind == "object" else "hard"]
        out[f"{split}/{kind}"] = {"centre": boot([options_only_option(q.options) in q.correct for q in ql]),
                                  "bigram_prior": boot([p.option(q.options) in q.correct for q in ql])}
        print(split, kind, out[f"{split}/{kind}"], flush=True)
json.dump(out, open(sys.argv[2], "w"), indent=1)
