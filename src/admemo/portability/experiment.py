"""The portability experiment (Table 4) on the embedded all-way-stop world: answerers with vs without memory.

For every question of the evaluation split, each answerer answers twice: with the memory of the
clip (the last ``window`` entries, as a VQA prompt shows them) and with none. The unit is the
question (one per clip); the paired bootstrap over clips (:func:`admemo.metrics.bootstrap.paired_bootstrap`)
gives the CI of acc(with memory) - acc(without).

Answerers: ``rule`` (the memory reader, the ceiling; without memory it abstains, so 0) and
``text`` (a tiny admemo model that sees memory and question only, never a frame). The text
answerer is trained here on the SFT split (:func:`train_text_answerer`: every question twice,
once with the reference memory and once without, so one model answers both ways) unless
``text_model`` names a saved one.

Memory: ``reference`` (the curated memory: what an ideal AD-Memo writer would write) or, with
``memory_model``, the memory a saved AD-Memo model writes itself in memory-writing mode at each
keyframe (greedy, :class:`admemo.portability.writer.MemoryWriter`). Departure from the paper: its
Table 4 uses a GPT-class VLM on real benchmarks with the final frame; here the answerers see no
frame at all (the embedded question is about arrival order, which one final frame cannot show).
"""

from __future__ import annotations

import itertools
import json
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from admemo.errors import AdmemoError
from admemo.portability.answerers import RuleReader, TextAnswerer


def clip_memories(clips, spec, memory_model=None, max_new_tokens: int = 64) -> list[list[str | None]]:
    """Per clip: its memory entries at the VQA step, oldest first (reference, or written by ``memory_model``)."""
    from admemo.agent.memory import prompt_memory
    if memory_model is None:
        ref = spec.replace(memory_mode="reference", reference_kind="memory")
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


def train_text_answerer(clips, steps: int = 300, window: int = 30, seed: int = 0, tiny: dict | None = None,
                        batch_size: int = 16, lr: float = 2e-3, init: Path | None = None):
    """A tiny admemo model trained on text-only VQA prompts (:meth:`TextAnswerer.prompt`): every question
    with its reference memory and without; AdamW per-token NLL on ``answer_target`` (the curated
    rationale + letter), the loop of :func:`admemo.training.learnability.train_vqa`. ``init``: start from
    this saved model (e.g. a text-pretrained one) instead of a new tiny VLA (``tiny`` is then ignored)."""
    from admemo.agent.memory import prompt_memory
    from admemo.agent.prompts import answer_target
    from admemo.training.learnability import LearnabilityConfig, _build, train_vqa
    from admemo.training.sft import spec_for
    cfg = LearnabilityConfig(steps=steps, window=window, seed=seed, tiny=dict(tiny or {}), batch_size=batch_size, lr=lr,
                             init=init)
    clips = [c for c in clips if c.mcq is not None]
    model = _build(cfg, clips)
    ref = spec_for(model, "reference", window, "memory")
    model.agent_spec = spec_for(model, "ours", window)
    ta = TextAnswerer(model, window)
    samples = []
    for c in clips:
        mem = prompt_memory(ref, c, len(c.keyframes))
        t = answer_target(c)
        samples += [(ta.prompt(mem, c.mcq.question, c.mcq.options), t), (ta.prompt(None, c.mcq.question, c.mcq.options), t)]
    losses = train_vqa(cfg, model, samples)
    return model, losses


def accuracy_rows(answerer, clips, memories) -> dict[str, np.ndarray]:
    """{"with": (C,) 0/1 correct with memory, "without": (C,) without, and their decode failures}."""
    out = {}
    for name, mems in (("with", memories), ("without", [None] * len(clips))):
        items = [(None, m, c.mcq.question, c.mcq.options) for c, m in zip(clips, mems)]
        ans = answerer.answer_many(items)
        out[name] = np.array([a.index() is not None and a.index() in c.mcq.correct for a, c in zip(ans, clips)], float)
        out[name + "_failed"] = np.array([a.error is not None for a in ans], float)
    return out


