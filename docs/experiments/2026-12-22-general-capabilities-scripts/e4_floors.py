"""E4 options-only floors on fresh generated questions (E3d's draws: rng [7, 7], 1000 per type, keyframes 8-30):
the centre rule (options_only_option), the least-central option, and the bigram prior (OptionPrior fitted on 2000
other draws, rng [7, 8]); bootstrap 95% CIs (10,000 resamples). argv: n new|old out.json (old: the builders of
runs/e4/old_questions.py, for the before numbers: git show a52ed67:src/admemo/curation/graph/questions.py > runs/e4/old_questions.py)."""
import json, sys, time, importlib.util
import numpy as np
from admemo.curation.graph import questions as Q
from admemo.eval.general.reading import OptionPrior, options_only_option
from admemo.training import text_general as T

n = int(sys.argv[1]) if len(sys.argv) > 1 else 1000
if len(sys.argv) > 2 and sys.argv[2] == "old":
    spec = importlib.util.spec_from_file_location("oldq", "runs/e4/old_questions.py"); old = importlib.util.module_from_spec(spec); spec.loader.exec_module(old); old.NoQuestion = Q.NoQuestion
    Q.BUILDERS.update(old.BUILDERS)

def boot(x):
    x = np.asarray(x, float); i = np.random.default_rng(0).integers(0, len(x), (10000, len(x))); m = x[i].mean(1)
    return [round(float(x.mean()), 4), round(float(np.quantile(m, .025)), 4), round(float(np.quantile(m, .975)), 4)]

def least(options):
    import difflib
    w = [o.split() for o in options]
    s = [np.mean([difflib.SequenceMatcher(None, w[i], w[j]).ratio() for j in range(len(w)) if j != i]) for i in range(len(w))]
    return int(np.argmin(s))

out = {}
for which in ("easy", "hard"):
    t = time.time()
    r2 = np.random.default_rng([7, 7])
    eps = [T.draw_general(r2, (8, 30), which) for _ in range(n)]
    qs = [ep.questions[k] for ep, k in eps]
    r3 = np.random.default_rng([7, 8])
    prior = OptionPrior([ep.questions[k] for ep, k in (T.draw_general(r3, (8, 30), which) for _ in range(2 * n))])
    res = {"centre": boot([options_only_option(q.options) in q.correct for q in qs]),
           "least_central": boot([least(q.options) in q.correct for q in qs]),
           "bigram_prior": boot([prior.option(q.options) in q.correct for q in qs]),
           "kinds": {k: sum(kk == k for _, kk in eps) for k in set(kk for _, kk in eps)},
           "centre_by_kind": {k: boot([options_only_option(q.options) in q.correct for (_, kk), q in zip(eps, qs) if kk == k])
                              for k in set(kk for _, kk in eps)},
           "seconds": round(time.time() - t, 1)}
    out[which] = res
    print(which, res, flush=True)
# availability on generated episodes: share of 1000 fresh episodes (rng [7, 9]) with a verified question of each kind
r4 = np.random.default_rng([7, 9])
have = {k: 0 for k in Q.BUILDERS}
for _ in range(n):
    ep = T.general_episode(r4, int(r4.integers(8, 31)), tuple(Q.BUILDERS))
    for k in ep.questions:
        have[k] += 1
out["episodes_with_kind"] = {k: v / n for k, v in have.items()}
print(out["episodes_with_kind"])
json.dump(out, open(sys.argv[3] if len(sys.argv) > 3 else "/dev/null", "w"), indent=1)
