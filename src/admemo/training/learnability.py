"""VQA learnability check: can the model learn to read memory at all?

The same model (same tokenizer, same initial weights: a new tiny VLA, or the saved model ``init``
such as the text-pretrained one of :mod:`admemo.training.pretrain`; same batch order, same step budget) is
trained twice on the VQA samples of the SFT split only: once with the **reference memory** in the
prompt and once with **no memory**. Both answer the questions of the evaluation split (greedy
decoding by default: one answer per clip), and the paired clip bootstrap gives the difference of
their MCQ accuracies. The check passes when reference memory is clearly above no memory: the
lower end of the paired 95% CI of ``acc(reference) - acc(none)`` is above ``min_gain`` **and** the
lower end of the reference row's own 95% CI is above chance (the mean over questions of
#correct options / #options), so that a no-memory model that fails to decode cannot make a
guessing reference model pass.

A failed check means that the memory text, the tokenizer or the backbone cannot carry the answer
at this budget, so the paper's memory rows (Table 1) cannot show anything; ``admemo reproduce``
runs it as a stage before the full tables and says so. Also reported: the rule-based reader on the
same prompts' reference memory (the ceiling the window allows, :mod:`admemo.eval.memory`) and the
share of answers that decoded. Not in the paper.
"""

from __future__ import annotations

import itertools
import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
from transformers import get_cosine_with_min_lr_schedule_with_warmup

from admemo import blocks
from admemo.agent.grammar import parse_answer
from admemo.agent.memory import MemoryMode, prompt_memory
from admemo.agent.prompts import STOP, AgentSpec, ClipFrames, answer_choice, answer_target, vqa_prompt
from admemo.curation.reading import read_answer, read_option
from admemo.metrics.bootstrap import bootstrap_cis, paired_bootstrap
from admemo.schema.clip import world_of
from admemo.schema.io import read_clips
from admemo.atomic import write_json
from admemo.blocks import Optim, RunIO, Sampling, Schedule
from admemo.training.sft import SFTConfig, build_model, spec_for


@dataclass
class LearnabilityConfig:
    """Two VQA-only trainings (reference memory vs none) with the same budget, then MCQ accuracy."""

    io: RunIO = field(default_factory=RunIO)
    """Reads DATA (trains on the first MAX_CLIPS clips of sft.parquet, answers ``eval_split``); writes
    ``learnability.json`` into OUT (optional)."""
    steps: int = 300
    """Optimiser steps per training (the budget)."""
    batch_size: int = 16
    optim: Optim = field(default_factory=lambda: Optim(lr=2e-3))
    """AdamW of both trainings."""
    schedule: Schedule = field(default_factory=lambda: Schedule(warmup_steps=20, min_lr_factor=0.1))
    """Cosine schedule with linear warm-up of both trainings."""
    window: int = 30
    """Memory horizon T (entries) of the reference-memory prompts."""
    eval_split: str = "test"
    eval_clips: int | None = None
    sampling: Sampling = field(default_factory=lambda: Sampling(temperature=0.0, top_p=1.0, max_new_tokens=128))
    """Answer decoding; temperature 0 = greedy (one deterministic answer per clip)."""
    eval_batch: int = 32
    min_gain: float = 0.0
    """Pass when the paired CI's lower end of acc(reference) - acc(none) is above this (and reference beats chance)."""
    n_boot: int = 1000
    tiny: dict[str, int] = field(default_factory=dict)
    """TinyVLAConfig overrides (the same for both trainings; ignored with ``init``)."""
    init: Path | None = None
    """Start both trainings from this saved model (e.g. ``admemo train text``'s OUT/model) instead of a
    new tiny VLA, so the check measures the real recipe (pretrained backbone + VQA)."""
    question: str | None = None
    """Decision-graph data: the verified question each clip is asked, in training and evaluation (``easy``, ``hard`` or
    a kind, :func:`admemo.curation.graph.select_question`; clips without one are left out). None: each clip's ``mcq``."""
    train_question: str | None = None
    """The question of the training clips when it differs from ``question`` (e.g. train ``easy``, test ``hard``)."""

    def run(self) -> dict:
        return vqa_learnability(self)


