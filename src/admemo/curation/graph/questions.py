"""Questions of the general driving dataset (App. D.2 "VQA curation") from the reference memory.

Kinds (``schemas.QUESTION_KINDS``; type in ``schemas.QUESTION_TYPE``):

- ``object`` (easy, training): "What does the <name> do during the clip?"; options ``<name> <predicate>``,
  every option that some entry states (or a static fact carries) is correct, so one or more are;
- ``past_anchor`` (hard, testing): "What links the scene 5.6 seconds ago with the situation 2.0 seconds
  ago?"; options ``<X> <P>; later, <Y> <Q>``; the anchored fact no longer holds at the last entry (the
  final-frame-only counterfactual) and the later one did not hold at the anchor;
- ``multi_hop`` (hard, testing): "Which sequence best describes the ego's response during the clip?";
  options ``ego <P1> while <X> <Q1>, then ego <P2> while <X> <Q2>`` (an ego response change plus an
  actor's state at two times, no timestamps).

Six options; distractors are near misses (another predicate of the same class, the other side, swapped
order, another actor) kept only when the reader says they are false. :func:`option_holds` is the one
definition of the right answer (:func:`verify` applies it to every option). Ages are the stamps the VQA
prompt puts on the entries (the newest is 0.4 s; :func:`admemo.curation.memory.entry_age_s`).
Departs from the paper: questions are written from the memory by templates, not by a VLM from the video,
so every question is answerable from the memory by construction and checked by the reader.
"""

from __future__ import annotations

import re

import numpy as np

from admemo.curation.graph import schemas as s
from admemo.curation.graph.grammar import EGO, PREDICATES, class_of, mirror, parse_entry, read_states
from admemo.curation.memory import entry_age_s, format_age
from admemo.schema.clip import MCQ

OBJECT_Q = "What does the {name} do during the clip?"
PAST_Q = "What links the scene {a} with the situation {b}?"
MULTI_Q = "Which sequence best describes the ego's response during the clip?"
_AGO = re.compile(r"(\d+(?:\.\d)?) seconds ago")
_MULTI = re.compile(r"^ego (.+) while (.+), then ego (.+) while (.+)$")
LATER = "; later, "


def ago(age_s: float) -> str:
    return f"{age_s:.1f} seconds ago"


def entry_ages(n: int, dt_s: float = 0.4) -> tuple[float, ...]:
    """Ages (s) of n entries oldest first, as the VQA prompt after the last keyframe stamps them."""
    return tuple(round(entry_age_s(n - i, dt_s), 6) for i in range(n))


def _names(memory) -> list[str]:
    """Names in memory order (a list, not a set: option order must not depend on string hashing)."""
    return list(dict.fromkeys(st.name for e in memory for st in e.statements))


def option_holds(kind: str, question: str, option: str, memory, ages_s) -> bool:
    """Is ``option`` true given ``memory`` (MemoryEntry, oldest first, ages ``ages_s``)? False when it does
    not parse."""
    names = _names(memory)
    states = read_states([e.text for e in memory], names)
    one = lambda txt: next(iter(parse_entry(txt, names).items()), None)  # noqa: E731
    if kind == "object":
        st = one(option)
        return st is not None and any(x.get(st[0]) == st[1] for x in states)
    if kind == "past_anchor":
        times = [float(t) for t in _AGO.findall(question)]
        idx = [next((i for i, a in enumerate(ages_s) if abs(a - t) < 1e-6), None) for t in times]
        parts = option.split(LATER)
        if len(idx) != 2 or None in idx or len(parts) != 2:
            return False
        st = [one(p) for p in parts]
        return None not in st and all(states[i].get(n) == p for i, (n, p) in zip(idx, st))
    if kind == "multi_hop":
        m = _MULTI.match(option)
        if not m:
            return False
        p1, x1, p2, x2 = m.groups()
        a, b = one(x1), one(x2)
        if a is None or b is None:
            return False
        hit = [(x.get(EGO) == p1 and x.get(a[0]) == a[1], x.get(EGO) == p2 and x.get(b[0]) == b[1]) for x in states]
        return any(h1 and any(h[1] for h in hit[i + 1:]) for i, (h1, _) in enumerate(hit))
    raise ValueError(f"unknown question kind {kind!r}; one of {s.QUESTION_KINDS}")


