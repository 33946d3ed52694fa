"""Generated general-driving memory / question text for the text-only pretraining (``PretrainConfig.world =
"general"``; :mod:`admemo.training.pretrain`), written by the decision-graph curation's own code.

An episode is drawn as per-keyframe **drafts** (:class:`~admemo.curation.graph.schemas.MemoryDraft`: the ego's
observed motion and one statement per object in view, nouns from :func:`~admemo.curation.graph.grammar.noun_phrase`,
predicates from the class vocabularies of :mod:`~admemo.curation.graph.grammar`), then goes through the curation's
merge step (:func:`~admemo.curation.graph.merge.merge_drafts`: stable names, ordinals, static facts stated once)
and its question writers and verifier (:mod:`~admemo.curation.graph.questions`: ``object`` = easy,
``past_anchor`` / ``multi_hop`` = hard, six options, each option's truth from the memory alone). So the text has
exactly the grammar, names, ages and question templates of a curated clip, without a simulator or a frame.

What happens in an episode: the ego follows one of :data:`EGO_SCRIPTS` (a window of it, each predicate held for
1-6 keyframes); 1-4 objects follow scripts of their class (:data:`SCRIPTS`: a lead car that brakes and stops, a
car that cuts in, an oncoming car that turns across, a pedestrian who waits, enters and crosses, a light that
changes, a parked car, ...), each seen from a random keyframe to a random later one, a road user sometimes out of
view for a few keyframes in between (occlusion). Scripts are plausible, not simulated: the point is the reading
and copying skill (find the entries at two ages, match statements to an option; carry names and states over),
which does not depend on the physics.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import numpy as np

from admemo.curation.graph import questions as Q
from admemo.curation.graph import schemas as s
from admemo.curation.graph.grammar import EGO, STATIC_PREDICATES, noun_phrase
from admemo.curation.graph.merge import merge_drafts

EGO_SCRIPTS = (
    ("keeps its speed", "slows down", "stops", "is stopped", "starts moving", "speeds up", "keeps its speed"),
    ("keeps its speed", "slows down", "keeps its speed", "speeds up", "keeps its speed"),
    ("slows down", "stops", "is stopped", "starts moving", "turns left", "speeds up"),
    ("is stopped", "starts moving", "turns left", "keeps its speed"),
    ("keeps its speed", "slows down", "turns right", "speeds up"),
    ("keeps its speed", "changes lanes to the left", "keeps its speed"),
    ("keeps its speed", "changes lanes to the right", "keeps its speed"),
    ("speeds up", "keeps its speed", "slows down", "is stopped"),
)
"""The ego's observed motion over an episode (a window of one script)."""

# (category, relations, motion, predicate script)
SCRIPTS = (
    ("car", ("ahead",), "same direction", ("leads the ego", "brakes", "is stopped", "leads the ego")),
    ("truck", ("ahead",), "same direction", ("leads the ego", "brakes", "leads the ego")),
    ("car", ("ahead left", "left"), "same direction", ("drives alongside", "cuts in", "leads the ego")),
    ("car", ("behind left", "left"), "same direction", ("drives alongside", "has cleared the ego's path")),
    ("car", ("ahead", "ahead left"), "oncoming", ("comes toward the ego", "turns across the ego's path",
                                                  "has cleared the ego's path")),
    ("car", ("ahead left",), "oncoming", ("comes toward the ego",)),
    ("truck", ("ahead left",), "oncoming", ("comes toward the ego",)),
    ("car", ("ahead right", "ahead"), "stationary", ("is parked",)),
    ("truck", ("ahead right",), "stationary", ("is parked",)),
    ("car", ("ahead left", "left"), "crossing left to right", ("crosses from the left", "has cleared the ego's path")),
    ("car", ("ahead right", "right"), "crossing right to left", ("crosses from the right", "has cleared the ego's path")),
    ("car", ("ahead",), "same direction", ("is stopped", "leads the ego")),
    ("pedestrian", ("ahead right", "right"), "crossing right to left",
     ("waits at the roadside", "enters the road", "crosses from the right", "has cleared the ego's path")),
    ("pedestrian", ("ahead left", "left"), "crossing left to right",
     ("waits at the roadside", "enters the road", "crosses from the left", "has cleared the ego's path")),
    ("pedestrian", ("ahead",), "stationary", ("stands in the ego's path", "crosses from the right",
                                              "has cleared the ego's path")),
    ("pedestrian", ("ahead right", "ahead left"), "same direction", ("moves along the road",)),
    ("cyclist", ("ahead right", "right"), "crossing right to left", ("enters the road", "crosses from the right",
                                                                      "has cleared the ego's path")),
    ("cyclist", ("ahead left",), "crossing left to right", ("crosses from the left", "has cleared the ego's path")),
    ("cyclist", ("ahead right",), "same direction", ("moves along the road",)),
    ("traffic_light", ("ahead",), "stationary", ("is green", "is yellow", "is red")),
    ("traffic_light", ("ahead",), "stationary", ("is red", "is green")),
    ("traffic_light", ("ahead",), "stationary", ("is green",)),
    ("traffic_light", ("ahead",), "stationary", ("is red",)),
)
"""Objects' scripts: class, where it is first seen, its motion (for its noun: ``oncoming car``), predicates in order."""