def _vqa_samples(spec: AgentSpec, clips) -> list[tuple]:
    """(prompt, target text) of every clip's VQA sample, memory as ``prompt_memory`` decides for ``spec``."""
    out = []
    for clip in clips:
        if clip.mcq is None:
            continue
        frames = ClipFrames(clip)
        out.append((vqa_prompt(spec, clip, frames, prompt_memory(spec, clip, len(clip.keyframes))), answer_target(clip)))
    return out


def _build(cfg: LearnabilityConfig, clips):
    torch.manual_seed(cfg.io.seed)
    return build_model(SFTConfig(window=cfg.window, tiny=dict(cfg.tiny), init=cfg.init), clips)


def train_vqa(cfg: LearnabilityConfig, model, samples: list[tuple]) -> list[float]:
    """``cfg.steps`` AdamW steps of per-token NLL on the VQA answers; returns the loss per step."""
    opt = torch.optim.AdamW(model.parameters(), lr=cfg.optim.lr, weight_decay=cfg.optim.weight_decay, betas=(0.9, 0.95))
    sched = get_cosine_with_min_lr_schedule_with_warmup(opt, cfg.schedule.warmup_steps, cfg.steps, min_lr_rate=cfg.schedule.min_lr_factor)
    targets = [model.encode_response(t) for _, t in samples]
    bs = min(cfg.batch_size, len(samples))
    per_epoch = max(1, len(samples) // bs)
    losses = []
    model.train()
    for step in range(cfg.steps):
        epoch, b = divmod(step, per_epoch)
        order = np.random.default_rng([cfg.io.seed, epoch]).permutation(len(samples))[b * bs:(b + 1) * bs]
        logp, mask = model([samples[i][0] for i in order], [targets[i] for i in order])
        loss = -(logp * mask).sum() / mask.sum().clamp(min=1)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), cfg.optim.grad_clip)
        opt.step()
        sched.step()
        losses.append(float(loss.detach()))
    model.eval()
    return losses


@torch.no_grad()
def answer(cfg: LearnabilityConfig, model, clips, spec: AgentSpec, letter: bool = False) -> tuple[np.ndarray, ...]:
    """Per clip: is the model's answer correct (C,) and did it decode (C,); with ``letter`` also whether the letter
    after ``Answer:`` alone is correct (C,). The scored answer of :func:`admemo.agent.prompts.answer_choice`
    (decision-graph questions: the restated option, else the letter)."""
    samples = _vqa_samples(spec, clips)
    qs = [c.mcq for c in clips if c.mcq is not None]
    gen = torch.Generator().manual_seed(cfg.io.seed)
    right, ok, by_letter = [], [], []
    for b0 in range(0, len(samples), cfg.eval_batch):
        outs = model.generate([p for p, _ in samples[b0:b0 + cfg.eval_batch]], cfg.sampling.temperature,
                              cfg.sampling.top_p, cfg.sampling.max_new_tokens, STOP["vqa"], gen)
        for q, o in zip(qs[b0:b0 + cfg.eval_batch], outs):
            p = parse_answer(o.text, len(q.options))
            ch = answer_choice(o.text, q.question, q.options)
            right.append(ch.chosen in q.correct), ok.append(p.ok("answer")), by_letter.append(ch.letter in q.correct)
    out = (np.array(right, float), np.array(ok, float))
    return out + (np.array(by_letter, float),) if letter else out


def _asked(clips, which: str | None) -> list:
    """The clips with a question: ``which`` selects a decision-graph clip's verified question (clips without one left out)."""
    if which is None:
        return [c for c in clips if c.mcq is not None]
    from admemo.curation.graph import CurationSkip, select_question
    out = []
    for c in clips:
        try:
            out.append(select_question(c, which))
        except CurationSkip:
            pass
    return out


def _reader_accuracy(spec: AgentSpec, clips) -> float:
    """The rule-based reader on the reference memory (all-way arrival questions), or the decision-graph verifier
    (:func:`admemo.curation.graph.questions.option_holds`: each option's truth from the memory alone) on general
    clips: the ceiling the memory window allows; NaN when neither applies."""
    if all(world_of(c) == "allway" for c in clips):
        return float(np.mean([read_answer(prompt_memory(spec, c, len(c.keyframes)), c.mcq) in c.mcq.correct for c in clips]))
    return _verifier_accuracy(spec, clips)


