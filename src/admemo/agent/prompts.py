"""Prompts of the three modes (driving, VQA, memory writing) and their SFT targets.

Order puts what the K rollouts of a step share first (frames, past trajectory) and the per-rollout
memory last, so image encodings and (in prefix-caching engines) KV caches can be reused::

    <|image|> x4  <|traj_history_start|> <i..>... <|traj_history_end|>
    Memory:
    [-0.4s] ...            (newest first, at most T entries; absent in memory mode "none")
    Drive.

VQA replaces "Drive." with the question and lettered options; memory writing has one frame and
"Write memory.".
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from admemo.agent.grammar import (ANS_END, HIST_END, HIST_START, IMAGE, MEM_END, MEM_START, MEMORY_MODES, TRAJ_END,
                                  render_answer, render_driving, render_memory_block, render_tokens)
from admemo.models.base import PromptInput
from admemo.schema.clip import FRAMES_PER_KEYFRAME, MCQ, Clip
from admemo.sim.render import decode_image
from admemo.trajectory.action_space import HistoryTokenizer, UnicycleActionSpace
from admemo.trajectory.views import future_xy, history_xy


@dataclass(frozen=True)
class AgentSpec:
    """Everything that fixes the agent's input/output format (shared by SFT, RL, eval, deployment)."""

    action_space: UnicycleActionSpace
    history: HistoryTokenizer
    memory_mode: str = "ours"
    window: int = 50
    """Memory horizon T (entries)."""
    reference_kind: str = "memory"
    """In memory mode "reference": feed the curated memory ("memory") or the curated CoT ("cot")."""

    def __post_init__(self):
        if self.memory_mode not in MEMORY_MODES:
            raise ValueError(f"memory_mode {self.memory_mode!r} not in {MEMORY_MODES}")

    @staticmethod
    def for_bins(n_bins: int, traj_stride: int = 1, hist_stride: int = 1, memory_mode: str = "ours", window: int = 50,
                 reference_kind: str = "memory"):
        return AgentSpec(UnicycleActionSpace(stride=traj_stride, n_bins=n_bins),
                         HistoryTokenizer(stride=hist_stride, n_bins=n_bins, dx_range=(-0.5 * hist_stride, 3.5 * hist_stride),
                                          dy_range=(-0.5 * hist_stride, 0.5 * hist_stride)), memory_mode, window,
                         reference_kind)


class ClipFrames:
    """Decoded frames of a clip's first camera, looked up by timeline index."""

    def __init__(self, clip: Clip):
        cam = clip.camera()
        self.clip = clip
        self._imgs = [decode_image(b) for b in cam.images]
        self._index = {int(round(t * 10)): i for i, t in enumerate(cam.t_s)}

    def at(self, t_index: int, n: int = FRAMES_PER_KEYFRAME) -> np.ndarray:
        """(n, H, W, 3) frames at t0-(n-1)dt ... t0; frames before the camera's first repeat it."""
        t0 = int(round(self.clip.ego.t_s[t_index] * 10))
        if t0 not in self._index:
            raise KeyError(f"clip {self.clip.clip_id!r}: no frame at t index {t_index}")
        first = min(self._index)
        idx = [self._index[max(k, first)] if max(k, first) in self._index else self._index[t0] for k in range(t0 - n + 1, t0 + 1)]
        return np.stack([self._imgs[i] for i in idx])


def _memory_section(spec: AgentSpec, entries: list[str | None]) -> str:
    if spec.memory_mode == "none":
        return ""
    return "Memory:\n" + render_memory_block(entries, window=spec.window) + "\n"


def build_driving(spec: AgentSpec, frames: np.ndarray, hist_xy: np.ndarray, entries: list[str | None],
                  key=None) -> PromptInput:
    """Driving prompt from raw inputs: frames (4, H, W, 3) uint8, past poses (16, 2) in the ego frame."""
    hist = spec.history.encode(hist_xy)
    text = IMAGE * len(frames) + f"{HIST_START}{render_tokens(hist)}{HIST_END}\n" + _memory_section(spec, entries) + "Drive.\n"
    return PromptInput(text, frames, key)


def build_vqa(spec: AgentSpec, frames: np.ndarray, entries: list[str | None], question: str, options, key=None) -> PromptInput:
    opts = " ".join(f"{MCQ.letter(i)}. {o}" for i, o in enumerate(options))
    text = IMAGE * len(frames) + "\n" + _memory_section(spec, entries) + f"Question: {question}\nOptions: {opts}\n"
    return PromptInput(text, frames, key)


def build_memwrite(spec: AgentSpec, frame: np.ndarray, entries: list[str | None], key=None) -> PromptInput:
    return PromptInput(IMAGE + "\n" + _memory_section(spec, entries) + "Write memory.\n", frame[None], key)


def driving_prompt(spec: AgentSpec, clip: Clip, frames: ClipFrames, k: int, entries: list[str | None]) -> PromptInput:
    """Prompt at keyframe ``k`` (index into clip.keyframes) given the memory entries written so far."""
    kf = clip.keyframes[k]
    return build_driving(spec, frames.at(kf.index), history_xy(clip, kf.index), entries, (clip.clip_id, kf.index))


def vqa_prompt(spec: AgentSpec, clip: Clip, frames: ClipFrames, entries: list[str | None]) -> PromptInput:
    q = clip.mcq
    return build_vqa(spec, frames.at(clip.vqa_index), entries, q.question, q.options, (clip.clip_id, clip.vqa_index))


def memwrite_prompt(spec: AgentSpec, clip: Clip, frames: ClipFrames, k: int, entries: list[str | None]) -> PromptInput:
    kf = clip.keyframes[k]
    return build_memwrite(spec, frames.at(kf.index, 1)[0], entries, (clip.clip_id, kf.index, "single"))


def current_speed(spec: AgentSpec, clip: Clip, k: int) -> float:
    """v0 (m/s) of keyframe k from the replayed 10 Hz past trajectory: the decoder's initial speed."""
    return float(spec.history.current_speed(history_xy(clip, clip.keyframes[k].index)))


def driving_target(spec: AgentSpec, clip: Clip, k: int, memory_text: str | None = None) -> str:
    kf = clip.keyframes[k]
    ids = spec.action_space.encode(future_xy(clip, kf.index), current_speed(spec, clip, k))
    return render_driving(kf.cot, kf.memory if memory_text is None else memory_text, ids)


def answer_target(clip: Clip) -> str:
    q = clip.mcq
    return render_answer(q.rationale.split(" Thus, the answer is")[0], MCQ.letter(q.correct[0]))


def memwrite_target(clip: Clip, k: int) -> str:
    return f"{MEM_START} {clip.keyframes[k].memory} {MEM_END}"


def reference_entries(spec: AgentSpec, clip: Clip, k: int) -> list[str | None]:
    """Memory entries before keyframe k under teacher forcing: curated memory, or past CoT ('cot')."""
    if spec.memory_mode == "none":
        return []
    src = [kf.cot if spec.memory_mode == "cot" else kf.memory for kf in clip.keyframes[:k]]
    return src


STOP = {"driving": (TRAJ_END,), "vqa": (ANS_END,), "memwrite": (MEM_END,)}
