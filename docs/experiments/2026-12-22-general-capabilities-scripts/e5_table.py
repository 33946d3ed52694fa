"""E5: the plausibility table of the distractors (admemo.curation.graph.plausible.CORRECT): a weight per kind/slot, name
(its ordinal dropped: "first car ahead" -> "car ahead") and predicate, with which a distractor part takes that
predicate. Round 0: how often each predicate is the correct value of the name in that slot in generated questions
(draw_general, keyframes 8-30; the builders then drew alternatives uniformly). Each later round draws N easy + N hard
questions with the current table and multiplies each weight by (share of the name's correct values in the slot) /
(share of its distractor values), so that a predicate is as frequent in distractors as in correct options (the
questions' selection of a correct value depends on which grids exist, so the counts alone do not do it).
argv: N rounds out.py init [builders.py]; init "counts": round 0 counts the correct values of the builders in
builders.py (the E4 builders, whose alternatives were uniform: git show 0d37461:src/admemo/curation/graph/questions.py
> runs/e5/e4_questions.py), then rounds 1.. with the current builders; init "module": start from the current module's
table. rng [7, 5 + round]. E5 ran `10000 1 T0.py counts runs/e5/e4_questions.py` (round 0 only, on 10000 + 10000),
copied T0.py into the package, then `3000 4 out.py module`."""
import sys, collections, pprint
import numpy as np
from admemo.curation.graph import questions as Q
from admemo.curation.graph import plausible
from admemo.curation.graph.grammar import EGO
from admemo.training import text_general as T

n, rounds, out = int(sys.argv[1]), int(sys.argv[2]), sys.argv[3]
ORD = ("first", "second", "third", "fourth")
norm = lambda name: " ".join(w for w in name.split() if w not in ORD)


def parts(k, question, option, names, ages):
    claim = Q.parse_option(k, question, option, names, ages)
    how, *ps = claim
    if how == "any":
        (name, p), = ps[0]; return [("object/one", name, p)]
    if how == "at":
        return [(f"{k}/{slot}", name, p) for slot, (_, name, p) in zip(("anchor", "later"), ps[0])]
    if k == "object":
        return [("object/first", *ps[0][0]), ("object/then", *ps[1][0])]
    return [(f"multi_hop/{'ego' if name == EGO else 'actor'}_{t}", name, p)
            for t, part in zip(("first", "then"), ps) for name, p in part]


def count(rng):
    right, wrong = collections.Counter(), collections.Counter()
    for which in ("easy", "hard"):
        for _ in range(n):
            ep, k = T.draw_general(rng, (8, 30), which)
            d = ep.questions[k]
            ages, names = Q.entry_ages(len(ep.memory)), Q._names(ep.memory)
            for i, o in enumerate(d.options):
                for slot, name, p in parts(k, d.question, o, names, ages):
                    (right if i in d.correct else wrong)[(slot, norm(name), p)] += 1
    return right, wrong


table = {}
if sys.argv[4] == "counts":
    import importlib.util
    spec = importlib.util.spec_from_file_location("e4q", sys.argv[5]); old = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(old); old.NoQuestion = Q.NoQuestion
    new = dict(Q.BUILDERS); Q.BUILDERS.update(old.BUILDERS)
    right, _ = count(np.random.default_rng([7, 5]))
    Q.BUILDERS.update(new)
    for (slot, name, p), c in sorted(right.items()):
        table.setdefault(slot, {}).setdefault(name, {})[p] = float(c)
    start = 1
else:
    table = {sl: {nm: dict(v) for nm, v in d.items()} for sl, d in plausible.CORRECT.items()}
    start = 0
for r in range(start, rounds):
    plausible.CORRECT = table
    right, wrong = count(np.random.default_rng([7, 5 + r]))
    tot_r, tot_w = collections.Counter(), collections.Counter()
    for (slot, name, p), c in right.items(): tot_r[(slot, name)] += c
    for (slot, name, p), c in wrong.items(): tot_w[(slot, name)] += c
    dev = []
    for slot, d in table.items():
        for name, ws in d.items():
            R, W = tot_r[(slot, name)], tot_w[(slot, name)]
            if not R or not W:
                continue
            for p in ws:
                f = ((right[(slot, name, p)] + 1) / (R + len(ws))) / ((wrong[(slot, name, p)] + 1) / (W + len(ws)))
                ws[p] = float(ws[p] * min(4.0, max(0.25, f)))
                dev.append(abs(np.log(f)) * right[(slot, name, p)])
    print("round", r, "mean |log(correct share / distractor share)| weighted by correct count:",
          round(float(np.sum(dev) / max(1, sum(right.values()))), 4), flush=True)
for d in table.values():
    for ws in d.values():
        m = max(ws.values())
        for p in ws: ws[p] = float(f"{ws[p] / m:.3g}")
with open(out, "w") as f:
    f.write('"""Weights of the distractors\' alternative predicates (``{"kind/slot": {name: {predicate: weight}}}``; the name\n'
            'without its ordinal, "first car ahead" -> "car ahead"): a predicate missing from a name\'s row is never the\n'
            'correct value there and is drawn only when the clip\'s memory states it. Fitted on the generator\'s own questions\n'
            '(``admemo.training.text_general.draw_general``) so that each predicate is as frequent among a name\'s\n'
            'distractor parts as among its correct parts, by the script ``e5_table.py`` of\n'
            'docs/experiments/2026-12-22-general-capabilities.md (E5); read by :mod:`admemo.curation.graph.questions`."""\n\n')
    f.write("CORRECT = " + pprint.pformat(table, width=118, sort_dicts=True) + "\n")
