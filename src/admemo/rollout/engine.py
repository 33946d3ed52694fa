"""Batched semi-closed-loop rollouts (Sec. 3.2): open-loop in control, closed-loop in memory.

For a batch of clips and K rollouts each: at every keyframe the frames and the past trajectory are
replayed from the log (identical across the K rollouts, so the image encoding is shared through the
prompt's ``image_key``), while each rollout's prompt carries the memory it wrote itself. All
(clip, rollout) prompts of a step go to the policy in one ``generate`` call. At the end each rollout
answers the clip's question. Everything RL needs is recorded per (clip, rollout, step).

Generation goes to a rollout engine (:mod:`admemo.rollout.engines`: ``hf``, the policy's own batched
``generate``, or ``vllm``); prompts, parsing and rewards are the same for every engine. Randomness: one
``generator`` for the whole batch (``seed`` None), or, with ``seed``, one seed per request
(:func:`request_seed` of the clip id, rollout and step), so a rollout does not depend on which clips share its
batch, rank or Ray task.
"""

from __future__ import annotations

import zlib
from dataclasses import dataclass, field

import numpy as np
import torch

from admemo.agent.grammar import BLOCK_MEM, BLOCK_TRAJ, BLOCK_VQA, TRAJ_END, TRAJ_START, parse_answer, parse_driving
from admemo.agent.memory import prompt_memory, written_entry
from admemo.agent.prompts import STOP, AgentSpec, ClipFrames, answer_choice, current_speed, driving_prompt, driving_stop, vqa_prompt
from admemo.defaults import MAX_NEW_TOKENS, TEMPERATURE, TOP_P
from admemo.metrics.core import ade_per_rollout
from admemo.models.base import Policy, PromptInput
from admemo.schema.clip import Clip


@dataclass
class StepRecord:
    """One generated response. step = -1 for the VQA answer."""

    clip: int
    rollout: int
    step: int
    prompt: PromptInput
    ids: list[int]
    logps: list[float]
    blocks: list[int]
    status: dict
    traj_xy: np.ndarray | None = None  # (64, 2) decoded trajectory, ego frame
    reward: float = 0.0
    answer: int = -1  # scored option (VQA; agent.prompts.answer_choice), -1 unparsed
    answer_letter: int = -1  # the option of the letter after "Answer:" alone, -1 unparsed
    memory: str | None = None  # the memory block this driving step wrote (any memory mode), None if it did not decode
    entry: str | None = None  # what this driving step added to its rollout's memory (memory; the CoT in mode cot)


@dataclass
class RolloutResult:
    clips: list[Clip]
    k: int
    records: list[StepRecord] = field(default_factory=list)

    def driving(self, c: int) -> list[StepRecord]:
        return [r for r in self.records if r.clip == c and r.step >= 0]

    def rewards(self, c: int) -> tuple[np.ndarray, np.ndarray]:
        """r_drive (K, n) and r_vqa (K,) of clip c."""
        n = len(self.clips[c].keyframes)
        rd, rv = np.zeros((self.k, n)), np.zeros(self.k)
        for r in self.records:
            if r.clip == c:
                if r.step >= 0:
                    rd[r.rollout, r.step] = r.reward
                else:
                    rv[r.rollout] = r.reward
        return rd, rv


def driving_reward(traj: np.ndarray | None, gt: np.ndarray) -> float:
    """max(-0.2 ADE, -1); an undecodable trajectory gets the floor -1."""
    if traj is None:
        return -1.0
    return float(max(-0.2 * ade_per_rollout(traj[None], gt)[0], -1.0))


def traj_marker_ids(policy: Policy) -> tuple[int, int]:
    return policy.encode_response(TRAJ_START)[0], policy.encode_response(TRAJ_END)[0]


def block_labels(markers: tuple[int, int], ids: list[int], mode: str) -> list[int]:
    """Per-token blocks: VQA answers -> answer block; in driving, <|traj_future_start|>..end -> trajectory.

    markers: the ids of the two trajectory markers (:func:`traj_marker_ids`)."""
    if mode == "vqa":
        return [BLOCK_VQA] * len(ids)
    t_start, t_end = markers
    out, in_traj = [], False
    for i in ids:
        if i == t_start:
            in_traj = True
        out.append(BLOCK_TRAJ if in_traj else BLOCK_MEM)
        if i == t_end:
            in_traj = False
    return out


VQA_STEP = 2**31 - 1
"""The step index of the VQA answer in :func:`request_seed` (a driving step is >= 0)."""