def _verifier_accuracy(spec, clips) -> float:
    """Share of ``clips`` whose question the reader answers right from the curated memory a ``spec`` prompt shows."""
    ref = spec.replace(memory_mode=MemoryMode.reference, reference_kind="memory")
    right = [read_option(prompt_memory(ref, c, len(c.keyframes)), c.mcq, c.meta["question_kind"]) in c.mcq.correct
             for c in clips]
    return float(np.mean(right)) if right else float("nan")


def vqa_learnability(cfg: LearnabilityConfig) -> dict:
    """Train with reference memory and with none; MCQ accuracy of both, their paired difference, pass/fail."""
    train_q = cfg.train_question or cfg.question
    on_invalid = "skip" if cfg.io.skip_invalid else "raise"
    train = _asked(itertools.islice(read_clips(cfg.io.data / "sft.parquet", on_invalid=on_invalid), cfg.io.max_clips),
                   train_q)
    test = _asked(itertools.islice(read_clips(cfg.io.data / f"{cfg.eval_split}.parquet", on_invalid=on_invalid),
                                   cfg.eval_clips), cfg.question)
    if not train or not test:
        raise ValueError(f"learnability check needs SFT and {cfg.eval_split} clips with questions in {cfg.io.data}")
    rows, t0 = {}, time.perf_counter()
    for mode in (MemoryMode.reference, MemoryMode.none):
        model = _build(cfg, train)
        spec = spec_for(model, mode, cfg.window, "memory")
        losses = train_vqa(cfg, model, _vqa_samples(spec, train))
        right, ok, by_letter = answer(cfg, model, test, spec, letter=True)
        rows[mode.value] = dict(right=right, ok=ok, letter=by_letter, losses=losses)
    ones = np.ones(len(test))
    ref, none = (rows["reference"]["right"], ones), (rows["none"]["right"], ones)
    d = paired_bootstrap(ref, none, cfg.n_boot, cfg.io.seed)
    cis = bootstrap_cis({"reference": ref, "none": none}, cfg.n_boot, cfg.io.seed)
    ref_spec = spec_for(model, MemoryMode.reference, cfg.window, "memory")
    reader = _reader_accuracy(ref_spec, test)
    chance = float(np.mean([len(c.mcq.correct) / len(c.mcq.options) for c in test]))
    above_chance = bool(math.isfinite(cis["reference"][0]) and cis["reference"][0] > chance)
    passed = bool(math.isfinite(d.ci[0]) and d.ci[0] > cfg.min_gain and above_chance)
    report = {
        "passed": passed,
        "mcq_acc": {m: float(rows[m]["right"].mean()) for m in rows},
        "mcq_acc_letter": {m: float(rows[m]["letter"].mean()) for m in rows},
        "ci95": {m: list(cis[m]) for m in rows},
        "difference": d.to_dict(),
        "decode_rate": {m: float(rows[m]["ok"].mean()) for m in rows},
        "final_loss": {m: float(np.mean(rows[m]["losses"][-10:])) for m in rows},
        "chance_acc": chance,
        "reference_above_chance": above_chance,
        "reader_acc_reference": float(reader),
        "train_clips": len(train), "eval_clips": len(test), "seconds": time.perf_counter() - t0,
        "question": cfg.question, "train_question": train_q,
        "config": {k: (str(v) if isinstance(v, Path) else v) for k, v in blocks.leaves(cfg).items()},
        "verdict": (f"{'PASS' if passed else 'FAIL'}: MCQ {100 * rows['reference']['right'].mean():.1f}% with reference "
                    f"memory vs {100 * rows['none']['right'].mean():.1f}% without (paired 95% CI of the difference "
                    f"[{100 * d.ci[0]:+.1f}, {100 * d.ci[1]:+.1f}] pp; chance {100 * chance:.1f}%)"
                    + ("" if passed else "; the model does not clearly read memory at this budget, so the memory rows "
                       "cannot show a memory effect")),
    }
    if cfg.io.out is not None:
        Path(cfg.io.out).mkdir(parents=True, exist_ok=True)
        write_json(Path(cfg.io.out) / "learnability.json", report)
    return report
