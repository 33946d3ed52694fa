"""The portability experiment (Table 4) on the embedded worlds: answerers with vs without memory.

For every question of the evaluation split, each answerer answers without memory and once per memory
source, each time with the clip's last ``window`` entries as a VQA prompt shows them. The unit is the
question (one per clip); the paired bootstrap over clips (:func:`admemo.metrics.bootstrap.paired_bootstrap`)
gives the CI of acc(with a source) - acc(without), and of every further source minus the first.

Answerers: ``rule`` (the memory reader, the ceiling; without memory it abstains, so 0; left out when
no question is an all-way arrival question, e.g. on the general world) and ``text`` (a tiny admemo
model that sees memory and question only, never a frame). The text answerer is trained here on the SFT
split (:func:`train_text_answerer`: every question once without memory and once with each curated
memory variant the clips carry, so one model answers every way and has read both wordings) unless
``text_model`` names a saved one.

Memory sources (the first is the table's "with memory"):

* ``reference``: the curated memory (what an ideal AD-Memo writer would write); on decision-graph data
  (``admemo data general``, whose clips carry both variants) also ``reference, unmerged``: the same
  curation without its merge step (:func:`admemo.curation.graph.with_memory_variant`);
* with ``memory_model``: the memory a saved AD-Memo model writes itself in memory-writing mode at each
  keyframe (greedy, :class:`admemo.portability.writer.MemoryWriter`);
* with ``unmerged_model``: the same for a model trained on unmerged memory (``data general --no-merge``
  or ``with_memory_variant``): the paper's "unmerged memory" row.

``question`` picks which verified question of a decision-graph clip is asked (``hard``: the ones that
need the past, as the general reproduction tests), in both the training and the evaluation split.

Departures from the paper: its Table 4 uses a GPT-class VLM on real benchmarks with the final frame;
here the answerers see no frame at all (the all-way question is about arrival order, which one final
frame cannot show; the real-benchmark path is ``admemo memory bench``). The text answerer has been
trained on both memory wordings (the paper's VLM on neither).
"""

from __future__ import annotations

import itertools
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal, Optional

import numpy as np

from admemo import blocks
from admemo.agent.memory import MemoryMode
from admemo.atomic import write_json
from admemo.blocks import Optim, RunIO
from admemo.errors import AdmemoError
from admemo.portability.answerers import RuleReader, TextAnswerer


def clip_memories(clips, spec, memory_model=None, max_new_tokens: int = 64,
                  variant: str | None = None) -> list[list[str | None]]:
    """Per clip: its memory entries at the VQA step, oldest first: the curated keyframe memory (``variant`` None),
    the curated ``variant`` ("merged" / "unmerged", :func:`~admemo.curation.graph.with_memory_variant`), or the
    memory ``memory_model`` writes."""
    from admemo.agent.memory import prompt_memory
    if memory_model is None:
        ref = spec.replace(memory_mode=MemoryMode.reference, reference_kind="memory")
        if variant is not None:
            from admemo.curation.graph import with_memory_variant
            clips = [with_memory_variant(c, variant) for c in clips]
        return [prompt_memory(ref, c, len(c.keyframes)) for c in clips]
    from admemo.agent.prompts import ClipFrames
    from admemo.portability.writer import MemoryWriter
    out = []
    for c in clips:
        w = MemoryWriter(memory_model, temperature=0.0, max_new_tokens=max_new_tokens)
        frames = ClipFrames(c)
        for kf in c.keyframes:
            w.write(frames.for_spec(w.agent.spec, kf.index, single=True), float(c.ego.t_s[kf.index]))
        out.append([e for _, e in w.entries][-spec.window:] if spec.window > 0 else [])
    return out


def answerer_samples(ta: TextAnswerer, clips, ref) -> list[tuple]:
    """The text answerer's training samples (prompt, target), per clip: with its reference memory (``ref``: a
    reference-mode spec), without memory, and with each further curated variant it carries (unmerged / merged)."""
    from admemo.agent.memory import prompt_memory
    from admemo.agent.prompts import answer_target
    from admemo.curation.graph import MEMORY_VARIANTS, with_memory_variant
    samples = []
    for c in clips:
        t, q, o = answer_target(c), c.mcq.question, c.mcq.options
        samples += [(ta.prompt(prompt_memory(ref, c, len(c.keyframes)), q, o), t), (ta.prompt(None, q, o), t)]
        for v in (with_memory_variant(c, v) for v in MEMORY_VARIANTS if _other_variant(c, v)):
            samples.append((ta.prompt(prompt_memory(ref, v, len(v.keyframes)), q, o), t))
    return samples


