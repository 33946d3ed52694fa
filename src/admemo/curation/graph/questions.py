"""Questions of the general driving dataset (App. D.2 "VQA curation") from the reference memory.

Kinds (``schemas.QUESTION_KINDS``; type in ``schemas.QUESTION_TYPE``):

- ``object`` (easy, training): "What does the <name> do during the clip?"; options ``<name> <P>, then <Q>``
  for an object whose stated fact changes (correct: a change the memory shows), ``<name> <P>`` for one whose
  fact never does (distractors: other predicates of its class);
- ``past_anchor`` (hard, testing): "What links the scene 5.6 seconds ago with the situation 2.0 seconds
  ago?"; options ``<X> <P>; later, <Y> <Q>``; the anchored fact no longer holds at the last entry (the
  final-frame-only counterfactual) and the later one did not hold at the anchor;
- ``multi_hop`` (hard, testing): "Which sequence best describes the ego's response during the clip?";
  options ``ego <P1> while <X> <Q1>, then ego <P2> while <X> <Q2>`` (an ego response change plus an
  actor's state at two times, no timestamps).

Six options, exactly one correct (App. E: "exactly six mutually exclusive options A-F"). The options of a two-part
question (a sequence, two facts, the ego's and an actor's sequences) are a **2 x 3 grid** over its two parts
(:func:`_grid`): ``{P, P'} x {Q, Q', Q''}``, the correct option one cell, so every part value is shared by the same
number of options (3 for the axis of 2 values, 2 for the axis of 3) and no option is the centre of the six. Why:
distractors built as near misses of the correct option (one part changed) made it the option most like the
others, and a rule that reads no memory (:func:`admemo.eval.general.reading.options_only_option`) answered 92% of
generated and 96% of curated hard questions (docs/experiments/2026-12-22-general-capabilities.md, E3d; with the
grid: E4). Every distractor is kept only when it is false of the memory and, given the clip's tracks (``write(...,
scene=)``; :class:`SceneOracle`), false of the scene: "during the clip" means at some entry's keyframe, a name means
the object memory gives it. A question with no grid of false distractors raises ``NoQuestion("few_distractors")``.

**Plausible alternatives.** The grid alone left a second tell: its alternative predicates were drawn uniformly from
the class's vocabulary, many of them never said of the name or in that place (``car ahead cuts in``, ``pedestrian on
the left stands in the ego's path``, a last part ``... waits at the roadside``), so a word-bigram prior over option
texts fitted on many questions (:class:`admemo.eval.general.reading.OptionPrior`) answered about half of the
generated questions without memory (E4). So an alternative part value is drawn like a correct one: predicates the
memory states of the same name at other times first, then the rest, each group in a random order weighted by
:data:`admemo.curation.graph.plausible.CORRECT` (:func:`_weight`: a weight per kind and slot, e.g.
``past_anchor/later`` or ``multi_hop/actor_first``, per name without its ordinal, and per predicate, fitted on the
generator's own questions so that a predicate is about as frequent among a name's distractor parts as among its
correct parts; a name the table lacks takes its class's weights). A predicate that is never the correct value of the
name in that slot is drawn only when the clip's memory states it of the name (last), and a sequence alternative's weight is the product of its two predicates'. With
few plausible values for a name a grid may not exist: the builders fall back to the next candidate, as before, and
when no candidate has a grid, try all candidates again with every predicate of the class allowed, weight 0 last
(:func:`_two_pass`), so that every question the whole vocabulary supports still exists.
What is left (E5): where a name has 3-4 plausible values the grid is nearly forced, and which of them tends to be
correct is the generator's, so the prior still finds the answer somewhat above chance on the easy questions.
A kind the memory cannot support raises :class:`NoQuestion` with a reason of :data:`SKIP_REASONS`.
:func:`option_holds` is the one definition of the right answer from the memory (:func:`verify` applies it to
every option; :func:`parse_option` / :func:`claim_holds` are shared with the scene check). Ages are the
stamps the VQA prompt puts on the entries (the newest is 0.4 s; :func:`admemo.curation.memory.entry_age_s`).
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
THEN = ", then "


def ago(age_s: float) -> str:
    return f"{age_s:.1f} seconds ago"


def entry_ages(n: int, dt_s: float = 0.4) -> tuple[float, ...]:
    """Ages (s) of n entries oldest first, as the VQA prompt after the last keyframe stamps them."""
    return tuple(round(entry_age_s(n - i, dt_s), 6) for i in range(n))


def _names(memory) -> list[str]:
    """Names in memory order (a list, not a set: option order must not depend on string hashing)."""
    return list(dict.fromkeys(st.name for e in memory for st in e.statements))


class NoQuestion(Exception):
    """The memory supports no question of a kind; ``reason`` is one of :data:`SKIP_REASONS` (counted per kind in
    ``meta["questions_missing"]`` and by ``admemo data stats``)."""

    def __init__(self, reason: str, detail: str = ""):
        if reason not in SKIP_REASONS:
            raise ValueError(f"unknown question skip reason {reason!r}; one of {SKIP_REASONS}")
        self.reason, self.detail = reason, detail
        super().__init__(f"{reason}: {detail}" if detail else reason)


SKIP_REASONS = ("no_change", "no_ego_change", "few_distractors")
"""Why a kind has no question: ``no_change`` (no fact that changes between two entries, past_anchor),
``no_ego_change`` (the ego's motion never changes while an actor is stated at both times, multi_hop),
``few_distractors`` (no 2 x 3 grid of options, or for a one-fact object five options, false of the memory and of the
scene)."""


def parse_option(kind: str, question: str, option: str, names, ages_s):
    """The claim of an option, or None when it does not parse in the grammar (free text):

    - object: ``("any", ((name, pred),))``: true when it holds at some entry; ``<name> <P>, then <Q>``:
      ``("then", ((name, P),), ((name, Q),))``;
    - past_anchor: ``("at", ((i, name, pred), (j, name2, pred2)))``: true when each holds at its entry;
    - multi_hop: ``("then", ((ego, p1), (x, q1)), ((ego, p2), (x, q2)))``: true when the first pair holds at one
      entry and the second at a later one."""
    one = lambda txt: next(iter(parse_entry(txt, names).items()), None)  # noqa: E731
    if kind == "object":
        first, _, then = " ".join(option.split()).partition(THEN)
        st = one(first)
        if st is None or f"{st[0]} {st[1]}" != first:
            return None
        if not then:
            return ("any", (st,))
        if then not in PREDICATES[class_of(st[0])]:
            return None
        return ("then", (st,), ((st[0], then),))
    if kind == "past_anchor":
        times = [float(x) for x in _AGO.findall(question)]
        idx = [next((i for i, a in enumerate(ages_s) if abs(a - x) < 1e-6), None) for x in times]
        parts = option.split(LATER)
        if len(idx) != 2 or None in idx or len(parts) != 2:
            return None
        st = [one(p) for p in parts]
        return None if None in st else ("at", tuple((i, n, p) for i, (n, p) in zip(idx, st)))
    if kind == "multi_hop":
        m = _MULTI.match(option)
        if not m:
            return None
        p1, x1, p2, x2 = m.groups()
        a, b = one(x1), one(x2)
        if a is None or b is None:
            return None
        return ("then", ((EGO, p1), a), ((EGO, p2), b))
    raise ValueError(f"unknown question kind {kind!r}; one of {s.QUESTION_KINDS}")


def claim_holds(claim, fact, n: int) -> bool:
    """Is a :func:`parse_option` claim true, given ``fact(i, name, pred) -> bool`` over entries 0..n-1?"""
    how, *parts = claim
    if how == "any":
        (name, pred), = parts[0]
        return any(fact(i, name, pred) for i in range(n))
    if how == "at":
        return all(fact(i, name, pred) for i, name, pred in parts[0])
    first, second = parts
    hit = [(all(fact(i, nm, p) for nm, p in first), all(fact(i, nm, p) for nm, p in second)) for i in range(n)]
    return any(h1 and any(h[1] for h in hit[i + 1:]) for i, (h1, _) in enumerate(hit))


def option_holds(kind: str, question: str, option: str, memory, ages_s) -> bool:
    """Is ``option`` true given ``memory`` (MemoryEntry, oldest first, ages ``ages_s``)? False when it does
    not parse."""
    names = _names(memory)
    claim = parse_option(kind, question, option, names, ages_s)
    if claim is None:
        return False
    states = read_states([e.text for e in memory], names)
    return claim_holds(claim, lambda i, name, pred: states[i].get(name) == pred, len(states))


class SceneOracle:
    """Truth of options in the scene (the tracks, :class:`~admemo.curation.graph.truth.SceneFacts`) rather than in
    the memory: a name means the object the memory gives that name; a name the memory never uses (the other
    side of a memory name, as mirrored distractors have) means nothing, so its statements are false. ``holds``
    is None for an option that does not parse in the grammar (free text)."""

    def __init__(self, scene, memory):
        self.scene, self.memory = scene, tuple(memory)
        self.subject = {st.name: st.subject for e in self.memory for st in e.statements}
        self.subject[EGO] = EGO
        names = _names(self.memory)
        self.names = names + [m for m in dict.fromkeys(mirror(n) for n in names) if m not in names]  # mirrored distractors

    def fact(self, i: int, name: str, pred: str) -> bool:
        subj = self.subject.get(name)
        return subj is not None and bool(self.scene.statement(self.memory[i].index, subj, pred))

    def holds(self, kind: str, question: str, option: str, ages_s) -> bool | None:
        claim = parse_option(kind, question, option, self.names, ages_s)
        return None if claim is None else claim_holds(claim, self.fact, len(self.memory))


def verify(inp: s.VerifyInput) -> s.Verification:
    """Which options of the draft hold from the memory alone; supported when exactly one of six does."""
    d = inp.draft
    holds = tuple(option_holds(d.kind, d.question, o, inp.memory, inp.ages_s) for o in d.options)
    ok = sum(holds) == 1 and len(d.options) == s.N_OPTIONS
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


def _false_check(kind, question, memory, ages_s, false_in_scene):
    """option -> bool: false of the memory and (when ``false_in_scene`` is given) of the scene."""
    def false(option: str) -> bool:
        if option_holds(kind, question, option, memory, ages_s):
            return False
        return false_in_scene is None or false_in_scene(option)
    return false


_ORDINALS = frozenset({"first", "second", "third", "fourth"})


def _weight(slot: str | None, name: str, pred: str) -> float:
    """The weight of ``pred`` as an alternative value of ``name`` in ``slot`` (``"<kind>/<slot>"``;
    :data:`admemo.curation.graph.plausible.CORRECT`, the name without its ordinal, "first car ahead" -> "car ahead"):
    a name the table lacks takes the sum of its class's rows; a class it lacks (or ``slot`` None), 1 for every
    predicate. 0: never the correct value there (drawn only when the memory states it, :func:`_alts`)."""
    from admemo.curation.graph.plausible import CORRECT

    if slot is None:
        return 1.0
    table = CORRECT.get(slot, {})
    key = " ".join(w for w in name.split(" ") if w not in _ORDINALS)
    if key in table:
        return float(table[key].get(pred, 0))
    cls = class_of(name)
    same = [v for k, v in table.items() if k != EGO and class_of(k) == cls] if cls != EGO else []
    if not same:
        return 1.0
    return float(sum(v.get(pred, 0) for v in same))


def _weighted_order(items: list, weights: list[float], rng) -> list:
    """``items`` in a random order drawn without replacement with probability proportional to ``weights``
    (Efraimidis-Spirakis keys); zero-weight items last, in random order."""
    if not items:
        return []
    u = rng.random(len(items))
    w = np.asarray(weights, float)
    key = np.where(w > 0, -np.log(np.maximum(u, 1e-300)) / np.maximum(w, 1e-300), np.inf)
    return [items[i] for i in np.lexsort((u, key))]


def _alts(name: str, pred: str, rng, seen=(), slot: str | None = None, strict: bool = True) -> list[str]:
    """The other predicates of ``name``'s class, those in ``seen`` (what the memory states of the name at some entry)
    first; each group in a random order weighted by the predicate's weight as a value of the name in ``slot``
    (:func:`_weight`); a predicate of weight 0 (never the correct value there) only when the memory states it, last:
    a distractor part is then a fact of the clip at another time where one exists, else a value as plausible for the
    name and slot as the correct one. Not ``strict`` (the builders' second pass): then the other weight-0 predicates
    too, last, in random order."""
    w = {p: _weight(slot, name, p) for p in PREDICATES[class_of(name)] if p != pred}
    first = [p for p in dict.fromkeys(seen) if w.get(p, 0) > 0]
    other = [p for p, x in w.items() if x > 0 and p not in first]
    odd = [p for p in dict.fromkeys(seen) if w.get(p) == 0]  # stated by this clip's memory, never correct there
    return (_weighted_order(first, [w[p] for p in first], rng) + _weighted_order(other, [w[p] for p in other], rng)
            + [odd[i] for i in rng.permutation(len(odd))] + ([] if strict else _weighted_order(
                [p for p, x in w.items() if x == 0 and p not in odd], [0.0] * sum(x == 0 and p not in odd
                                                                          for p, x in w.items()), rng)))


def _seen(states, name: str) -> list[str]:
    """What the memory states of ``name``, in order of first statement."""
    return list(dict.fromkeys(x[name] for x in states if name in x))


def _grid(row, col, rows, cols, cell, ok, apart=lambda u, v: u != v, max_alts: int = 24) -> list[str] | None:
    """Five distractors completing a 2 x 3 grid ``{row, r'} x {col, c', c''}`` of options ``cell(r, c)``, or None.

    ``row`` / ``col`` are the correct option's two components, ``rows`` / ``cols`` candidate alternatives in order of
    preference, ``ok(r, c)`` whether cell (r, c) may be a distractor (false of the memory and the scene, well
    formed), ``apart(c', c'')`` whether two column alternatives may stand together; at most ``max_alts``
    alternatives per axis are tried (``ok`` reads the memory). In the grid each row value is shared by 3 options and
    each column value by 2, the correct option's as any other's, so the option set has no centre that gives the answer
    away (docs/experiments/2026-12-22-general-capabilities.md, E3d: near-miss
    distractors of one option let a rule that reads no memory answer 92-96% of hard questions)."""
    seen: dict = {}
    ok = lambda r, c, f=ok: seen[(r, c)] if (r, c) in seen else seen.setdefault((r, c), f(r, c))  # noqa: E731
    rows, cols = rows[:max_alts], cols[:max_alts]
    c_ok = [c for c in cols if ok(row, c)]
    for r in (r for r in rows if ok(r, col)):
        both = [c for c in c_ok if ok(r, c)]
        pair = next(((u, v) for k, u in enumerate(both) for v in both[k + 1:] if apart(u, v)), None)
        if pair is not None:
            out = [cell(row, pair[0]), cell(row, pair[1]), cell(r, col), cell(r, pair[0]), cell(r, pair[1])]
            if len(set(out) | {cell(row, col)}) == s.N_OPTIONS:
                return out
    return None


def _grid_either(a, b, two_a, three_a, two_b, three_b, cell, ok, apart=lambda u, v: u != v) -> list[str] | None:
    """:func:`_grid` with ``a`` on the axis of 2 values and ``b`` on the axis of 3 (alternatives ``two_a`` / ``three_b``),
    else the other way round (``two_b`` / ``three_a``); ``cell(a', b')`` and ``ok(a', b')`` take a's component first."""
    return (_grid(a, b, two_a, three_b, cell, ok, apart)
            or _grid(b, a, two_b, three_a, lambda u, v: cell(v, u), lambda u, v: ok(v, u), apart))


def object_question(memory, ages_s, rng, false_in_scene=None, strict: bool = True) -> s.QuestionDraft:
    """Easy question about the object stated most often (ties: first seen; the ego when no object fits).

    An object whose stated fact changes gets sequence options ``<name> <P>, then <Q>`` (correct: a change the
    memory shows, P at one entry and Q at a later one); the six are the grid ``{P, P'} x {Q, Q', Q''}`` (:func:`_grid`;
    P != Q in every cell). One whose fact never changes gets ``<name> <P>`` (correct: the fact; distractors: other
    predicates of its class). Distractors are false of the memory and (``false_in_scene(option) -> bool``, when
    given) of the scene; the correct option is true of both."""
    names = _names(memory)
    states = read_states([e.text for e in memory], names)
    seen = [n for e in memory for n in (st.name for st in e.statements)]
    objs = sorted({n for n in seen if n != EGO}, key=lambda n: (-seen.count(n), seen.index(n)))
    false = _false_check("object", OBJECT_Q, memory, ages_s, false_in_scene)
    true = lambda o: false_in_scene is None or not false_in_scene(o)  # noqa: E731
    for name in objs + [EGO]:
        seq = [x[name] for x in states if name in x]
        seq = [p for k, p in enumerate(seq) if k == 0 or p != seq[k - 1]]  # its stated facts, changes only
        if len(seq) >= 2:
            made = _object_sequence(memory, names, states, name, seq, ages_s, rng, false, true, strict)
            if made is not None:
                return made
        elif seq and true(f"{name} {seq[0]}"):
            others = [f"{name} {r}" for r in _alts(name, seq[0], rng, (), "object/one", strict) if false(f"{name} {r}")]
            if len(others) >= s.N_OPTIONS - 1:
                first = next(i for i, x in enumerate(states) if x.get(name) == seq[0])
                why = f"{_cite(memory, names, first, name, seq[0], ages_s)}."
                return _finish("object", OBJECT_Q.format(name=name), [f"{name} {seq[0]}"],
                               others[:s.N_OPTIONS - 1], why, rng)
    raise NoQuestion("few_distractors", f"no object with a stated fact and {s.N_OPTIONS - 1} false options "
                                        f"(a 2 x 3 grid for a sequence)")


def _object_sequence(memory, names, states, name, seq, ages_s, rng, false, true, strict=True) -> s.QuestionDraft | None:
    """The sequence question ``<name> <P>, then <Q>`` on one of the object's changes, or None when no change fits a
    grid of false distractors."""
    opt = lambda p, q: f"{name} {p}{THEN}{q}"  # noqa: E731
    ok = lambda p, q: p != q and false(opt(p, q))  # noqa: E731
    changes = list(dict.fromkeys(zip(seq[:-1], seq[1:])))
    for k in rng.permutation(len(changes)):
        p, q = changes[int(k)]
        if not true(opt(p, q)):
            continue
        alt_p, alt_q = _alts(name, p, rng, seq, "object/first", strict), _alts(name, q, rng, seq, "object/then", strict)
        wrong = _grid_either(p, q, alt_p, alt_p, alt_q, alt_q, opt, ok)
        if wrong is not None:
            i = next(i for i, x in enumerate(states) if x.get(name) == p)
            j = next(j for j in range(i + 1, len(states)) if states[j].get(name) == q)
            why = f"{_cite(memory, names, i, name, p, ages_s)}; {_cite(memory, names, j, name, q, ages_s)}."
            return _finish("object", OBJECT_Q.format(name=name), [opt(p, q)], wrong, why, rng)
    return None


def _anchor_candidates(st) -> list[tuple]:
    """(score, a, b, x, p, y, q): x states p at entry a but not at b nor at the last entry, y states q at b (a + 3 or
    later) but not at a; score 0 is one non-ego actor, each ego part or a second actor adds one."""
    n, out = len(st), []
    for a in range(n - 1):
        for b in range(a + 3, n):
            for x, p in st[a].items():
                if st[-1].get(x) == p or st[b].get(x) == p:
                    continue
                out += [((x == EGO) + (y == EGO) + (x != y), a, b, x, p, y, q)
                        for y, q in st[b].items() if st[a].get(y) != q]
    return out


def past_anchor_question(memory, ages_s, rng, false_in_scene=None, max_tries: int = 40, strict: bool = True) -> s.QuestionDraft:
    """Hard question "What links the scene <a> with the situation <b>?" on the anchored fact ``<X> <P>`` (at entry
    a, no longer at b nor at the last entry) and the later fact ``<Y> <Q>`` (at b, not at a): options
    ``<X> <P>; later, <Y> <Q>``, the grid ``{X P, X P'} x {Y Q, Y Q', Y Q''}`` (:func:`_grid`; every cell false but
    the correct one; for one actor, X = Y, no cell states one predicate twice, since the question's change makes
    such a cell false without memory). Candidates by score (one non-ego actor first), at most ``max_tries``."""
    names = _names(memory)
    st = read_states([e.text for e in memory], names)
    cands = _anchor_candidates(st)
    if not cands:
        raise NoQuestion("no_change", "no fact that holds at one entry, not at the last, and changes later")
    order = sorted(range(len(cands)), key=lambda k, r=rng.random(len(cands)): (cands[k][0], r[k]))
    opt = lambda r, c: f"{r[0]} {r[1]}{LATER}{c[0]} {c[1]}"  # noqa: E731
    for ci in order[:max_tries]:
        _, a, b, x, p, y, q = cands[ci]
        question = PAST_Q.format(a=ago(ages_s[a]), b=ago(ages_s[b]))
        if false_in_scene is not None and false_in_scene(opt((x, p), (y, q)), question):
            continue
        false = _false_check("past_anchor", question, memory, ages_s,
                             None if false_in_scene is None else lambda o, q_=question: false_in_scene(o, q_))
        ok = lambda r, c: (r[0] != c[0] or r[1] != c[1]) and false(opt(r, c))  # noqa: E731
        rows = [(x, p2) for p2 in _alts(x, p, rng, _seen(st, x), "past_anchor/anchor", strict)]
        cols = [(y, q2) for q2 in _alts(y, q, rng, _seen(st, y), "past_anchor/later", strict)]
        wrong = _grid_either((x, p), (y, q), rows, rows, cols, cols, opt, ok)
        if wrong is not None:
            why = f"{_cite(memory, names, a, x, p, ages_s)}; {_cite(memory, names, b, y, q, ages_s)}."
            return _finish("past_anchor", question, [opt((x, p), (y, q))], wrong, why, rng)
    raise NoQuestion("few_distractors", f"none of {min(len(cands), max_tries)} candidate facts fits a 2 x 3 grid "
                                        f"of false options")


def _sequences(first: str, second: str, alts: list[str], swap: bool, rng=None, name: str = "", slot: str | None = None,
               seen=(), strict: bool = True) -> list[tuple[str, str]]:
    """Alternatives to the sequence (first, second) that keep its shape (a change stays a change, a constant a
    constant) and share no predicate with it, so that no two sequences on an axis of 3 are near misses of each other
    (:func:`_grid`'s ``apart``: disjoint); on the axis of 2 (``swap``) the swapped order comes first, since
    {(P1, P2), (P2, P1)} is symmetric too. The others: those with more predicates in ``seen`` first, each group in a
    random order (``rng``) weighted by the product of the two predicates' weights as the correct values of ``name`` in
    ``<slot>_first`` and ``<slot>_then`` (:func:`_weight`); weight-0 pairs are dropped, or (not ``strict``) last."""
    rest = [o for o in alts if o not in (first, second)]
    out = [(o, o) for o in rest] if first == second else [(u, v) for u in rest for v in rest if u != v]
    if rng is not None:
        w = [_weight(slot and f"{slot}_first", name, u) * _weight(slot and f"{slot}_then", name, v) for u, v in out]
        zero = [o for o, x in zip(out, w) if x == 0]
        out, w = [o for o, x in zip(out, w) if x > 0], [x for x in w if x > 0]
        hits = [(u in seen) + (v in seen) for u, v in out]
        out = [x for h in (2, 1, 0) for x in _weighted_order([o for o, k in zip(out, hits) if k == h],
                                                              [o for o, k in zip(w, hits) if k == h], rng)]
        out += [] if strict else [zero[i] for i in rng.permutation(len(zero))]
    return out if first == second else ([(second, first)] if swap else []) + out


def _disjoint(u: tuple, v: tuple) -> bool:
    return not set(u) & set(v)


def _multi_candidates(st) -> list[tuple]:
    """(q1 == q2, i, j, x, p1, q1, p2, q2): the ego's motion changes from p1 at entry i to p2 at j (i + 2 or later)
    while actor x is stated at both, and (ego p1, x q1) do not both hold at the last entry."""
    n, out = len(st), []
    for i in range(n - 1):
        for j in range(i + 2, n):
            p1, p2 = st[i].get(EGO), st[j].get(EGO)
            if p1 is None or p2 is None or p1 == p2:
                continue
            out += [(st[i][x] == st[j][x], i, j, x, p1, st[i][x], p2, st[j][x])
                    for x in sorted(set(st[i]) & set(st[j]) - {EGO})
                    if not (st[-1].get(EGO) == p1 and st[-1].get(x) == st[i][x])]
    return out


def multi_hop_question(memory, ages_s, rng, false_in_scene=None, max_tries: int = 40, strict: bool = True) -> s.QuestionDraft:
    """Hard question "Which sequence best describes the ego's response during the clip?": options
    ``ego <P1> while <X> <Q1>, then ego <P2> while <X> <Q2>``, the grid of the ego's sequence {(P1, P2), E'} x the
    actor's sequence {(Q1, Q2), S', S''} (:func:`_grid`, :func:`_sequences`; every cell false but the correct one).
    Candidates with an actor that changes first, at most ``max_tries``."""
    names = _names(memory)
    st = read_states([e.text for e in memory], names)
    cands = _multi_candidates(st)
    if not cands:
        raise NoQuestion("no_ego_change", "the ego's motion never changes while an actor is stated at both times")
    order = sorted(range(len(cands)), key=lambda k, r=rng.random(len(cands)): (cands[k][0], r[k]))
    false = _false_check("multi_hop", MULTI_Q, memory, ages_s, false_in_scene)
    for ci in order[:max_tries]:
        _, i, j, x, p1, q1, p2, q2 = cands[ci]
        opt = lambda e, a, x_=x: f"ego {e[0]} while {x_} {a[0]}, then ego {e[1]} while {x_} {a[1]}"  # noqa: E731
        if false_in_scene is not None and false_in_scene(opt((p1, p2), (q1, q2))):
            continue
        ego_seen, x_seen = _seen(st, EGO), _seen(st, x)
        ego_alts, x_alts = _alts(EGO, p1, rng, ego_seen), _alts(x, q1, rng, x_seen)
        eg = dict(rng=rng, name=EGO, slot="multi_hop/ego", seen=ego_seen, strict=strict)
        xa = dict(rng=rng, name=x, slot="multi_hop/actor", seen=x_seen, strict=strict)
        wrong = _grid_either((p1, p2), (q1, q2), _sequences(p1, p2, ego_alts, True, **eg),
                             _sequences(p1, p2, ego_alts, False, **eg), _sequences(q1, q2, x_alts, True, **xa),
                             _sequences(q1, q2, x_alts, False, **xa), opt,
                             lambda e, a: false(opt(e, a)), _disjoint)
        if wrong is not None:
            why = "; ".join(_cite(memory, names, k, n_, p_, ages_s) for k, n_, p_ in
                            ((i, EGO, p1), (i, x, q1), (j, EGO, p2), (j, x, q2))) + "."
            return _finish("multi_hop", MULTI_Q, [opt((p1, p2), (q1, q2))], wrong, why, rng)
    raise NoQuestion("few_distractors", f"none of {min(len(cands), max_tries)} candidate pairs fits a 2 x 3 grid "
                                        f"of false options")


def _two_pass(build):
    """``build`` with plausible alternatives only (``strict``), else, when that finds no grid
    (``NoQuestion("few_distractors")``), once more with every predicate of the class allowed (weight 0 last), so that
    a question that the whole vocabulary supports still exists (a less plausible one)."""
    import functools

    @functools.wraps(build)
    def run(memory, ages_s, rng, false_in_scene=None, **kw):
        try:
            return build(memory, ages_s, rng, false_in_scene, **kw)
        except NoQuestion as e:
            if e.reason != "few_distractors" or kw.get("strict") is not None:
                raise
        return build(memory, ages_s, rng, false_in_scene, strict=False, **kw)
    return run


object_question, past_anchor_question, multi_hop_question = map(_two_pass, (object_question, past_anchor_question,
                                                                             multi_hop_question))
BUILDERS = {"object": object_question, "past_anchor": past_anchor_question, "multi_hop": multi_hop_question}


def write(inp: s.QuestionInput, seed: int = 0, scene=None) -> s.QuestionDraft:
    """The rule question of ``inp.kind``; raises :class:`NoQuestion` when the memory supports none. ``scene``
    (:class:`~admemo.curation.graph.truth.SceneFacts` of the clip, optional): distractors must be false of the
    scene as well, and the correct option true of it."""
    import zlib

    rng = np.random.default_rng([seed, zlib.crc32(f"{inp.clip_id}/{inp.kind}".encode())])
    false_in_scene = None
    if scene is not None:
        oracle = SceneOracle(scene, inp.memory)
        question = {"object": OBJECT_Q, "multi_hop": MULTI_Q}.get(inp.kind, "")
        false_in_scene = lambda o, q=question: oracle.holds(inp.kind, q, o, inp.ages_s) is False  # noqa: E731
    return BUILDERS[inp.kind](inp.memory, inp.ages_s, rng, false_in_scene)


def to_mcq(d: s.QuestionDraft) -> MCQ:
    return MCQ(d.question, tuple(d.options), tuple(d.correct), d.rationale)