@dataclass(frozen=True)
class GeneralEpisode:
    """One generated episode: merged memory (oldest first), its unmerged variant, and the verified questions."""

    memory: tuple[s.MemoryEntry, ...]
    unmerged: tuple[str, ...]
    questions: dict[str, s.QuestionDraft]

    @property
    def entries(self) -> list[str]:
        return [e.text for e in self.memory]


def _script_run(rng, script: tuple[str, ...], n: int, window: bool) -> list[str]:
    """``n`` keyframes of a script: a contiguous window of it (``window``) or all of it, each step held 1-6
    keyframes, the last held to the end."""
    if window and len(script) > 1:
        a = int(rng.integers(len(script)))
        b = int(rng.integers(a + 1, len(script) + 1))
        script = script[a:b]
    out: list[str] = []
    for p in script:
        out += [p] * int(rng.integers(1, 7))
        if len(out) >= n:
            break
    return (out + [out[-1]] * n)[:n]


def _object_track(rng, n: int) -> tuple[str, int, int, list[tuple[str, str]], list[bool]]:
    """(category, first keyframe, last + 1, (noun, predicate) per keyframe of its window, visible per keyframe)."""
    cat, rels, motion, script = SCRIPTS[int(rng.integers(len(SCRIPTS)))]
    a = int(rng.integers(0, max(1, n - 2)))
    b = int(rng.integers(a + 2, n + 1)) if rng.random() < 0.5 else n
    preds = _script_run(rng, script, b - a, window=rng.random() < 0.3)
    rel = rels[int(rng.integers(len(rels)))]
    nouns = [noun_phrase(cat, rel, motion)] * (b - a)
    if len(rels) > 1 and rng.random() < 0.3:  # a later keyframe names it by its new place (the merge keeps the first)
        j = int(rng.integers(1, b - a)) if b - a > 1 else 0
        other = rels[(rels.index(rel) + 1) % len(rels)]
        nouns[j:] = [noun_phrase(cat, other, motion)] * (b - a - j)
    seen = [True] * (b - a)
    if cat in ("pedestrian", "cyclist", "car") and b - a > 4 and rng.random() < 0.2:  # hidden for a while
        j = int(rng.integers(1, b - a - 2))
        for k in range(j, min(b - a - 1, j + int(rng.integers(1, 4)))):
            seen[k] = False
    return cat, a, b, list(zip(nouns, preds)), seen