def request_seed(seed: int, clip_id: str, rollout: int, step: int) -> int:
    """The sampling seed of one request: a function of the run's ``seed``, the clip's id, the rollout and the step
    (-1: the VQA answer), independent of batching (``SeedSequence``; a 63-bit integer)."""
    s = np.random.SeedSequence([int(seed) % 2**63, zlib.crc32(clip_id.encode()), rollout, VQA_STEP if step < 0 else step])
    return int(s.generate_state(2, np.uint32).astype(np.uint64) @ np.array([1 << 31, 1], np.uint64)) % (2**63 - 1)


def run_rollouts(policy: Policy, spec: AgentSpec, clips: list[Clip], k: int, temperature: float = TEMPERATURE,
                 top_p: float = TOP_P, generator: torch.Generator | None = None, max_new_tokens: int = MAX_NEW_TOKENS,
                 vqa: bool = True, engine=None, seed: int | None = None) -> RolloutResult:
    """K rollouts of each clip (module docstring). ``engine``: a :class:`~admemo.rollout.engines.RolloutEngine`
    (default: the policy's own ``generate``); ``seed``: per-request seeds instead of ``generator``."""
    res = RolloutResult(clips, k)
    generate = engine.generate if engine is not None else policy.generate

    def gen(prompts, jobs, step, stop):
        if seed is None:
            return generate(prompts, temperature, top_p, max_new_tokens, stop, generator)
        seeds = [request_seed(seed, clips[c].clip_id, i, step) for c, i in jobs]
        return generate(prompts, temperature, top_p, max_new_tokens, stop, None, seeds=seeds)

    frames = [ClipFrames(c) for c in clips]
    memory = [[[] for _ in range(k)] for _ in clips]  # memory[c][i] entries, oldest first
    n_max = max(len(c.keyframes) for c in clips)
    A = spec.action_space
    markers = traj_marker_ids(policy)
    for j in range(n_max):
        jobs = [(c, i) for c, clip in enumerate(clips) if j < len(clip.keyframes) for i in range(k)]
        prompts = [driving_prompt(spec, clips[c], frames[c], j, prompt_memory(spec, clips[c], j, memory[c][i]))
                   for c, i in jobs]
        outs = gen(prompts, jobs, j, driving_stop(spec))
        for (c, i), p, o in zip(jobs, prompts, outs):
            clip = clips[c]
            parsed = parse_driving(o.text, A.n_tokens, A.n_bins)
            traj = A.decode(np.array(parsed.traj_ids), current_speed(spec, clip, j)) if parsed.traj_ids else None
            rec = StepRecord(c, i, j, p, o.ids, o.logps, block_labels(markers, o.ids, "driving"), parsed.status, traj,
                             memory=parsed.memory)
            rec.reward = driving_reward(traj, clip.keyframes[j].future_xy_m)
            rec.entry = written_entry(spec, parsed.cot, parsed.memory)  # None: an empty slot
            res.records.append(rec)
            memory[c][i].append(rec.entry)
    if vqa:
        jobs = [(c, i) for c, clip in enumerate(clips) if clip.mcq is not None for i in range(k)]
        prompts = [vqa_prompt(spec, clips[c], frames[c], prompt_memory(spec, clips[c], len(clips[c].keyframes), memory[c][i]))
                   for c, i in jobs]
        outs = gen(prompts, jobs, -1, STOP["vqa"]) if jobs else []
        for (c, i), p, o in zip(jobs, prompts, outs):
            q = clips[c].mcq
            parsed = parse_answer(o.text, len(q.options))
            ch = answer_choice(o.text, q.question, q.options)
            rec = StepRecord(c, i, -1, p, o.ids, o.logps, block_labels(markers, o.ids, "vqa"), parsed.status,
                             answer=ch.chosen, answer_letter=ch.letter)
            rec.reward = float(ch.chosen in q.correct)
            res.records.append(rec)
    return res


def naive_rollouts(policy: Policy, spec: AgentSpec, clips: list[Clip], k: int, **kw) -> RolloutResult:
    """Baseline for the benchmark: each rollout generated alone (no batching, no shared encoding)."""
    res = RolloutResult(clips, k)
    for c, clip in enumerate(clips):
        for i in range(k):
            one = run_rollouts(policy, spec, [clip], 1, **kw)
            for r in one.records:
                r.clip, r.rollout = c, i
                res.records.append(r)
    return res
