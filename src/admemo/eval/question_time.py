"""The clip's question asked at another moment or with blank frames (not in the paper; docs/allway.md).

The paper asks the arrival-order MCQ at the end of the clip. In the embedded world the clip ends 0.4-1.6 s after the
ego has moved off, so an earlier arriver has usually left by then and the frames show much of the answer; a model
without memory answers above chance from them. :func:`ask` puts the same question to each rollout of an evaluation
at another moment, with the memory that rollout wrote up to then (or the curated memory, in mode ``reference``):

- ``when="wait"``: :func:`admemo.curation.allway.waiting_question`, the last keyframe at which every asked vehicle
  still waits at its line (the question that needs memory; clips without such a keyframe are not asked);
- ``when="end"``: the paper's moment (:func:`admemo.curation.allway.end_question`);
- ``blank=True``: the same prompt with every frame black (the frames-only check's counterpart: what a row answers
  from its memory alone, or, without memory, from the question alone).

The variants' answers go to the predictions file as ``mcq_chosen_<v>`` / ``mcq_correct_<v>`` /
``mcq_clip_index_<v>`` (``v`` in ``wait``, ``blank``, ``wait_blank``; :data:`admemo.metrics.predictions.MCQ_VARIANTS`)
and to the metrics as ``mcq_acc_<v>``. They are sampled from their own generator (seeded from the evaluation's
seed), after the rollouts: the rollouts and the end-of-clip answers are the same with and without them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from admemo.agent.memory import prompt_memory
from admemo.agent.prompts import STOP, AgentSpec, ClipFrames, answer_choice, build_vqa
from admemo.curation.allway import TimedQuestion, end_question, waiting_question
from admemo.schema.clip import Clip

VARIANTS = {"wait": ("wait", False), "blank": ("end", True), "wait_blank": ("wait", True)}
"""Question variant -> (moment, blank frames)."""


@dataclass(frozen=True)
class Answers:
    """The K answers of one clip's question in one variant: ``chosen`` (K,) option indices (-1 = unparsed)."""

    clip: int
    chosen: np.ndarray
    question: TimedQuestion


def timed_question(clip: Clip, when: str) -> TimedQuestion | None:
    """The clip's question at moment ``when`` ("end" or "wait"); None when the clip has none then."""
    if when == "end":
        return end_question(clip)
    if when == "wait":
        return waiting_question(clip)
    raise ValueError(f"question moment must be 'end' or 'wait', got {when!r}")


def rollout_entries(res) -> list[list[list[str | None]]]:
    """[clip][rollout] -> the entries the rollout added to its memory at each keyframe (None: an empty slot), from
    the driving records of a :class:`~admemo.rollout.engine.RolloutResult` (``StepRecord.entry``)."""
    out = [[[None] * len(clip.keyframes) for _ in range(res.k)] for clip in res.clips]
    for r in res.records:
        if r.step >= 0:
            out[r.clip][r.rollout][r.step] = r.entry
    return out


def ask(policy, spec: AgentSpec, res, variant: str, temperature: float, top_p: float,
        generator: torch.Generator | None, max_new_tokens: int, truth: list[Clip] | None = None) -> list[Answers]:
    """Each clip of ``res`` that has a question in ``variant`` (:data:`VARIANTS`) answered by its K rollouts, each
    with the memory it wrote up to the question's keyframe (the last ``spec.window`` entries). ``truth``: the clips
    whose curated memory times the question when the rollouts' clips carry another memory (the memory-use check's
    swapped memory); default ``res.clips``."""
    when, blank = VARIANTS[variant]
    own = rollout_entries(res)
    jobs, prompts = [], []
    for c, clip in enumerate(res.clips):
        tq = timed_question(truth[c] if truth is not None else clip, when)
        if tq is None:
            continue
        frames = ClipFrames(clip).for_spec(spec, tq.frame_index)
        if blank:
            frames = np.zeros_like(frames)
        key = (clip.clip_id, tq.frame_index, "blank" if blank else "frames")
        for i in range(res.k):
            prompts.append(build_vqa(spec, frames, prompt_memory(spec, clip, tq.k, own[c][i]), tq.mcq.question,
                                     tq.mcq.options, key))
            jobs.append((c, i, tq))
    outs = policy.generate(prompts, temperature, top_p, max_new_tokens, STOP["vqa"], generator) if prompts else []
    chosen: dict[int, np.ndarray] = {}
    asked: dict[int, TimedQuestion] = {}
    for (c, i, tq), o in zip(jobs, outs):
        chosen.setdefault(c, np.full(res.k, -1, np.int64))[i] = answer_choice(o.text, tq.mcq.question, tq.mcq.options).chosen
        asked[c] = tq
    return [Answers(c, chosen[c], asked[c]) for c in sorted(chosen)]