def verify(inp: s.VerifyInput) -> s.Verification:
    """Which options of the draft hold from the memory alone; supported when some but not all do."""
    d = inp.draft
    holds = tuple(option_holds(d.kind, d.question, o, inp.memory, inp.ages_s) for o in d.options)
    ok = any(holds) and not all(holds) and len(d.options) == s.N_OPTIONS
    return s.Verification(holds, ok, f"{sum(holds)} of {len(holds)} options hold")


def _cite(memory, names, i: int, name: str, pred: str, ages_s) -> str:
    """``"[-10.4s] traffic light is red"``: the entry at or before ``i`` that states the fact (a static fact
    holds from the entry that stated it)."""
    j = next(k for k in range(i, -1, -1) if parse_entry(memory[k].text, names).get(name) == pred)
    return f"{format_age(ages_s[j])} {name} {pred}"


def _finish(kind, question, correct: list[str], distractors: list[str], why: str, rng) -> s.QuestionDraft:
    opts = correct + distractors
    order = [int(i) for i in rng.permutation(len(opts))]
    options = tuple(opts[i] for i in order)
    right = tuple(sorted(order.index(i) for i in range(len(correct))))
    return s.QuestionDraft(kind, question, options, right, f"{why} Thus, the answer is {MCQ.letter(right[0])}.")


def _pick(pools: list[list[str]], n: int, rng, exclude: set[str]) -> list[str] | None:
    """n distinct options, round-robin over shuffled pools of near misses; None when too few."""
    pools = [[p[i] for i in rng.permutation(len(p))] for p in pools]
    out: list[str] = []
    while len(out) < n and any(pools):
        for p in pools:
            while p:
                o = p.pop(0)
                if o not in exclude and o not in out:
                    out.append(o)
                    break
            if len(out) == n:
                break
    return out if len(out) == n else None


def object_question(memory, ages_s, rng) -> s.QuestionDraft | None:
    """Easy question about the object stated most often (ties: first seen); the ego when no object fits."""
    names = _names(memory)
    states = read_states([e.text for e in memory], names)
    seen = [n for e in memory for n in (st.name for st in e.statements)]
    objs = sorted({n for n in seen if n != EGO}, key=lambda n: (-seen.count(n), seen.index(n)))
    for name in objs + [EGO]:
        held = list(dict.fromkeys(x[name] for x in states if name in x))
        others = [p for p in PREDICATES[class_of(name)] if p not in held]
        n_c = min(len(held), 2)
        if n_c == 0 or len(others) + n_c < s.N_OPTIONS:
            continue
        correct = [f"{name} {p}" for p in held[:n_c]]
        wrong = _pick([[f"{name} {p}" for p in others]], s.N_OPTIONS - n_c, rng, set())
        first = [next(i for i, x in enumerate(states) if x.get(name) == p) for p in held[:n_c]]
        why = "; ".join(f"{format_age(ages_s[i])} {name} {p}" for i, p in zip(first, held[:n_c])) + "."
        return _finish("object", OBJECT_Q.format(name=name), correct, wrong, why, rng)
    return None


def _alts(name: str, pred: str) -> list[str]:
    return [p for p in PREDICATES[class_of(name)] if p != pred]


