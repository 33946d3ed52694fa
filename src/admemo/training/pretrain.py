"""Text-only pretraining of the tiny VLA on generated memory / question / answer text (docs/design.md 8b).

The paper's backbone arrives pretrained; the tiny VLA starts from random weights and, trained on the
one VQA question per clip of a small dataset, does not learn to read arrival order from memory
(H5b's learnability check: reference memory 30% vs no memory 25%). This stage gives it that skill
offline and cheaply: no images, no rendering, samples generated in bulk.

Samples: synthetic all-way-stop episodes written by the curation's own code (ONE grammar):
:class:`~admemo.curation.allway.VehicleEvents` -> :func:`~admemo.curation.allway.state_at` per 0.4 s
keyframe interval -> :func:`~admemo.curation.memory.format_entry` (memory entries),
:func:`~admemo.curation.allway.arrival_mcq` (question, shuffled options, rationale, answer) and
:func:`~admemo.curation.allway.cot_text` (driving CoT, tokenizer corpus only). Each episode has the ego
and 1-3 vehicles whose arrival is within 3 s of the ego's (the asked ones; two-car questions with
probability ``two_car``) plus, with probability ``distractor``, one vehicle that is not asked about.
Prompts are the VQA prompt of :func:`admemo.agent.prompts.build_vqa` with no frames (text only; the real
prompt has its ``<|image|>`` tokens in front) and memory mode ``reference``; the target is the same
``<|answer_start|> rationale Answer: X <|answer_end|>`` that SFT trains on. Every batch is freshly drawn
(seeded by (seed, step): new option orders, so option-shuffle augmentation is built in, and resume is
exact without storing data).

Memory writing (``memory_writing``, a share of each batch): the driving prompt without frames (an empty
past-trajectory block) whose memory block holds a generated episode's entries before keyframe k, with that
keyframe's CoT and memory entry as target (:func:`drive_text_sample`). It teaches the writer's text prior:
carry every vehicle over with its name, states in their order. Measured (docs/design.md 8b): 1500 steps at 0.5
write 70.2% of the states right at held-out keyframes (the copy-the-previous-entry rule: 66.7%) and answer 75% of
the questions; before ~1000 steps names are not copied.

Curriculum: the first ``curriculum`` fraction of the steps uses short episodes (``short_keyframes``
entries at most, two-car questions only, no distractor); the rest uses ``keyframes`` = (min, max)
entries per episode and the full question mix with distractors.

Measured (docs/design.md 8b; hidden 96 / 3 layers, window 20, batch 16, held-out full-mix questions, chance 32.7%):
since the rationale restates the chosen option's text (:func:`~admemo.curation.allway.arrival_mcq`), the letter
is a copy and is learned with the rationale: 1200 steps with ``curriculum`` 0.5 reach 68.5% (two-car 77.5%),
800 steps with 0.9 reach 39%; before that change, 2000 steps with 0.9 reached 52%. Earlier measurement
(tiny decoder hidden 64 / 3 layers, batch 16, one CPU core, the old rationale): the rationale (copying both
ages, the relation) is learned in ~800 steps, the answer letter (which shuffled option states the
relation) only after ~1400-2100 steps; before that the loss is ~0.05 and accuracy is at chance. A
model trained ~2100 steps on short two-car episodes answers 95.5% of held-out generated two-car
questions and 53% of REAL curated clips' VQA prompts (text only) vs 26% for a model trained without
memory (1020 steps; without memory only answer priors can be learned) (paired diff +27 pp, 95% CI
[+15, +40], chance 32%); multi-car questions stay near 0 at that budget.

The tokenizer is trained here on the generated VQA text AND on driving text (memory blocks, CoT, the
driving / memory-writing prompt words) of longer generated episodes (up to ``CORPUS_KEYFRAMES``), so ``admemo train sft --init OUT/model``
finds every word of the SFT data as whole pieces (any other text still encodes, character by
character: the alphabet is complete). The model is a fresh :class:`TinyVLA` (``tiny`` overrides as in
SFT); its vision encoder is untouched by this stage.

Output: ``OUT/model`` (a tiny model directory that ``admemo train sft --init`` and
``learnability --init`` start from), ``OUT/checkpoint`` (resume), ``OUT/metrics.csv``,
``OUT/pretrain_config.json`` and ``OUT/pretrain_report.json`` (greedy MCQ accuracy on held-out
generated questions). Not in the paper.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal, Optional

import numpy as np
import torch
from transformers import get_cosine_with_min_lr_schedule_with_warmup

from admemo import runid
from admemo.agent.grammar import TRAJ_START, parse_driving, render_driving, render_memory_block
from admemo.agent.memory import MemoryMode
from admemo.agent.prompts import STOP, AgentSpec, answer_choice, build_vqa, driving_text, mcq_target
from admemo.atomic import write_json
from admemo.blocks import Optim, Schedule
from admemo.configfile import config_to_dict, save_config
from admemo.curation.allway import VehicleEvents, arrival_mcq, cot_text, state_at
from admemo.curation.memory import EGO, ROLES, entry_age_s, format_entry, vehicle_name
from admemo.models.base import PromptInput
from admemo.schema.clip import MCQ
from admemo.training.guards import check_finite, check_weights
from admemo.training.common import (MetricLogger, find_checkpoint, load_trainer_state, save_checkpoint,
                                    seed_everything, set_rng_state)

log = logging.getLogger(__name__)

STEP_S = 0.4
"""Keyframe spacing of the generated episodes (s), as the curation's memory entries."""
CORPUS_KEYFRAMES = 40
"""Longest episodes of the tokenizer corpus (s = 16 s): long enough that every CoT sentence and age occurs."""
_NO_FRAMES = np.zeros((0, 1, 1, 3), np.uint8)