def train_text_answerer(clips, steps: int = 300, window: int = 30, seed: int = 0, tiny: dict | None = None,
                        batch_size: int = 16, init: Path | None = None, optim: Optim | None = None):
    """A tiny admemo model trained on text-only VQA prompts (:meth:`TextAnswerer.prompt`): every question
    without memory and with its reference memory, and on clips that carry both curated variants
    (decision-graph data) once more with the variant its keyframes do not hold, so both wordings are
    read; AdamW per-token NLL on ``answer_target`` (the curated rationale + letter), the loop of
    :func:`admemo.training.learnability.train_vqa`. ``init``: start from this saved model (e.g. a
    text-pretrained one) instead of a new tiny VLA (``tiny`` is then ignored). ``optim``: AdamW (default: learning
    rate 2e-3)."""
    from admemo.training.learnability import LearnabilityConfig, _build, train_vqa
    from admemo.training.sft import spec_for
    cfg = blocks.build(LearnabilityConfig, steps=steps, window=window, seed=seed, tiny=dict(tiny or {}),
                       batch_size=batch_size, init=init, optim=optim or Optim(lr=2e-3))
    clips = [c for c in clips if c.mcq is not None]
    model = _build(cfg, clips)
    ref = spec_for(model, MemoryMode.reference, window, "memory")
    model.agent_spec = spec_for(model, MemoryMode.ours, window)
    samples = answerer_samples(TextAnswerer(model, window), clips, ref)
    losses = train_vqa(cfg, model, samples)
    return model, losses


def _other_variant(clip, variant: str) -> bool:
    """Does ``clip`` carry curated ``variant`` besides the one its keyframes hold?"""
    m = clip.meta.get(f"memory_{variant}")
    return m is not None and len(m) == len(clip.keyframes) and clip.meta.get("memory_variant") != variant


def correct_of(answerer, clips, memories) -> tuple[np.ndarray, np.ndarray]:
    """(C,) 1.0 where ``answerer`` answers clip c's question correctly given ``memories[c]`` (None: no memory), and
    (C,) 1.0 where its answer failed to decode (counted as wrong)."""
    ans = answerer.answer_many([(None, m, c.mcq.question, c.mcq.options) for c, m in zip(clips, memories)])
    correct = np.array([a.index() is not None and a.index() in c.mcq.correct for a, c in zip(ans, clips)], float)
    return correct, np.array([a.error is not None for a in ans], float)


def _rule_reads(question: str) -> bool:
    """Whether the rule reader reads questions of this template (an all-way arrival or a decision-graph question);
    on a question it reads, an abstention is a wrong answer, not a missing row."""
    from admemo.curation.allway import question_vehicles
    from admemo.curation.graph.question_kinds import kind_of_question
    if kind_of_question(question) is not None:
        return True
    try:
        question_vehicles(question)
    except ValueError:
        return False
    return True


@dataclass
class PortabilityConfig:
    """``admemo portability``: answerers with vs without memory on an embedded world (paired CIs per question)."""

    io: RunIO = field(default_factory=RunIO)
    """Reads DATA (``admemo data allway`` or ``admemo data general``: sft.parquet trains the text answerer, ``split``
    is answered, its first MAX_CLIPS clips); writes portability.json and portability.md into OUT. The seed decides
    the answerer's training, the memory writing and the bootstrap."""
    split: str = "test"
    """Split whose questions are answered (SPLIT.parquet in --data)."""
    window: int = 30
    """Memory horizon T (entries) shown to the answerers."""
    memory_model: Path | None = None
    """A saved AD-Memo model whose own memory (memory-writing mode) is used; default: the reference memory."""
    unmerged_model: Path | None = None
    """A saved AD-Memo model trained on unmerged memory: its own memory is one more source ("unmerged memory")."""
    question: Optional[str] = None
    """Decision-graph data: which verified question is asked, in training and evaluation (``easy``, ``hard`` or a
    kind; clips without one are skipped and counted). None: each clip's ``mcq``."""
    text_model: Path | None = None
    """A saved text answerer; default: train one on the SFT split (``train_steps``)."""
    train_steps: int = 300
    """0: no text answerer (rule reader only)."""
    init: Path | None = None
    """Start the text answerer's training from this saved model (e.g. a text-pretrained tiny model)."""
    optim: Optim = field(default_factory=lambda: Optim(lr=2e-3))
    """AdamW of the text answerer's training."""
    train_clips: int | None = None
    """Train the text answerer on the first N SFT clips only (default: all)."""
    tiny: dict[str, int] = field(default_factory=dict)
    """TinyVLAConfig overrides of a new text answerer, e.g. ``--tiny hidden_size 64 num_layers 2``."""
    max_new_tokens: int = 128
    """Most tokens of a text answer (rationale + letter)."""
    memory_max_new_tokens: int = 64
    """Most tokens of a memory entry written by ``memory_model`` / ``unmerged_model``."""
    no_memory: Literal["no_block", "empty_block"] = "no_block"
    """What "no memory" shows the answerers: no memory block at all (the prompt of a model trained without memory),
    or the memory block with no entry (``empty_block``: for a frozen ``text_model`` that only ever read prompts with a
    memory block, e.g. the text-pretrained model; the rule reader then abstains either way)."""
    n_boot: int = 1000
    """Bootstrap resamples over questions for the paired 95% CIs (0: none)."""

    def __post_init__(self):
        from admemo import checks
        checks.at_least(self, 0, "train_steps", "n_boot", "window")
        checks.at_least(self, 1, "max_new_tokens", "memory_max_new_tokens")

    def run(self) -> dict:
        return portability(self)


