"""SFT samples of eq. 2 from curated clips, and the text corpus for the tiny tokenizer.

Per clip: one driving sample per keyframe (weight 1; CoT + memory + trajectory), one memory-writing
sample per keyframe (weight c1; skipped when c1 = 0, as for the all-way stop) and one VQA sample
(weight c2); optionally one perception sample per keyframe (weight ``perception``, not in the paper;
:func:`perception_sample`), or, for the perception warm-up (``task="perception"``), those alone. Memory inputs are teacher-forced (:func:`admemo.agent.memory.prompt_memory` with no own
entries): the curated memory of earlier keyframes (``ours``), their CoT (``cot``), the curated text of
``spec.reference_kind`` (``reference``) or nothing (``none``). Baselines that do not write memory (``none``, ``cot``)
keep the output grammar with an empty memory block.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Iterator

from admemo.agent.grammar import render_memory_block
from admemo.agent.memory import MemoryMode, prompt_memory
from admemo.agent.prompts import (AgentSpec, ClipFrames, answer_target, build_memwrite, driving_prompt,
                                  driving_target, memwrite_prompt, memwrite_target, vqa_prompt)
from admemo.models.base import PromptInput
from admemo.schema.clip import Clip


@dataclass
class SFTSample:
    prompt: PromptInput
    target: str
    weight: float
    kind: str  # "driving" | "memwrite" | "vqa" | "perception"
    k: int | None = None  # the keyframe (index into clip.keyframes) of a driving / memory-writing sample


def perception_sample(spec: AgentSpec, clip: Clip, frames: ClipFrames, k: int, weight: float = 1.0) -> SFTSample:
    """The perception sample of keyframe ``k`` (not in the paper): what the cameras show now, in memory text.

    Prompt: the memory-writing prompt (:func:`admemo.agent.prompts.build_memwrite`) with every frame the
    driving prompt shows (``spec.cameras`` x their counts: the front camera's motion included) and an empty
    memory; target: the keyframe's curated memory entry, i.e. the state of every vehicle in view (the curation
    drops statements about vehicles the cameras do not see). With nothing to copy, the states can only come
    from the frames. The frames share the driving prompt's ``image_key``: they are the same frames.
    """
    kf = clip.keyframes[k]
    prompt = build_memwrite(spec.replace(memory_mode=MemoryMode.ours), frames.for_spec(spec, kf.index), [], (clip.clip_id, kf.index))
    return SFTSample(prompt, memwrite_target(clip, k), weight, "perception", k)


def clip_samples(spec: AgentSpec, clip: Clip, c1: float = 0.0, c2: float = 10.0,
                 frames: ClipFrames | None = None, perception: float = 0.0, task: str = "agent",
                 memwrite_all: bool = False) -> list[SFTSample]:
    """The SFT samples of a clip, in a fixed order (:func:`count_samples` follows it).

    ``task="agent"``: eq. 2's samples, plus a perception sample per keyframe when ``perception`` > 0;
    ``task="perception"``: one perception sample per keyframe (weight 1) and nothing else. Memory-writing samples
    (c1 > 0) go to the modes that write memory; with ``memwrite_all`` to every mode (the paper's general-driving
    setting: "we also train [no memory and CoT-as-memory] on the same memory writing data"): the same prompt (frames
    and the curated entries before k) and target as AD-Memo's, whatever the driving prompt shows."""
    frames = frames or ClipFrames(clip)
    if task == "perception":
        return [perception_sample(spec, clip, frames, k) for k in range(len(clip.keyframes))]
    if task != "agent":
        raise ValueError(f"SFT task must be 'agent' or 'perception', got {task!r}")
    writes_memory = spec.memory_mode.writes_memory
    mw_spec = spec if writes_memory else spec.replace(memory_mode=MemoryMode.ours)
    out = []
    for k in range(len(clip.keyframes)):
        entries = prompt_memory(spec, clip, k)  # teacher forcing: curated text of the mode's kind
        out.append(SFTSample(driving_prompt(spec, clip, frames, k, entries),
                             driving_target(spec, clip, k, None if writes_memory else ""), 1.0, "driving", k))
        if c1 > 0 and (writes_memory or memwrite_all):
            mw = entries if writes_memory else prompt_memory(mw_spec, clip, k)
            out.append(SFTSample(memwrite_prompt(mw_spec, clip, frames, k, mw), memwrite_target(clip, k), c1, "memwrite", k))
        if perception > 0:
            out.append(perception_sample(spec, clip, frames, k, perception))
    if clip.mcq is not None and c2 > 0:
        out.append(SFTSample(vqa_prompt(spec, clip, frames, prompt_memory(spec, clip, len(clip.keyframes))),
                             answer_target(clip), c2, "vqa"))
    return out


def count_samples(spec: AgentSpec, clip: Clip, c1: float = 0.0, c2: float = 10.0, perception: float = 0.0,
                  task: str = "agent", memwrite_all: bool = False) -> int:
    """len(clip_samples(...)) without building prompts or decoding frames."""
    n = len(clip.keyframes)
    if task == "perception":
        return n
    per_kf = 1 + int(c1 > 0 and (memwrite_all or spec.memory_mode.writes_memory)) + int(perception > 0)
    return n * per_kf + int(clip.mcq is not None and c2 > 0)


def corpus(spec_modes: list[AgentSpec], clips: list[Clip]) -> Iterator[str]:
    """Every prompt and target text the agent will see (images excluded), for training a tokenizer."""
    refs = [{kind: spec.replace(memory_mode=MemoryMode.reference, reference_kind=kind) for kind in ("memory", "cot")}
            for spec in spec_modes]
    for clip in clips:
        for spec, ref in zip(spec_modes, refs):
            for k in range(len(clip.keyframes)):
                yield driving_target(spec, clip, k)
                for kind, head in (("memory", "Memory:\n"), ("cot", "")):  # both kinds, as every mode can show them
                    yield head + render_memory_block(prompt_memory(ref[kind], clip, k), window=spec.window)
            if clip.mcq:
                q = clip.mcq
                yield f"Question: {q.question}\nOptions: " + " ".join(f"{chr(65 + i)}. {o}" for i, o in enumerate(q.options))
                yield answer_target(clip)
        yield "Drive.\nWrite memory.\n"