def draw_drafts(rng, n: int, max_objects: int = 4) -> tuple[s.MemoryDraft, ...]:
    """Per-keyframe drafts of one episode of ``n`` keyframes (ego first, objects by id)."""
    ego = _script_run(rng, EGO_SCRIPTS[int(rng.integers(len(EGO_SCRIPTS)))], n, window=True)
    objs = [_object_track(rng, n) for _ in range(int(rng.integers(1, max_objects + 1)))]
    lights = [o for o in objs if o[0] == "traffic_light"]
    objs = [o for o in objs if o[0] != "traffic_light"] + lights[:1]  # one light controls the ego
    drafts = []
    for k in range(n):
        sts = [s.Statement(EGO, EGO, ego[k])]
        for j, (cat, a, b, track, seen) in enumerate(objs):
            if a <= k < b and seen[k - a]:
                noun, pred = track[k - a]
                sts.append(s.Statement(f"o{j}", noun, pred, pred in STATIC_PREDICATES))
        drafts.append(s.MemoryDraft(k, tuple(sts), ""))
    return tuple(drafts)


def general_episode(rng, n: int, kinds=s.QUESTION_KINDS, max_objects: int = 4) -> GeneralEpisode:
    """One episode of ``n`` keyframes with every question of ``kinds`` its memory supports (each verified by
    :func:`admemo.curation.graph.questions.verify`; may be none: a kind the memory cannot support, whose builder
    raises :class:`~admemo.curation.graph.questions.NoQuestion`, is left out)."""
    drafts = draw_drafts(rng, n, max_objects)
    mem = merge_drafts(drafts)
    ages = Q.entry_ages(n)
    out = {}
    for kind in kinds:
        try:
            d = Q.BUILDERS[kind](mem.merged, ages, rng)
        except Q.NoQuestion:  # the memory supports no question of this kind (the builders raise, never return None)
            continue
        v = Q.verify(s.VerifyInput("synthetic", mem.merged, ages, d))
        if v.supported and [i for i, h in enumerate(v.holds) if h] == sorted(d.correct):
            out[kind] = d
    return GeneralEpisode(mem.merged, tuple(e.text for e in mem.unmerged), out)


def draw_general(rng, keyframes: tuple[int, int], kind: str | None, max_objects: int = 4) -> tuple[GeneralEpisode, str | None]:
    """An episode with a verified question of ``kind`` (``"easy"`` / ``"hard"`` / a kind; drawn again until it has
    one), or any episode when ``kind`` is None. Returns (episode, the kind asked or None)."""
    kinds = {"easy": ("object",), "hard": ("past_anchor", "multi_hop")}.get(kind, (kind,) if kind else ())
    for _ in range(1000):
        n = int(rng.integers(keyframes[0], keyframes[1] + 1))
        ep = general_episode(rng, n, kinds or ("object",), max_objects)
        have = [k for k in kinds if k in ep.questions]
        if not kinds:
            return ep, None
        if have:
            return ep, have[int(rng.integers(len(have)))]
    raise RuntimeError(f"no episode with a {kind!r} question in 1000 draws (keyframes {keyframes})")


# -- samples of the text pretraining and of the SFT rehearsal ------------------------------------------------------
_NO_FRAMES = np.zeros((0, 1, 1, 3), np.uint8)


def vqa_sample(spec, ep: GeneralEpisode, kind: str):
    """(text-only VQA prompt, answer target) of the episode's ``kind`` question, as SFT builds them from a clip."""
    from admemo.agent.prompts import build_vqa, mcq_target
    from admemo.curation.graph.questions import to_mcq
    from admemo.models.base import PromptInput
    d = ep.questions[kind]
    prompt = build_vqa(spec, _NO_FRAMES, ep.entries, d.question, d.options)
    return PromptInput(prompt.text, None), mcq_target(to_mcq(d))


def memwrite_sample(spec, ep: GeneralEpisode, k: int):
    """(text-only memory-writing prompt at keyframe ``k``, its entry as target): the prompt of
    :func:`admemo.agent.prompts.build_memwrite` without a frame, memory = the entries before ``k``."""
    from admemo.agent.grammar import MEM_END, MEM_START
    from admemo.agent.prompts import build_memwrite
    from admemo.models.base import PromptInput
    if not 0 <= k < len(ep.memory):
        raise ValueError(f"keyframe {k} outside the episode's 0..{len(ep.memory) - 1}")
    return PromptInput(build_memwrite(spec, _NO_FRAMES, ep.entries[:k]).text, None), f"{MEM_START} {ep.entries[k]} {MEM_END}"


