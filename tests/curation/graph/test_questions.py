"""The decision-graph question builders (admemo.curation.graph.questions) on hand-made memories: six options that form
a 2 x 3 grid over the two facts (no option is the centre of the set), exactly one true of the memory and of a scene,
and a rule that reads no memory at chance on generated questions."""

from collections import Counter

import numpy as np
import pytest

from admemo.curation.graph import schemas as s
from admemo.curation.graph.grammar import EGO
from admemo.curation.graph.questions import (NoQuestion, SceneOracle, entry_ages, multi_hop_question, option_holds,
                                              parse_option, past_anchor_question, object_question, verify)
from admemo.eval.general.reading import OptionPrior, options_only_accuracy
from admemo.schema.clip import MCQ
from admemo.training.text_general import draw_general

NAMES = {"car ahead": "c1", "pedestrian on the right": "p1", "traffic light": "tl1", EGO: EGO}


def memory(*texts):
    """MemoryEntry per text (oldest first), statements split on '; ', names of NAMES."""
    def st(part):
        name = max((n for n in NAMES if part.startswith(n + " ")), key=len)
        return s.NamedStatement(NAMES[name], name, part[len(name) + 1:])
    return tuple(s.MemoryEntry(i, t, tuple(st(p) for p in t.split("; "))) for i, t in enumerate(texts))


PED = memory(*(["ego keeps its speed; pedestrian on the right waits at the roadside"] * 2
               + ["ego slows down; pedestrian on the right enters the road"] * 2
               + ["ego stops; pedestrian on the right crosses from the right"] * 3
               + ["ego is stopped; pedestrian on the right has cleared the ego's path"] * 2
               + ["ego starts moving; car ahead leads the ego"] * 2))


class FakeScene:
    """The facts of the memory, plus ``extra`` (index, subject, predicate) that hold in the scene too."""

    def __init__(self, mem, extra=()):
        self.true = {(e.index, st.subject, st.predicate) for e in mem for st in e.statements} | set(extra)

    def statement(self, index, subject, predicate):
        return (index, subject, predicate) in self.true


def parts(kind, q):
    """The two grid components of each option: (first fact, later fact) or (ego sequence, actor sequence)."""
    names = [n for n in NAMES]
    out = []
    for o in q.options:
        claim = parse_option(kind, q.question, o, names, entry_ages(len(PED)))
        assert claim is not None, o
        if kind == "past_anchor":
            (_, x, p), (_, y, r) = claim[1]
            out.append(((x, p), (y, r)))
        elif kind == "multi_hop":
            (e1, a1), (e2, a2) = claim[1], claim[2]
            out.append(((e1[1], e2[1]), (a1, a2)))
        else:
            out.append((claim[1][0][1], claim[2][0][1]))
    return out


def assert_grid(cells):
    """Six distinct cells over 2 x 3 (or 3 x 2) component values, every value shared by the same number of cells."""
    assert len(set(cells)) == 6
    rows, cols = Counter(r for r, _ in cells), Counter(c for _, c in cells)
    assert sorted([len(rows), len(cols)]) == [2, 3]
    assert len(set(rows.values())) == 1 and len(set(cols.values())) == 1
    assert set(cells) == {(r, c) for r in rows for c in cols}


@pytest.mark.parametrize("build, kind", [(past_anchor_question, "past_anchor"), (multi_hop_question, "multi_hop"),
                                         (object_question, "object")])
@pytest.mark.parametrize("seed", range(5))
def test_grid_with_exactly_one_true_option(build, kind, seed):
    ages = entry_ages(len(PED))
    q = build(PED, ages, np.random.default_rng(seed))
    assert q.kind == kind and len(q.correct) == 1
    holds = [option_holds(kind, q.question, o, PED, ages) for o in q.options]
    assert [i for i, h in enumerate(holds) if h] == list(q.correct)
    assert verify(s.VerifyInput("c", PED, ages, q)).supported
    cells = parts(kind, q)
    assert_grid(cells)
    if kind != "multi_hop":  # one actor: no option states one predicate twice (the question's change rules it out)
        assert all(a != b for a, b in cells)


@pytest.mark.parametrize("build, kind", [(past_anchor_question, "past_anchor"), (multi_hop_question, "multi_hop")])
def test_distractors_false_of_the_scene(build, kind):
    """A scene where the pedestrian also stands in the ego's path and the ego also slows down at every entry: no
    distractor may be true of it, so the builder must pick other alternatives."""
    extra = {(i, sub, p) for i in range(len(PED)) for sub, p in (("p1", "stands in the ego's path"), (EGO, "slows down"))}
    scene = FakeScene(PED, extra)
    oracle = SceneOracle(scene, PED)
    ages = entry_ages(len(PED))
    for seed in range(5):
        q0 = kind == "past_anchor"
        fis = (lambda o, qq: oracle.holds(kind, qq, o, ages) is False) if q0 else \
              (lambda o: oracle.holds(kind, "", o, ages) is False)
        q = build(PED, ages, np.random.default_rng(seed), fis)
        in_scene = [oracle.holds(kind, q.question, o, ages) for o in q.options]
        assert [i for i, h in enumerate(in_scene) if h] == list(q.correct)
        assert_grid(parts(kind, q))


def test_no_grid_raises_few_distractors():
    """A light that turns from red to green is the only change: the light has three colours, too few for a grid
    whose cells never state one colour twice."""
    mem = memory(*(["ego keeps its speed; traffic light is red"] * 3 + ["ego keeps its speed; traffic light is green"] * 3))
    with pytest.raises(NoQuestion) as e:
        past_anchor_question(mem, entry_ages(len(mem)), np.random.default_rng(0))
    assert e.value.reason == "few_distractors"


@pytest.mark.parametrize("which", ["easy", "hard"])
def test_options_only_rule_near_chance_on_generated_questions(which):
    """The centre rule (reads no memory) on 300 generated questions: the near-miss distractors gave it 92% (hard) and
    55% (easy); with the grid it must stay far below (chance 1/6; the test fails above 0.35)."""
    rng = np.random.default_rng([29, 4])
    qs = [ep.questions[k] for ep, k in (draw_general(rng, (8, 30), which) for _ in range(300))]
    acc = options_only_accuracy([MCQ(q.question, q.options, q.correct) for q in qs])
    assert acc < 0.35


@pytest.mark.parametrize("which, most", [("easy", 0.42), ("hard", 0.30)])
def test_option_text_prior_near_chance_on_generated_questions(which, most):
    """A word-bigram prior over option texts (OptionPrior, reads no memory) fitted on 600 generated questions and
    answering 400 fresh ones: with alternatives drawn uniformly from the class's predicates (many implausible for the
    name) it answered 54% of easy and about half of hard ones; with alternatives weighted like the correct values
    (admemo.curation.graph.plausible) it must stay far below (chance 1/6; the easy questions keep some prior, see the
    module docstring)."""
    fit, test = np.random.default_rng([29, 5]), np.random.default_rng([29, 6])
    mcq = lambda q: MCQ(q.question, q.options, q.correct)  # noqa: E731
    prior = OptionPrior([mcq(ep.questions[k]) for ep, k in (draw_general(fit, (8, 30), which) for _ in range(600))])
    acc = prior.accuracy([mcq(ep.questions[k]) for ep, k in (draw_general(test, (8, 30), which) for _ in range(400))])
    assert acc < most