@dataclass
class PretrainConfig:
    """``admemo train text``: text-only pretraining of the tiny VLA to read memory (generated VQA text)."""

    out: Path = Path("runs/text")
    """Run directory: checkpoint/, metrics.csv, pretrain_config.json, pretrain_report.json and model/."""
    steps: int = 1200
    """Optimiser steps. Measured (hidden 96, batch 16, curriculum 0.5): 68.5% on held-out generated questions
    after 1200 steps (module docstring)."""
    batch_size: int = 16
    """Generated samples per step."""
    optim: Optim = field(default_factory=lambda: Optim(lr=3e-3))
    """AdamW."""
    schedule: Schedule = field(default_factory=lambda: Schedule(warmup_steps=30, min_lr_factor=0.1))
    """Cosine schedule with linear warm-up (transformers')."""
    window: int = 30
    """Memory horizon T (entries) of the generated prompts (use the SFT window)."""
    keyframes: tuple[int, int] = (6, 20)
    """Entries per generated episode (min, max), after the curriculum."""
    keyframes_general: tuple[int, int] = (8, 30)
    """The same for the general world (its clips have 18-30 keyframes) and the general SFT rehearsal."""
    curriculum: float = 0.5
    """Fraction of the steps on short two-car episodes first (0 = none)."""
    short_keyframes: int = 10
    """Most entries per episode during the curriculum."""
    two_car: float = 0.8
    """Share of two-car questions (the rest: 3 or 4 vehicles)."""
    distractor: float = 0.3
    """Probability of one extra vehicle in memory that the question does not ask about."""
    memory_writing: float = 0.0
    """Share of each batch that is text-only memory writing (:func:`drive_text_sample`): the driving prompt's
    memory block before a keyframe and, as target, that keyframe's CoT and memory entry. Teaches the writer's
    text prior (carry every vehicle over, states in their order) before SFT adds what the frames show."""
    corpus_episodes: int = 2000
    """Generated episodes whose VQA and driving text train the tokenizer."""
    eval_questions: int = 200
    """Held-out generated questions answered greedily at the end (0 = skip)."""
    save_every: int = 200
    """Checkpoint every N steps (and at the end)."""
    stop_after: int | None = None
    """Leave after this many steps with a checkpoint, as if killed (the schedule keeps its full length)."""
    resume: bool = False
    """Continue from OUT/checkpoint (exactly: same batches, RNG and schedule)."""
    seed: int = 0
    """Seed of the model init and of the generated samples."""
    tiny: dict[str, int] = field(default_factory=dict)
    """Overrides of the tiny model's config (TinyVLAConfig fields); use the same ones as SFT."""
    world: Literal["allway", "general"] = "allway"
    """Which world's text: all-way-stop episodes (arrival-order questions; this module) or general-driving ones
    (:mod:`admemo.training.text_general`: the decision-graph grammar, merged memory, easy and hard questions, text-only
    memory writing). ``curriculum`` / ``short_keyframes`` / ``keyframes`` / ``memory_writing`` apply to both;
    ``two_car`` / ``distractor`` to the all-way stop only."""
    hard: float = 0.5
    """General world: share of the VQA samples asking a hard question (past-anchor / multi-hop), the rest easy."""
    data: Optional[Path] = None
    """A dataset directory whose SFT split's text (driving targets, memory blocks, questions: what SFT will train on)
    joins the tokenizer corpus, so that every word of it is a whole piece (the general world's CoT and prompts are
    not generated here). Never the evaluation splits."""

    def __post_init__(self):
        from admemo import checks
        checks.at_least(self, 1, "steps", "batch_size", "window", "save_every", "stop_after", "corpus_episodes")
        checks.at_least(self, 2, "short_keyframes")
        checks.at_least(self, 0, "eval_questions")
        checks.unit_closed(self, "curriculum", "two_car", "distractor", "memory_writing", "hard")
        checks.seeds(self, "seed")
        checks.out_dir(self, "out")
        for name in ("keyframes", "keyframes_general"):
            lo, hi = getattr(self, name)
            if not 2 <= lo <= hi:
                checks.fail(self, name, "two integers 2 <= min <= max", getattr(self, name))

    def run(self) -> Path:
        return pretrain_text(self)