def general_batch(rng, spec, n: int, n_write: int, keyframes: tuple[int, int], hard: float) -> list[tuple]:
    """``n`` samples: the first ``n_write`` memory writing (a random keyframe of a fresh episode), the rest VQA, a
    share ``hard`` of them on hard questions, the others easy."""
    out = []
    for i in range(n):
        if i < n_write:
            ep, _ = draw_general(rng, keyframes, None)
            out.append(memwrite_sample(spec, ep, int(rng.integers(len(ep.memory)))))
        else:
            ep, kind = draw_general(rng, keyframes, "hard" if rng.random() < hard else "easy")
            out.append(vqa_sample(spec, ep, kind))
    return out


def corpus(spec, n_episodes: int, seed: int, keyframes: tuple[int, int]):
    """Texts of generated episodes for the tokenizer: VQA prompts and targets of every kind, memory blocks."""
    from admemo.agent.grammar import render_memory_block
    rng = np.random.default_rng([seed, 2])
    for _ in range(n_episodes):
        ep, _ = draw_general(rng, keyframes, None)
        n = len(ep.memory)
        for kind in ep.questions:
            p, t = vqa_sample(spec, ep, kind)
            yield p.text
            yield t
        for k in range(1, n + 1, 4):
            yield "Memory:\n" + render_memory_block(ep.entries[:k], window=spec.window)
            yield "Memory:\n" + render_memory_block(list(ep.unmerged[:k]), window=spec.window)
    yield "Write memory.\n"


_RESTATED_LETTER = re.compile(r"^(.*) \(([A-F])\)$")


def answer_breakdown(text: str, q, target: str) -> dict:
    """How one greedy VQA response ``text`` to ``q`` (an :class:`~admemo.schema.clip.MCQ`) relates to its target
    (:func:`admemo.agent.prompts.mcq_target`: ``<cites>; so: <option> (<letter>). Answer: <letter>``; the older form
    without the ``(<letter>)``) reads too): ``parsed`` (an ``Answer: X`` decoded), ``correct`` (the scored answer,
    :func:`admemo.agent.prompts.answer_choice`: the restated option, else the letter), ``correct_letter`` (the letter
    after ``Answer:`` alone), ``restated`` (the text after the last ``so: ``, its ``(X)`` removed), ``restated_option``
    (the index of the option it equals word for word, :func:`admemo.agent.prompts.restated_option`, else None),
    ``restated_letter`` (the ``(X)`` it carries, else None), ``letter_matches_restated`` (the
    answer letter is that option's letter), ``cites_exact`` (the citations before ``; so:`` equal the target's)."""
    from admemo.agent.grammar import parse_answer
    from admemo.agent.prompts import answer_choice, restated_option
    a = parse_answer(text, len(q.options))
    body = a.rationale if a.answer is not None else text
    out = {"parsed": a.answer is not None, "answer": a.answer,
           "correct": answer_choice(text, q.question, q.options).chosen in q.correct,
           "correct_letter": a.answer is not None and ord(a.answer) - ord("A") in q.correct,
           "restated": None, "restated_option": None, "restated_letter": None, "letter_matches_restated": False,
           "cites_exact": False}
    if "so: " not in body:
        return out
    cites, restated = body.rsplit("so: ", 1)
    restated = restated.strip().rstrip(".")
    if (m := _RESTATED_LETTER.match(restated)) is not None:
        restated, out["restated_letter"] = m.group(1), m.group(2)
    out["restated"] = restated
    k = restated_option(text, q.options)
    out["restated_option"] = k if k >= 0 else None
    from admemo.schema.clip import MCQ
    out["letter_matches_restated"] = (out["restated_option"] is not None and a.answer is not None
                                      and a.answer == MCQ.letter(out["restated_option"]))
    want = target.split("so: ")[0].split("<|answer_start|>")[-1].strip()
    out["cites_exact"] = cites.strip() == want
    return out