@dataclass
class PortabilityConfig:
    """``admemo portability``: answerers with vs without AD-Memo memory on the embedded world (paired CIs)."""

    data: Path = Path("data/allway")
    """Dataset directory (sft.parquet trains the text answerer; ``split`` is answered)."""
    out: Path | None = None
    """Write portability.json and portability.md here."""
    split: str = "test"
    max_clips: int | None = None
    window: int = 30
    """Memory horizon T (entries) shown to the answerers."""
    memory_model: Path | None = None
    """A saved AD-Memo model whose own memory (memory-writing mode) is used; default: the reference memory."""
    text_model: Path | None = None
    """A saved text answerer; default: train one on the SFT split (``train_steps``)."""
    train_steps: int = 300
    """0: no text answerer (rule reader only)."""
    init: Path | None = None
    """Start the text answerer's training from this saved model (e.g. a text-pretrained tiny model)."""
    lr: float = 2e-3
    train_clips: int | None = None
    tiny: dict[str, int] = field(default_factory=dict)
    """TinyVLAConfig overrides of a new text answerer, e.g. ``--tiny hidden_size 64 num_layers 2``."""
    max_new_tokens: int = 128
    """Most tokens of a text answer (rationale + letter)."""
    n_boot: int = 1000
    seed: int = 0

    def __post_init__(self):
        from admemo.cli import checks
        checks.at_least(self, 0, "train_steps", "n_boot", "window")

    def run(self) -> dict:
        return portability(self)


def portability(cfg: PortabilityConfig) -> dict:
    import torch

    from admemo.agent.spec import AgentSpec
    from admemo.metrics.bootstrap import bootstrap_cis, paired_bootstrap
    from admemo.models.loading import load_policy
    from admemo.schema.io import read_clips
    t0 = time.perf_counter()
    path = Path(cfg.data) / f"{cfg.split}.parquet"
    clips = [c for c in itertools.islice(read_clips(path), cfg.max_clips) if c.mcq is not None]
    if not clips:
        raise AdmemoError(f"{path}: no clips with a question")
    torch.manual_seed(cfg.seed)
    answerers = {"rule": RuleReader()}
    train_info = None
    if cfg.text_model is not None:
        answerers["text"] = TextAnswerer(load_policy(cfg.text_model), cfg.window, max_new_tokens=cfg.max_new_tokens)
    elif cfg.train_steps > 0:
        train = list(itertools.islice(read_clips(Path(cfg.data) / "sft.parquet"), cfg.train_clips))
        model, losses = train_text_answerer(train, cfg.train_steps, cfg.window, cfg.seed, cfg.tiny, lr=cfg.lr, init=cfg.init)
        answerers["text"] = TextAnswerer(model, cfg.window, max_new_tokens=cfg.max_new_tokens)
        train_info = {"steps": cfg.train_steps, "clips": len(train), "final_loss": float(np.mean(losses[-10:])),
                      "init": None if cfg.init is None else str(cfg.init), "lr": cfg.lr}
        if cfg.out is not None:
            model.save_pretrained(Path(cfg.out) / "text_answerer")
    spec = AgentSpec.for_bins(16, 8, 5).replace(window=cfg.window)  # only window / memory mode matter here
    mm = load_policy(cfg.memory_model) if cfg.memory_model is not None else None
    memories = clip_memories(clips, spec, mm)
    ones = np.ones(len(clips))
    report = {"clips": len(clips), "memory": str(cfg.memory_model) if mm is not None else "reference", "window": cfg.window,
              "text_training": train_info, "rows": {}}
    for name, a in answerers.items():
        r = accuracy_rows(a, clips, memories)
        d = paired_bootstrap((r["with"], ones), (r["without"], ones), cfg.n_boot, cfg.seed)
        cis = bootstrap_cis({"with": (r["with"], ones), "without": (r["without"], ones)}, cfg.n_boot, cfg.seed)
        report["rows"][name] = {"acc_with": float(r["with"].mean()), "acc_without": float(r["without"].mean()),
                                "ci95_with": list(cis["with"]), "ci95_without": list(cis["without"]),
                                "failed_with": float(r["with_failed"].mean()),
                                "failed_without": float(r["without_failed"].mean()),
                                "difference": d.to_dict()}
    report["seconds"] = time.perf_counter() - t0
    report["table"] = table(report)
    if cfg.out is not None:
        Path(cfg.out).mkdir(parents=True, exist_ok=True)
        (Path(cfg.out) / "portability.json").write_text(json.dumps(report, indent=2))
        (Path(cfg.out) / "portability.md").write_text(report["table"] + "\n")
    print(report["table"])
    return report


def table(report: dict) -> str:
    lines = [f"Embedded all-way stop, {report['clips']} questions, memory: {report['memory']} (T = {report['window']})", "",
             "| answerer | acc. with memory | acc. without | difference (paired 95% CI) |", "|---|---|---|---|"]
    for name, r in report["rows"].items():
        d = r["difference"]
        lines.append(f"| {name} | {100 * r['acc_with']:.1f}% | {100 * r['acc_without']:.1f}% | "
                     f"{100 * d['diff']:+.1f} pp [{100 * d['ci95'][0]:+.1f}, {100 * d['ci95'][1]:+.1f}]"
                     f"{'' if d['significant'] else ' (no significant difference at this scale)'} |")
    return "\n".join(lines)
