"""Prompts of the three modes (driving, VQA, memory writing) and their SFT targets.

Order puts what the K rollouts of a step share first (frames, past trajectory) and the per-rollout
memory last, so image encodings and (in prefix-caching engines) KV caches can be reused::

    <|image|> x F  <|traj_history_start|> <i..>... <|traj_history_end|>
    Memory:
    [-0.4s] ...            (newest first, at most T entries; absent in memory mode "none")
    Drive.

VQA replaces "Drive." with the question and lettered options; memory writing has the t0 frame of
each camera and "Write memory.".

Frames are camera-major (``spec.cameras``, ``spec.frames_per_camera``), one ``<|image|>`` each, looked
up by timestamp (the latest at or before each of t0-0.3 ... t0; never a later frame). Which memory
entries a prompt gets is decided by :func:`admemo.agent.memory.prompt_memory` alone.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import numpy as np

from admemo.agent.grammar import (ANS_END, ANS_START, HIST_END, HIST_START, IMAGE, MEM_END, MEM_START, driving_end,
                                  parse_answer, render_answer, render_driving, render_memory_block, render_tokens)
from admemo.agent.spec import AgentSpec
from admemo.schema.clip import DT_S, FRAME_TOL_S, FRAMES_PER_KEYFRAME, MCQ, CameraFrames, Clip, ClipError
from admemo.schema.images import decode_frame
from admemo.trajectory.views import future_xy, history_xy


@dataclass
class PromptInput:
    """One prompt of a policy (:class:`admemo.models.base.Policy`): text with one ``<|image|>`` placeholder per
    frame, the frames, and the ``image_key`` under which prompts share one image encoding."""
    text: str
    images: np.ndarray | None  # (F, H, W, 3) uint8
    image_key: object = None


class ClipFrames:
    """Decoded frames of a clip's cameras, looked up by timestamp (decoded once, on first use).

    For each camera, the frame for time t is the latest one stamped at or before t and at most
    ``tol_s`` older (:meth:`CameraFrames.indices_at_or_before`): never a frame from the future; a
    camera that does not cover a requested time raises :class:`ClipError` naming clip and camera.
    """

    def __init__(self, clip: Clip, tol_s: float = FRAME_TOL_S):
        self.clip, self.tol_s = clip, tol_s
        self._imgs: dict[tuple[str, int], np.ndarray] = {}

    def _camera(self, name: str | None) -> CameraFrames:
        try:
            return self.clip.camera(name)
        except KeyError:
            have = [c.name for c in self.clip.cameras]
            raise ClipError(self.clip.clip_id, "cameras", f"has no camera {name!r} (it has {have})") from None

    def at(self, t_index: int, n: int = FRAMES_PER_KEYFRAME, camera: str | None = None) -> np.ndarray:
        """(n, H, W, 3) uint8 frames of one camera (None = the first) for t0-(n-1)*0.1 s ... t0, oldest first.

        t0 = clip.ego.t_s[t_index].
        """
        cam = self._camera(camera)
        t0 = float(self.clip.ego.t_s[t_index])
        idx = cam.indices_at_or_before(t0 - DT_S * np.arange(n - 1, -1, -1), self.tol_s, clip_id=self.clip.clip_id)
        out = []
        for i in idx:
            key = (cam.name, int(i))
            if key not in self._imgs:
                self._imgs[key] = decode_frame(self.clip.clip_id, cam, int(i))
            out.append(self._imgs[key])
        return np.stack(out)

    def for_spec(self, spec: AgentSpec, t_index: int, single: bool = False) -> np.ndarray:
        """(F, H, W, 3) frames of a prompt, camera-major: cam0 f0..f(n0-1), cam1 f0..., each oldest first.

        Cameras and counts come from ``spec.cameras`` / ``spec.frames_per_camera`` (None = the clip's
        first camera); ``single``: the t0 frame of each camera (memory-writing mode). Every camera
        must give frames of one size.
        """
        names = spec.cameras if spec.cameras is not None else (None,)
        counts = (1,) * len(names) if single else spec.camera_counts(len(names))
        parts = [self.at(t_index, n, name) for name, n in zip(names, counts)]
        shapes = {p.shape[1:] for p in parts}
        if len(shapes) > 1:
            raise ClipError(self.clip.clip_id, "cameras", f"{list(names)} have different frame sizes {sorted(shapes)}; "
                            "a prompt needs one size")
        return np.concatenate(parts) if len(parts) > 1 else parts[0]


def memory_section(spec: AgentSpec, entries: list[str | None]) -> str:
    """The prompt's memory block (``Memory:`` + entries newest first + newline); empty in memory mode ``none``."""
    if not spec.memory_mode.shows_memory:
        return ""
    return "Memory:\n" + render_memory_block(entries, window=spec.window) + "\n"