# -- generated episodes ------------------------------------------------------------------------
@dataclass(frozen=True)
class Episode:
    """One generated all-way-stop episode: memory entries (oldest first), CoT per keyframe, the question."""

    entries: list[str]
    cots: list[str]
    mcq: MCQ


def synthetic_episode(rng: np.random.Generator, n_keyframes: int, two_car: float = 0.8,
                      distractor: float = 0.3) -> Episode | None:
    """Draw one episode (None when the draw has no askable question; draw again).

    Keyframe i is at t_i = 1.6 + 0.4 i s; its entry describes (t_i - 0.4, t_i] (``state_at``). The ego
    arrives uniformly inside the entries' intervals, each asked vehicle within +-3 s of it, and every vehicle
    appears 1-6 s before its arrival, waits 0.5-6 s and leaves 0.5-4 s after going.
    """
    kt = [1.6 + STEP_S * i for i in range(n_keyframes)]
    n_other = 1 if rng.random() < two_car else int(rng.choice([2, 3], p=[0.75, 0.25]))
    t_ego = rng.uniform(kt[0] - STEP_S + 0.05, kt[-1])  # inside (t_0 - 0.4, t_last]: an 'arrives' entry
    vs = [VehicleEvents(EGO, t_ego, t_ego + rng.uniform(1.0, 6.0), False, 0.0, 1e9)]
    n_extra = int(rng.random() < distractor)
    roles = [str(r) for r in rng.choice(ROLES[:3], n_other + n_extra, replace=True)]
    count = {r: roles.count(r) for r in roles}
    seen: dict[str, int] = {}
    asked = []
    for j, role in enumerate(roles):
        seen[role] = seen.get(role, 0) + 1
        name = vehicle_name(role, seen[role] if count[role] > 1 else None)
        if j < n_other:
            arrive = t_ego + rng.uniform(-3.0, 3.0)
            asked.append(name)
        else:
            arrive = rng.uniform(kt[0], kt[-1] - 0.2)
        go = arrive + rng.uniform(0.5, 6.0)
        vs.append(VehicleEvents(name, arrive, go, False, arrive - rng.uniform(1.0, 6.0), go + rng.uniform(0.5, 4.0)))
    states = [{v.name: s for v in vs if (s := state_at(v, t - STEP_S, t)) is not None} for t in kt]
    ages = {name: entry_age_s(n_keyframes - i, STEP_S) for i, st in enumerate(states)
            for name, s in st.items() if s == 2}
    names = [EGO] + [n for n in asked if n in ages]
    if EGO not in ages or len(names) < 2:
        return None
    mcq = arrival_mcq(names, ages, rng)
    if len(mcq.correct) == len(mcq.options):
        return None
    return Episode([format_entry(s) for s in states], [cot_text(vs, t, t - STEP_S) for t in kt], mcq)