def _questions(clips, which: str | None, where: str) -> tuple[list, int]:
    """The clips with a question (``which``: select that verified question); and how many were skipped."""
    from admemo.curation.graph import CurationSkip, select_question
    kept, skipped = [], 0
    for c in clips:
        if which is not None and c.mcq is not None:
            try:
                c = select_question(c, which)
            except CurationSkip:
                c = None
        if c is None or c.mcq is None:
            skipped += 1
        else:
            kept.append(c)
    if not kept:
        raise AdmemoError(f"{where}: no clips with {'a question' if which is None else f'a verified {which!r} question'}")
    return kept, skipped


def memory_sources(cfg: PortabilityConfig, clips, spec) -> dict[str, list[list[str | None]]]:
    """{label: per clip the memory entries at the VQA step}, the table's first source first: the memory of
    ``memory_model`` (``AD-Memo (own)``) and of ``unmerged_model`` when given, then the curated memory
    (``reference``) and, on decision-graph data, its unmerged variant (``reference, unmerged``)."""
    from admemo.models.loading import load_policy
    out = {}
    if cfg.memory_model is not None:
        out["AD-Memo (own)"] = clip_memories(clips, spec, load_policy(cfg.memory_model), cfg.memory_max_new_tokens)
    if cfg.unmerged_model is not None:
        out["AD-Memo trained unmerged (own)"] = clip_memories(clips, spec, load_policy(cfg.unmerged_model),
                                                             cfg.memory_max_new_tokens)
    out["reference"] = clip_memories(clips, spec)
    if all(_other_variant(c, "unmerged") for c in clips):
        out["reference, unmerged"] = clip_memories(clips, spec, variant="unmerged")
    return out