def driving_text(spec: AgentSpec, n_frames: int, hist_ids, entries: list[str | None]) -> str:
    """The driving prompt's text: ``n_frames`` image placeholders, the past-trajectory tokens ``hist_ids``, the
    memory block and the instruction (text-only pretraining passes no frames and no history)."""
    return IMAGE * n_frames + f"{HIST_START}{render_tokens(hist_ids)}{HIST_END}\n" + memory_section(spec, entries) + "Drive.\n"


def build_driving(spec: AgentSpec, frames: np.ndarray, hist_xy: np.ndarray, entries: list[str | None],
                  key=None) -> PromptInput:
    """Driving prompt from raw inputs: frames (4, H, W, 3) uint8, past poses (16, 2) in the ego frame."""
    return PromptInput(driving_text(spec, len(frames), spec.history.encode(hist_xy), entries), frames, key)


def labels_after(question: str) -> bool:
    """Are the options of ``question`` listed with the letter after each option? Yes for the decision-graph
    (general-driving) questions (:func:`admemo.curation.graph.question_kinds.kind_of_question`), no for the all-way
    stop's. Their six options are long near misses that differ near the end ("car on the left drives alongside;
    later, car on the left cuts in" / "... leads the ego"): with the letter in front, a causal decoder reaching the
    letter has not yet seen what follows it, so restating the option cannot tell it which letter to give; with the
    letter after, the letter continues the restated text (measured, docs/experiments/2026-12-22-general-capabilities.md
    E3)."""
    from admemo.curation.graph.question_kinds import kind_of_question
    return kind_of_question(question) is not None


def render_options(question: str, options) -> str:
    """The prompt's option list: ``A. o1 B. o2 ...`` or, for :func:`labels_after` questions, one per line ``o1 (A)``."""
    if labels_after(question):
        return "\n" + "\n".join(f"{o} ({MCQ.letter(i)})" for i, o in enumerate(options))
    return " " + " ".join(f"{MCQ.letter(i)}. {o}" for i, o in enumerate(options))


def build_vqa(spec: AgentSpec, frames: np.ndarray, entries: list[str | None], question: str, options, key=None) -> PromptInput:
    text = IMAGE * len(frames) + "\n" + memory_section(spec, entries) + f"Question: {question}\nOptions:{render_options(question, options)}\n"
    return PromptInput(text, frames, key)


def build_memwrite(spec: AgentSpec, frames: np.ndarray, entries: list[str | None], key=None) -> PromptInput:
    """Memory-writing prompt: frames (F, H, W, 3) uint8, the t0 frame of each camera ((H, W, 3): one camera)."""
    frames = np.asarray(frames)
    frames = frames[None] if frames.ndim == 3 else frames
    return PromptInput(IMAGE * len(frames) + "\n" + memory_section(spec, entries) + "Write memory.\n", frames, key)


def driving_prompt(spec: AgentSpec, clip: Clip, frames: ClipFrames, k: int, entries: list[str | None]) -> PromptInput:
    """Prompt at keyframe ``k`` (index into clip.keyframes) given the memory entries written so far."""
    kf = clip.keyframes[k]
    return build_driving(spec, frames.for_spec(spec, kf.index), history_xy(clip, kf.index), entries, (clip.clip_id, kf.index))


def vqa_prompt(spec: AgentSpec, clip: Clip, frames: ClipFrames, entries: list[str | None]) -> PromptInput:
    q = clip.mcq
    return build_vqa(spec, frames.for_spec(spec, clip.vqa_index), entries, q.question, q.options, (clip.clip_id, clip.vqa_index))


def memwrite_prompt(spec: AgentSpec, clip: Clip, frames: ClipFrames, k: int, entries: list[str | None]) -> PromptInput:
    kf = clip.keyframes[k]
    return build_memwrite(spec, frames.for_spec(spec, kf.index, single=True), entries, (clip.clip_id, kf.index, "single"))


def current_speed(spec: AgentSpec, clip: Clip, k: int) -> float:
    """v0 (m/s) of keyframe k from the replayed 10 Hz past trajectory: the decoder's initial speed."""
    return float(spec.history.current_speed(history_xy(clip, clip.keyframes[k].index)))