def draw_episode(rng: np.random.Generator, keyframes: tuple[int, int], two_car: float, distractor: float) -> Episode:
    while True:
        ep = synthetic_episode(rng, int(rng.integers(keyframes[0], keyframes[1] + 1)), two_car, distractor)
        if ep is not None:
            return ep


def vqa_text_sample(spec: AgentSpec, ep: Episode) -> tuple[PromptInput, str]:
    """(text-only VQA prompt, answer target) exactly as SFT builds them from a curated clip."""
    q = ep.mcq
    prompt = build_vqa(spec, _NO_FRAMES, ep.entries, q.question, q.options)
    target = mcq_target(q)
    return PromptInput(prompt.text, None), target


def drive_text_sample(spec: AgentSpec, ep: Episode, k: int) -> tuple[PromptInput, str]:
    """(text-only driving prompt at keyframe ``k``, its CoT + memory target) of a generated episode.

    The prompt is the driving prompt of :func:`admemo.agent.prompts.build_driving` without frames and with an
    empty past-trajectory block (the generated episodes have no geometry); its memory block holds the entries
    of keyframes 0..k-1. The target is the driving response up to its memory block's end marker (SFT's target
    without the trajectory, which text cannot give)."""
    if not 0 <= k < len(ep.entries):
        raise ValueError(f"keyframe {k} outside the episode's 0..{len(ep.entries) - 1}")
    return PromptInput(driving_text(spec, 0, [], ep.entries[:k]), None), render_driving(ep.cots[k], ep.entries[k], []).split(TRAJ_START)[0]


def batch_for_step(cfg: PretrainConfig, spec: AgentSpec, step: int) -> list[tuple[PromptInput, str]]:
    """The samples of optimiser step ``step`` (0-based): a pure function of (seed, step). The first
    ``round(memory_writing * batch_size)`` are memory writing (a random keyframe of a fresh episode), the
    rest VQA."""
    rng = np.random.default_rng([cfg.seed, 1, step])
    n_write = int(round(cfg.memory_writing * cfg.batch_size))
    if cfg.world == "general":
        from admemo.training.text_general import general_batch
        short = step < cfg.curriculum * cfg.steps
        kf = (4, cfg.short_keyframes) if short else tuple(cfg.keyframes_general)
        return general_batch(rng, spec, cfg.batch_size, n_write, kf, cfg.hard)
    if step < cfg.curriculum * cfg.steps:
        kf, two, extra = (2, cfg.short_keyframes), 1.0, 0.0
    else:
        kf, two, extra = tuple(cfg.keyframes), cfg.two_car, cfg.distractor
    out = []
    for i in range(cfg.batch_size):
        ep = draw_episode(rng, kf, two, extra)
        out.append(drive_text_sample(spec, ep, int(rng.integers(len(ep.entries)))) if i < n_write
                   else vqa_text_sample(spec, ep))
    return out


def text_corpus(spec: AgentSpec, n_episodes: int, cfg: PretrainConfig):
    """Texts for the tokenizer: VQA prompts + targets and the driving text of generated episodes (of
    ``cfg.world``), then the SFT split's text of ``cfg.data`` when given."""
    if cfg.data is not None:
        yield from _data_corpus(spec, cfg)
    if cfg.world == "general":
        from admemo.training.text_general import corpus
        yield from corpus(spec, n_episodes, cfg.seed, tuple(cfg.keyframes_general))
        return
    rng = np.random.default_rng([cfg.seed, 2])
    long = (cfg.keyframes[0], max(cfg.keyframes[1], CORPUS_KEYFRAMES))  # every phase of a crossing, every age stamp
    for _ in range(n_episodes):
        ep = draw_episode(rng, long, cfg.two_car, cfg.distractor)
        p, t = vqa_text_sample(spec, ep)
        yield p.text
        yield t
        for k in range(1, len(ep.entries) + 1, 4):  # driving targets and memory blocks (memory and CoT kinds)
            yield render_driving(ep.cots[k - 1], ep.entries[k - 1], [])
            yield "Memory:\n" + render_memory_block(ep.entries[:k], window=spec.window)
            yield "Memory:\n" + render_memory_block(ep.cots[:k], window=spec.window)
        yield "Drive.\nWrite memory.\n"


