"""Answerers behind one interface: (final frame(s), optional memory, question, options) -> Answer.

    a.answer(frames, memory, question, options) -> Answer(letter, text, raw, error)

frames: (F, H, W, 3) uint8 or None; memory: entries oldest first (str, or None = an empty slot),
as a memory file or a rollout has them, or None for "no memory"; options: the MCQ options, or None
for a free-form question (LingoQA). ``letter`` is the option letter (None: not parseable / not
MCQ), ``text`` the answer text, ``raw`` the model's whole reply, ``error`` a failure reason (the
answer then counts as wrong and as a failure).

Kinds:
- ``rule``: the rule-based memory reader (:func:`admemo.curation.reading.read_answer`) on the memory
  alone: the ceiling of what the memory carries (all-way-stop arrival-order questions only).
- ``text``: an admemo model in VQA mode that sees memory and question and **no image** (its
  prompt is :func:`admemo.agent.prompts.build_vqa` with zero frames, ``PromptInput(images=None)``).
- ``hf``: a local Hugging Face VLM directory (Auto classes via
  :meth:`admemo.models.hf.modeling_hf.HFVLA.from_base`), prompted with :func:`answer_prompt`
  (through the tokenizer's chat template when it has one).
- ``openai``: any OpenAI-compatible endpoint (:mod:`admemo.portability.openai_answerer`).

Answerers decode greedily (temperature 0) by default: an answerer is measured, not explored.
Memory shown to external answerers is rendered exactly like the agent's prompt memory block
(:func:`admemo.agent.grammar.render_memory_block`: newest first, ``[-0.4s] text``).
"""

from __future__ import annotations

from dataclasses import dataclass
from types import SimpleNamespace

import numpy as np

from admemo.agent.grammar import render_memory_block
from admemo.agent.memory import MemoryMode
from admemo.defaults import WINDOW
from admemo.schema.clip import MCQ
from admemo.vlm.choice import extract_letter  # noqa: F401  (the admemo style reads replies with it)


@dataclass
class Answer:
    letter: str | None
    text: str
    raw: str
    error: str | None = None

    def index(self) -> int | None:
        return ord(self.letter) - ord("A") if self.letter else None


STYLES = ("admemo", "waymoqa")
"""How an external answerer is asked and read: ``admemo`` (:func:`answer_prompt`, :func:`extract_letter`) or
``waymoqa`` (the benchmark's own prompt and ``parse_choice``, :mod:`admemo.portability.waymoqa_official`)."""


def memory_text(memory: list[str | None], window: int = WINDOW) -> str:
    block = render_memory_block(list(memory), window=window)
    return "Memory written earlier in this drive by the driving agent (newest first):\n" + (block or "(empty)")


def answer_prompt(memory: list[str | None] | None, question: str, options=None, window: int = WINDOW,
                  style: str = "admemo") -> str:
    """The text an external answerer gets (its frames travel separately). ``style="waymoqa"``: the official
    WaymoQA user text (``Question:`` / ``Options:`` with the ``A. `` prefixes stripped / ``Answer with A/B/C/D
    only.``), our memory block before it."""
    if style == "waymoqa":
        from admemo.portability.waymoqa_official import user_text
        if options is None:
            raise ValueError("the waymoqa prompt style is for multiple-choice questions")
        return (memory_text(memory, window) + "\n\n" if memory is not None else "") + user_text(question, options)
    if style != "admemo":
        raise ValueError(f"unknown prompt style {style!r}; one of {STYLES}")
    parts = []
    if memory is not None:
        parts.append(memory_text(memory, window))
    parts.append(f"Question: {question}")
    if options is not None:
        parts.append("Options: " + " ".join(f"{MCQ.letter(i)}. {o}" for i, o in enumerate(options)))
        parts.append("Answer with the letter of the correct option.")
    else:
        parts.append("Answer in one short sentence.")
    return "\n".join(parts)


def reply_letter(reply: str, n_options: int, style: str = "admemo") -> str | None:
    """The option letter of a reply, read as ``style`` reads it (waymoqa: its ``parse_choice``, which may name
    a letter past the options, as the official script scores it)."""
    if style == "waymoqa":
        from admemo.portability.waymoqa_official import CHOICE_LETTERS, parse_choice
        i = parse_choice(reply, n_options)
        return None if i is None else CHOICE_LETTERS[i]
    return extract_letter(reply, n_options)


class Answerer:
    """Base: subclasses implement :meth:`answer`; :meth:`answer_many` answers a list in order."""

    name = "answerer"

    def answer(self, frames: np.ndarray | None, memory: list[str | None] | None, question: str, options=None) -> Answer:
        raise NotImplementedError

    def answer_many(self, items: list[tuple]) -> list[Answer]:
        """items: (frames, memory, question, options) tuples."""
        return [self.answer(*it) for it in items]