def driving_target(spec: AgentSpec, clip: Clip, k: int, memory_text: str | None = None) -> str:
    kf = clip.keyframes[k]
    ids = spec.action_space.encode(future_xy(clip, kf.index), current_speed(spec, clip, k))
    return render_driving(kf.cot, kf.memory if memory_text is None else memory_text, ids, spec.response_order)


def mcq_target(q: MCQ) -> str:
    """The VQA response to a question: its curated rationale (without "Thus, the answer is X."), ending with the
    text of the first correct option, then the letter. The all-way curation's rationales end that way already
    (``...; so ego > left car: ego arrives earlier.``; the letter is the one printed in front of that text in the
    prompt: docs/design.md 8b). A decision-graph question's rationale cites the memory entries only; it gets
    ``; so: <option> (<letter>).`` appended, the option as the prompt lists it with its letter after it
    (:func:`render_options`), so the letter is a copy of what follows the restated text in the prompt."""
    why = q.rationale.split(" Thus, the answer is")[0]
    chosen, letter = q.options[q.correct[0]], MCQ.letter(q.correct[0])
    if labels_after(q.question):  # the option as the prompt lists it, its letter after it (render_options)
        why = f"{why.rstrip('.')}; so: {chosen} ({letter})."
    elif chosen not in why:
        why = f"{why.rstrip('.')}; so: {chosen}."
    return render_answer(why, letter)


_LETTER_AFTER = re.compile(r"^(.*) \(([A-Z])\)$")


@dataclass(frozen=True)
class AnswerChoice:
    """How one VQA response answers a question (option indices, -1 = none): ``letter``, the option of the letter
    after ``Answer:``; ``restated``, the option the response restates after its last ``so: `` when that text equals
    one option word for word as listed (:func:`restated_option`; decision-graph questions only); ``chosen``, the
    answer that is scored (:func:`answer_choice`)."""
    letter: int
    restated: int

    @property
    def chosen(self) -> int:
        return self.restated if self.restated >= 0 else self.letter


def restated_option(text: str, options) -> int:
    """The index of the option that the answer ``text`` restates after its last ``so: `` (up to ``Answer:``, the final
    ``.`` and a ``(X)`` letter removed, spaces collapsed), when it equals one option word for word; else -1."""
    body = str(text).split(ANS_START)[-1].split(ANS_END)[0]
    if "so: " not in body:
        return -1
    said = body.rsplit("so: ", 1)[1].split("Answer:")[0].strip().rstrip(".").strip()
    if (m := _LETTER_AFTER.match(said)) is not None:
        said = m.group(1)
    said = " ".join(said.split())
    hits = [i for i, o in enumerate(options) if " ".join(str(o).split()) == said]
    return hits[0] if len(hits) == 1 else -1


def answer_choice(text: str, question: str, options) -> AnswerChoice:
    """The scored answer of a VQA response. Decision-graph questions (:func:`labels_after`): the option the response
    restates word for word (:func:`restated_option`), else the letter after ``Answer:``. Why: the target restates the
    chosen option before its letter (:func:`mcq_target`), and a small model learns the restated text long before the
    letter that goes with it (docs/experiments/2026-12-22-general-capabilities.md, E3c: the correct option restated in
    68% of hard answers, the letter matching it in 20%); the restated option is the model's choice, stated in full,
    and cannot hit several options. The letter alone stays reported beside it (``mcq_acc_letter``). All-way questions:
    the letter only (their scoring is unchanged)."""
    p = parse_answer(text, len(options))
    letter = ord(p.answer) - ord("A") if p.answer is not None else -1
    return AnswerChoice(letter, restated_option(text, options) if labels_after(question) else -1)


def answer_target(clip: Clip) -> str:
    return mcq_target(clip.mcq)


def memwrite_target(clip: Clip, k: int) -> str:
    return f"{MEM_START} {clip.keyframes[k].memory} {MEM_END}"


STOP = {"vqa": (ANS_END,), "memwrite": (MEM_END,)}
"""Stop strings of the VQA and memory-writing modes; a driving response's depend on the spec (:func:`driving_stop`)."""


def driving_stop(spec: AgentSpec) -> tuple[str, ...]:
    """Stop strings of a driving response: the end marker of its last block (``spec.response_order``)."""
    return (driving_end(spec.response_order),)