def portability(cfg: PortabilityConfig) -> dict:
    import torch

    from admemo.agent.spec import AgentSpec
    from admemo.metrics.bootstrap import bootstrap_cis, paired_bootstrap
    from admemo.models.loading import load_policy
    from admemo.schema.io import read_clips
    t0 = time.perf_counter()
    path = Path(cfg.io.data) / f"{cfg.split}.parquet"
    on_invalid = "skip" if cfg.io.skip_invalid else "raise"
    clips, skipped = _questions(itertools.islice(read_clips(path, on_invalid=on_invalid), cfg.io.max_clips),
                                cfg.question, str(path))
    torch.manual_seed(cfg.io.seed)
    answerers = {"rule": RuleReader()}
    train_info = None
    if cfg.text_model is not None:
        answerers["text"] = TextAnswerer(load_policy(cfg.text_model), cfg.window, max_new_tokens=cfg.max_new_tokens)
    elif cfg.train_steps > 0:
        tpath = Path(cfg.io.data) / "sft.parquet"
        train, _ = _questions(itertools.islice(read_clips(tpath, on_invalid=on_invalid), cfg.train_clips), cfg.question,
                              str(tpath))
        model, losses = train_text_answerer(train, cfg.train_steps, cfg.window, cfg.io.seed, cfg.tiny, init=cfg.init,
                                            optim=cfg.optim)
        answerers["text"] = TextAnswerer(model, cfg.window, max_new_tokens=cfg.max_new_tokens)
        train_info = {"steps": cfg.train_steps, "clips": len(train), "final_loss": float(np.mean(losses[-10:])),
                      "init": None if cfg.init is None else str(cfg.init), "lr": cfg.optim.lr}
        if cfg.io.out is not None:
            model.save_pretrained(Path(cfg.io.out) / "text_answerer")
    spec = AgentSpec.for_bins(16, 8, 5).replace(window=cfg.window)  # only window / memory mode matter here
    sources = memory_sources(cfg, clips, spec)
    labels = list(sources)
    ones = np.ones(len(clips))
    report = {"clips": len(clips), "skipped_no_question": skipped, "question": cfg.question or "mcq",
              "memory": str(cfg.memory_model) if cfg.memory_model is not None else "reference", "sources": labels,
              "window": cfg.window, "text_training": train_info, "rows": {}, "not_applicable": {}}
    for name, a in answerers.items():
        correct = {lab: correct_of(a, clips, mems) for lab, mems in sources.items()}
        if name == "rule" and not any(_rule_reads(c.mcq.question) for c in clips):
            report["not_applicable"][name] = "no question is an all-way arrival or a decision-graph question"
            continue
        none = [] if cfg.no_memory == "empty_block" else None
        without, failed_without = correct_of(a, clips, [none] * len(clips))
        first = correct[labels[0]][0]
        cis = bootstrap_cis({"without": (without, ones), **{lab: (c, ones) for lab, (c, _) in correct.items()}},
                            cfg.n_boot, cfg.io.seed)
        row = {"acc_with": float(first.mean()), "acc_without": float(without.mean()), "ci95_with": list(cis[labels[0]]),
               "ci95_without": list(cis["without"]), "failed_with": float(correct[labels[0]][1].mean()),
               "failed_without": float(failed_without.mean()),
               "difference": paired_bootstrap((first, ones), (without, ones), cfg.n_boot, cfg.io.seed).to_dict(),
               "sources": {}}
        for lab in labels[1:]:
            c, f = correct[lab]
            row["sources"][lab] = {
                "acc": float(c.mean()), "ci95": list(cis[lab]), "failed": float(f.mean()),
                "vs_without": paired_bootstrap((c, ones), (without, ones), cfg.n_boot, cfg.io.seed).to_dict(),
                "vs_first": paired_bootstrap((c, ones), (first, ones), cfg.n_boot, cfg.io.seed).to_dict()}
        report["rows"][name] = row
    report["seconds"] = time.perf_counter() - t0
    report["table"] = table(report)
    if cfg.io.out is not None:
        Path(cfg.io.out).mkdir(parents=True, exist_ok=True)
        write_json(Path(cfg.io.out) / "portability.json", report)
        (Path(cfg.io.out) / "portability.md").write_text(report["table"] + "\n")
    print(report["table"])
    return report


def _diff(d: dict) -> str:
    return (f"{100 * d['diff']:+.1f} pp [{100 * d['ci95'][0]:+.1f}, {100 * d['ci95'][1]:+.1f}]"
            f"{'' if d['significant'] else ' (no significant difference at this scale)'}")


def table(report: dict) -> str:
    """portability.md: one line per answerer and memory source; paired differences vs no memory and vs the
    first source."""
    labels = report.get("sources") or [report["memory"]]
    q = report.get("question", "mcq")
    asked = "each clip's MCQ" if q == "mcq" else f"{q} questions"
    head = f"{report['clips']} questions ({asked}), memory: {', '.join(labels)} (T = {report['window']})"
    lines = [head, "", f"| answerer | memory | accuracy | vs. no memory (paired 95% CI) | vs. {labels[0]} |",
             "|---|---|---|---|---|"]
    for name, r in report["rows"].items():
        lines.append(f"| {name} | none | {100 * r['acc_without']:.1f}% | | |")
        lines.append(f"| {name} | {labels[0]} | {100 * r['acc_with']:.1f}% | {_diff(r['difference'])} | |")
        for lab, x in r.get("sources", {}).items():
            lines.append(f"| {name} | {lab} | {100 * x['acc']:.1f}% | {_diff(x['vs_without'])} | {_diff(x['vs_first'])} |")
    for name, why in report.get("not_applicable", {}).items():
        lines.append(f"\n{name}: not applicable ({why}).")
    return "\n".join(lines)