def heldout_report(model, spec, n: int, seed: int, keyframes: tuple[int, int], writing: bool,
                   max_new_tokens: int = 128, keep_answers: bool = False) -> dict:
    """Greedy answers to ``n`` held-out generated easy and ``n`` hard questions (``mcq_acc_easy`` / ``mcq_acc_hard``: the
    scored answer of :func:`admemo.agent.prompts.answer_choice`, the restated option else the letter;
    ``mcq_acc_letter_easy`` / ``..._hard``: the letter alone; their chance levels; ``reading_easy`` / ``reading_hard``: the shares of :func:`answer_breakdown`'s parsed answers,
    restated options that are an option word for word, answer letters that are the restated option's, exact
    citations, and the count of each answer letter; ``keep_answers``: every response and its breakdown), and with
    ``writing`` the text-only memory writing of ``n`` held-out episodes at their last keyframe in the general grammar (:func:`admemo.curation.reading.general_fidelity`), next to the rule that
    copies the previous entry (``copy_*``)."""
    from admemo.agent.grammar import MEM_END, MEM_START
    from admemo.agent.prompts import STOP
    from admemo.curation.reading import general_fidelity
    from admemo.schema.clip import MCQ
    rng = np.random.default_rng([seed, 3])
    out: dict = {"eval_questions": n}
    for which in ("easy", "hard"):
        test = []
        for _ in range(n):
            ep, kind = draw_general(rng, keyframes, which)
            d = ep.questions[kind]
            test.append((*vqa_sample(spec, ep, kind), MCQ(d.question, d.options, d.correct)))
        outs = []
        for b0 in range(0, len(test), 50):  # the batches of pretrain.answer_accuracy
            outs += model.generate([p for p, _, _ in test[b0:b0 + 50]], 0.0, 1.0, max_new_tokens, STOP["vqa"])
        rows = [answer_breakdown(o.text, q, t) for o, (_, t, q) in zip(outs, test)]
        out[f"mcq_acc_{which}"] = float(np.mean([r["correct"] for r in rows]))
        out[f"mcq_acc_letter_{which}"] = float(np.mean([r["correct_letter"] for r in rows]))
        out[f"chance_{which}"] = float(np.mean([len(q.correct) / len(q.options) for _, _, q in test]))
        out[f"reading_{which}"] = {
            "parsed": float(np.mean([r["parsed"] for r in rows])),
            "restated_is_option": float(np.mean([r["restated_option"] is not None for r in rows])),
            "letter_matches_restated": float(np.mean([r["letter_matches_restated"] for r in rows])),
            "cites_exact": float(np.mean([r["cites_exact"] for r in rows])),
            "answer_letters": {c: sum(r["answer"] == c for r in rows) for c in "ABCDEF"}}
        if keep_answers:
            out[f"answers_{which}"] = [{**r, "question": q.question, "text": o.text, "target": t,
                                        "correct_options": list(q.correct)}
                                       for r, o, (_, t, q) in zip(rows, outs, test)]
    out["mcq_acc"] = out["mcq_acc_hard"]
    if writing:
        eps = [draw_general(rng, keyframes, None)[0] for _ in range(n)]
        eps = [e for e in eps if len(e.memory) >= 2]
        outs = model.generate([memwrite_sample(spec, e, len(e.memory) - 1)[0] for e in eps], 0.0, 1.0, 64, STOP["memwrite"])
        mine = [general_fidelity(o.text.replace(MEM_START, "").split(MEM_END)[0].strip(), e.entries[-1])
                for o, e in zip(outs, eps)]
        copy = [general_fidelity(e.entries[-2], e.entries[-1]) for e in eps]
        out["writing"] = {}
        for tag, f in (("", mine), ("copy_", copy)):
            out["writing"][f"{tag}memory_fidelity"] = sum(x.state_match for x in f) / max(1, sum(x.states for x in f))
            out["writing"][f"{tag}memory_exact"] = float(np.mean([x.exact for x in f]))
    return out