def past_anchor_question(memory, ages_s, rng, max_tries: int = 40) -> s.QuestionDraft | None:
    names = _names(memory)
    texts = [e.text for e in memory]
    st = read_states(texts, names)
    n = len(st)
    cands = []
    for a in range(n - 1):
        for b in range(a + 3, n):
            for x, p in st[a].items():
                if st[-1].get(x) == p or st[b].get(x) == p:
                    continue
                for y, q in st[b].items():
                    if st[a].get(y) != q:
                        cands.append(((x == EGO) + (y == EGO) + (x != y), a, b, x, p, y, q))
    if not cands:
        return None
    best = min(c[0] for c in cands)
    cands = [c for c in cands if c[0] == best]
    for ci in rng.permutation(len(cands))[:max_tries]:
        _, a, b, x, p, y, q = cands[int(ci)]
        question = PAST_Q.format(a=ago(ages_s[a]), b=ago(ages_s[b]))
        opt = lambda x_, p_, y_, q_: f"{x_} {p_}{LATER}{y_} {q_}"  # noqa: E731
        right = opt(x, p, y, q)
        same = [m for m in names if m not in (x, y) and class_of(m) == class_of(x)]
        pools = [[opt(x, p2, y, q) for p2 in _alts(x, p)], [opt(x, p, y, q2) for q2 in _alts(y, q)],
                 [opt(y, q, x, p), mirror(right)] + [opt(m, p, y, q) for m in same]]
        pools = [[o for o in pool if not option_holds("past_anchor", question, o, memory, ages_s)] for pool in pools]
        wrong = _pick(pools, s.N_OPTIONS - 1, rng, {right})
        if wrong is not None:
            why = f"{_cite(memory, names, a, x, p, ages_s)}; {_cite(memory, names, b, y, q, ages_s)}."
            return _finish("past_anchor", question, [right], wrong, why, rng)
    return None


def multi_hop_question(memory, ages_s, rng, max_tries: int = 40) -> s.QuestionDraft | None:
    names = _names(memory)
    st = read_states([e.text for e in memory], names)
    n = len(st)
    cands = []
    for i in range(n - 1):
        for j in range(i + 2, n):
            p1, p2 = st[i].get(EGO), st[j].get(EGO)
            if p1 is None or p2 is None or p1 == p2:
                continue
            for x in sorted(set(st[i]) & set(st[j]) - {EGO}):
                q1, q2 = st[i][x], st[j][x]
                if st[-1].get(EGO) == p1 and st[-1].get(x) == q1:
                    continue
                cands.append((q1 == q2, i, j, x, p1, q1, p2, q2))
    if not cands:
        return None
    best = min(c[0] for c in cands)
    cands = [c for c in cands if c[0] == best]
    for ci in rng.permutation(len(cands))[:max_tries]:
        _, i, j, x, p1, q1, p2, q2 = cands[int(ci)]
        opt = lambda a, b, c, d, x_=x: f"ego {a} while {x_} {b}, then ego {c} while {x_} {d}"  # noqa: E731
        right = opt(p1, q1, p2, q2)
        same = [m for m in names if m not in (x, EGO) and class_of(m) == class_of(x)]
        pools = [[opt(p2, q1, p1, q2), opt(p1, q2, p2, q1), opt(p2, q2, p1, q1)],
                 [opt(p1, q1, e, q2) for e in _alts(EGO, p2)] + [opt(e, q1, p2, q2) for e in _alts(EGO, p1)],
                 [opt(p1, q1, p2, o) for o in _alts(x, q2)] + [mirror(right)] + [opt(p1, q1, p2, q2, m) for m in same]]
        pools = [[o for o in pool if not option_holds("multi_hop", MULTI_Q, o, memory, ages_s)] for pool in pools]
        wrong = _pick(pools, s.N_OPTIONS - 1, rng, {right})
        if wrong is not None:
            why = "; ".join(_cite(memory, names, k, n_, p_, ages_s) for k, n_, p_ in
                            ((i, EGO, p1), (i, x, q1), (j, EGO, p2), (j, x, q2))) + "."
            return _finish("multi_hop", MULTI_Q, [right], wrong, why, rng)
    return None


BUILDERS = {"object": object_question, "past_anchor": past_anchor_question, "multi_hop": multi_hop_question}


def write(inp: s.QuestionInput, seed: int = 0) -> s.QuestionDraft:
    """The rule question of ``inp.kind``; an empty draft (no options) when the memory supports none."""
    import zlib

    rng = np.random.default_rng([seed, zlib.crc32(f"{inp.clip_id}/{inp.kind}".encode())])
    d = BUILDERS[inp.kind](inp.memory, inp.ages_s, rng)
    return d if d is not None else s.QuestionDraft(inp.kind, "", (), (), "the memory supports no such question")


def to_mcq(d: s.QuestionDraft) -> MCQ:
    return MCQ(d.question, tuple(d.options), tuple(d.correct), d.rationale)