def _data_corpus(spec: AgentSpec, cfg: PretrainConfig):
    """The SFT split's texts (:func:`admemo.training.samples.corpus`, memory and CoT kinds)."""
    from admemo.schema.io import read_clips
    from admemo.training.samples import corpus
    clips = list(read_clips(Path(cfg.data) / "sft.parquet"))
    yield from corpus([spec.replace(memory_mode=m) for m in (MemoryMode.ours, MemoryMode.cot)], clips)


# -- model, training, evaluation ---------------------------------------------------------------
def build_text_model(cfg: PretrainConfig):
    """A fresh tiny VLA whose tokenizer is trained on :func:`text_corpus`."""
    from admemo.models.tiny.configuration_tiny import TinyVLAConfig
    from admemo.models.tiny.modeling_tiny import TinyVLA
    from admemo.models.tiny.tokenizer import TextCodec, build_tokenizer
    tc = TinyVLAConfig(**cfg.tiny)
    spec = AgentSpec.for_bins(tc.n_bins, tc.traj_stride, tc.hist_stride, MemoryMode.reference, cfg.window)
    tok = build_tokenizer(text_corpus(spec, cfg.corpus_episodes, cfg), tc.n_bins)
    return TinyVLA(tc, TextCodec(tok, tc.n_bins))


def text_spec(model, window: int) -> AgentSpec:
    c = model.config
    return AgentSpec.for_bins(c.n_bins, c.traj_stride, c.hist_stride, MemoryMode.reference, window)


@torch.no_grad()
def answer_accuracy(model, samples: list[tuple[PromptInput, str, MCQ]], batch: int = 50,
                    max_new_tokens: int = 64) -> np.ndarray:
    """(N,) 1.0 where the greedy answer is a correct option (0.0: wrong or not decoded); the scored answer of
    :func:`admemo.agent.prompts.answer_choice` (decision-graph questions: the restated option, else the letter)."""
    right = []
    for b0 in range(0, len(samples), batch):
        chunk = samples[b0:b0 + batch]
        outs = model.generate([p for p, _, _ in chunk], 0.0, 1.0, max_new_tokens, STOP["vqa"])
        for (_, _, q), o in zip(chunk, outs):
            right.append(float(answer_choice(o.text, q.question, q.options).chosen in q.correct))
    return np.array(right)


@torch.no_grad()
def writing_fidelity(model, spec: AgentSpec, episodes: list[Episode], batch: int = 50) -> dict[str, float]:
    """Greedy text-only memory writing at the last keyframe of each episode (the earlier entries in the prompt):
    ``{"memory_fidelity", "memory_exact"}`` as :func:`admemo.curation.reading.entry_fidelity` counts them, and the
    same two for the rule that copies the previous entry (``copy_*``), the baseline a text-only writer can beat
    only through the states' order."""
    from admemo.curation.reading import entry_fidelity
    mine, copy = [], []
    for b0 in range(0, len(episodes), batch):
        chunk = episodes[b0:b0 + batch]
        outs = model.generate([drive_text_sample(spec, ep, len(ep.entries) - 1)[0] for ep in chunk], 0.0, 1.0, 64,
                              STOP["memwrite"])
        for ep, o in zip(chunk, outs):
            mem = parse_driving(o.text, 1, 1).memory
            mine.append(entry_fidelity(mem, ep.entries[-1]))
            copy.append(entry_fidelity(ep.entries[-2], ep.entries[-1]))
    out = {}
    for tag, f in (("", mine), ("copy_", copy)):
        out[f"{tag}memory_fidelity"] = sum(x.state_match for x in f) / max(1, sum(x.states for x in f))
        out[f"{tag}memory_exact"] = float(np.mean([x.exact for x in f]))
    return out


def heldout(cfg: PretrainConfig, spec: AgentSpec, n: int) -> list[tuple[PromptInput, str, MCQ]]:
    rng = np.random.default_rng([cfg.seed, 3])
    eps = [draw_episode(rng, tuple(cfg.keyframes), cfg.two_car, cfg.distractor) for _ in range(n)]
    return [(*vqa_text_sample(spec, ep), ep.mcq) for ep in eps]