class RuleReader(Answerer):
    """The rule-based memory reader (ceiling); frames are ignored, memory None abstains. All-way arrival questions
    are read by :func:`admemo.curation.reading.read_answer`, general-driving ones (recognised by their templates) by the
    curation's verifier (:func:`admemo.curation.reading.read_option`: the first option the memory makes true)."""

    name = "rule"

    def answer(self, frames, memory, question, options=None) -> Answer:
        from admemo.curation.graph.question_kinds import kind_of_question
        from admemo.curation.reading import read_answer, read_option
        if options is None:
            return Answer(None, "", "", "the rule reader answers multiple-choice questions only")
        if memory is None:
            return Answer(None, "", "", "no memory: the rule reader abstains")
        kind = kind_of_question(question)
        if kind is not None:
            i = read_option(list(memory), SimpleNamespace(question=question, options=tuple(options)), kind)
            if i < 0:
                return Answer(None, "", "", "abstained (no option holds in the memory)")
            return Answer(MCQ.letter(i), options[i], f"Answer: {MCQ.letter(i)}")
        try:
            i = read_answer(list(memory), SimpleNamespace(question=question, options=tuple(options)))
        except ValueError as e:  # not an all-way-stop arrival question
            return Answer(None, "", "", f"rule reader: {e}")
        if i < 0:
            return Answer(None, "", "", "abstained (an asked vehicle never 'arrives' in the memory)")
        return Answer(MCQ.letter(i), options[i], f"Answer: {MCQ.letter(i)}")


class TextAnswerer(Answerer):
    """An admemo policy in VQA mode with no image: it sees only memory and question.

    policy: a loaded admemo model (e.g. ``load_policy(dir)``); its ``agent_spec`` gives the prompt
    format (default: the spec for its bins). With memory None the prompt has no memory block
    (mode ``none``); otherwise the last ``window`` entries (mode ``ours``). A reply is scored as ``admemo eval``
    scores it (:func:`admemo.agent.prompts.answer_choice`): a decision-graph answer by the option it restates word for
    word, else by its letter; an all-way answer by its letter."""

    name = "text"

    def __init__(self, policy, window: int | None = None, temperature: float = 0.0, max_new_tokens: int = 128, seed: int = 0):
        import torch

        from admemo.agent.spec import AgentSpec
        c = policy.config
        base = getattr(policy, "agent_spec", None) or AgentSpec.for_bins(c.n_bins, c.traj_stride, c.hist_stride)
        self.policy, self.spec = policy.eval(), base.replace(window=base.window if window is None else window)
        self.temperature, self.max_new = temperature, max_new_tokens
        self.gen = torch.Generator().manual_seed(seed)

    def prompt(self, memory, question, options):
        from admemo.agent.prompts import build_vqa
        from admemo.models.base import PromptInput
        spec = self.spec.replace(memory_mode=MemoryMode.none if memory is None else MemoryMode.ours)
        p = build_vqa(spec, np.zeros((0, 1, 1, 3), np.uint8), [] if memory is None else list(memory), question, options)
        return PromptInput(p.text, None)

    def answer(self, frames, memory, question, options=None) -> Answer:
        return self.answer_many([(frames, memory, question, options)])[0]

    def answer_many(self, items: list[tuple], batch: int = 32) -> list[Answer]:
        """Batched generation (frames are ignored)."""
        from admemo.agent.grammar import ANS_END, parse_answer
        from admemo.agent.prompts import answer_choice
        if any(it[3] is None for it in items):
            raise ValueError("the text answerer answers multiple-choice questions only (options=None given)")
        out: list[Answer] = []
        for b in range(0, len(items), batch):
            chunk = items[b:b + batch]
            gens = self.policy.generate([self.prompt(m, q, o) for _, m, q, o in chunk], self.temperature, 1.0,
                                        self.max_new, (ANS_END,), self.gen)
            for (_, _, question, options), g in zip(chunk, gens):
                i = answer_choice(g.text, question, options).chosen
                if i >= 0:
                    out.append(Answer(MCQ.letter(i), options[i], g.text))
                else:
                    p = parse_answer(g.text, len(options))
                    out.append(Answer(None, "", g.text, f"no parseable answer (status {p.status.get('answer')})"))
        return out


class HFAnswerer(Answerer):
    """A local Hugging Face VLM directory (Qwen-VL family: what :class:`HFVLA` loads) answering
    :func:`answer_prompt` with the final frame(s)."""

    name = "hf"

    def __init__(self, path, max_new_tokens: int = 64, window: int = WINDOW, dtype="auto", style: str = "admemo",
                 system: str | None = None):
        from admemo.models.hf.modeling_hf import HFVLA
        self.vlm = HFVLA.from_base(path, n_bins=0, dtype=dtype).eval()
        self.max_new, self.window, self.style, self.system = max_new_tokens, window, style, system

    def answer(self, frames, memory, question, options=None) -> Answer:
        from admemo.agent.grammar import IMAGE
        from admemo.models.base import PromptInput
        frames = None if frames is None else np.asarray(frames)
        frames = frames[None] if frames is not None and frames.ndim == 3 else frames
        text = (IMAGE * len(frames) if frames is not None else "") + "\n" + answer_prompt(memory, question, options,
                                                                                          self.window, self.style)
        tok = self.vlm.tokenizer
        if getattr(tok, "chat_template", None):
            msgs = ([{"role": "system", "content": self.system}] if self.system else []) + [{"role": "user", "content": text}]
            text = tok.apply_chat_template(msgs, tokenize=False, add_generation_prompt=True)
        elif self.system:
            text = self.system + "\n" + text
        out = self.vlm.generate([PromptInput(text, frames)], 0.0, 1.0, self.max_new)[0]
        reply = out.text.replace(tok.eos_token or "\0", "").strip()
        if options is None:
            return Answer(None, reply, out.text)
        letter = reply_letter(reply, len(options), self.style)
        return Answer(letter, reply, out.text, None if letter else "no option letter in the reply")