@runid.guarded("train text", ignore=("out", "resume", "stop_after", "save_every", "eval_questions"))
def pretrain_text(cfg: PretrainConfig) -> Path:
    seed_everything(cfg.seed)
    cfg.out.mkdir(parents=True, exist_ok=True)
    ckpt = find_checkpoint(cfg.out) if cfg.resume else None
    if ckpt is not None:
        from admemo.models.loading import load_policy
        model = load_policy(ckpt)
    else:
        torch.manual_seed(cfg.seed)
        model = build_text_model(cfg)
    spec = text_spec(model, cfg.window)
    opt = torch.optim.AdamW(model.language_parameters(), lr=cfg.optim.lr, betas=(0.9, 0.95), weight_decay=cfg.optim.weight_decay)
    sched = get_cosine_with_min_lr_schedule_with_warmup(opt, cfg.schedule.warmup_steps, cfg.steps, min_lr_rate=cfg.schedule.min_lr_factor)
    step = 0
    if ckpt is not None:
        st = load_trainer_state(ckpt)
        opt.load_state_dict(st["optimizer"])
        sched.load_state_dict(st["scheduler"])
        step = st["step"]
        set_rng_state(st["rng"])
    logger = MetricLogger(cfg.out, resume=ckpt is not None, resume_step=step)
    save_config(cfg.out / "pretrain_config.json", cfg, command="train text")
    model.train()
    t0, step0 = time.perf_counter(), step
    while step < cfg.steps:
        batch = batch_for_step(cfg, spec, step)
        logp, mask = model.score([p for p, _ in batch], [model.encode_response(t) for _, t in batch])
        loss = -(logp * mask).sum() / mask.sum().clamp(min=1)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        gn = torch.nn.utils.clip_grad_norm_(model.parameters(), cfg.optim.grad_clip)
        check_finite("train text", step + 1, cfg.out, loss=loss.detach(), grad_norm=gn)
        opt.step()
        sched.step()
        step += 1
        logger.log(step, {"loss": float(loss.detach()), "grad_norm": float(gn), "lr": sched.get_last_lr()[0],
                          "s_per_step": (time.perf_counter() - t0) / (step - step0)})
        stop = cfg.stop_after is not None and step >= cfg.stop_after
        if step % cfg.save_every == 0 or step == cfg.steps or stop:
            check_weights("train text", step, cfg.out, model)  # never a checkpoint of NaN weights
            save_checkpoint(cfg.out, model, opt, sched, step, {"stage": "text"})
        if stop:
            logger.close()
            return cfg.out / "checkpoint"
    logger.close()
    model.eval()
    model.agent_spec, model.frame_sizes = None, None  # text only: SFT stamps the agent format and frames
    model.train_history = [*(getattr(model, "train_history", None) or []),
                           {"stage": "text", "run": str(Path(cfg.out).resolve()), "config": config_to_dict(cfg)}]
    report = {"steps": step, "train_seconds_this_run": time.perf_counter() - t0}
    if cfg.eval_questions and cfg.world == "general":
        from admemo.training.text_general import heldout_report
        report.update(heldout_report(model, spec, cfg.eval_questions, cfg.seed, tuple(cfg.keyframes_general),
                                     cfg.memory_writing > 0))
        log.info("train text (general): %s", report)
    elif cfg.eval_questions:
        test = heldout(cfg, spec, cfg.eval_questions)
        right = answer_accuracy(model, test)
        two = np.array([len(q.options) == 3 for _, _, q in test])
        report.update(mcq_acc=float(right.mean()), mcq_acc_two_car=float(right[two].mean()) if two.any() else None,
                      chance_acc=float(np.mean([len(q.correct) / len(q.options) for _, _, q in test])),
                      eval_questions=len(test))
        log.info("train text: greedy MCQ accuracy %.1f%% on %d generated questions", 100 * right.mean(), len(test))
        if cfg.memory_writing > 0:
            rng = np.random.default_rng([cfg.seed, 5])
            eps = [draw_episode(rng, tuple(cfg.keyframes), cfg.two_car, cfg.distractor) for _ in range(cfg.eval_questions)]
            report["writing"] = writing_fidelity(model, spec, eps)
            log.info("train text: memory writing (text only) %s", report["writing"])
    write_json(cfg.out / "pretrain_report.json", report)
    model.save_pretrained(cfg.out / "model")
    return cfg.out / "model"


__all__ = ["PretrainConfig", "Episode", "synthetic_episode", "draw_episode", "vqa_text_sample", "drive_text_sample",
           "writing_fidelity", "batch_for_step",
           "text_corpus", "build_text_model", "answer_accuracy", "pretrain_text"]
