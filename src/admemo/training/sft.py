"""SFT stage (Sec. 3.2, eq. 2): driving (CoT + memory + trajectory), memory writing (c1), VQA (c2).

Loss on response tokens only: ``sum_s w_s * NLL_s / sum_s n_tokens_s`` over the global batch
(w = 1 driving, c1 memory writing, c2 VQA), i.e. eq. 2's weighted log-likelihood normalised per
token for a stable learning rate. AdamW with two learning rates (vision encoder vs language model),
cosine schedule with linear warm-up and a minimum factor, gradient clipping, bf16 autocast on GPU.
Under ``torchrun``/``accelerate launch`` (``--dist.*``, :mod:`admemo.distributed`: DDP or FSDP2, bf16, gradient
checkpointing, LoRA): each rank takes its slice of every global batch and the loss is normalised by the global
token count, so N ranks make the same update as one process. Checkpoints are atomic and ``--resume`` continues
exactly, also on another number of ranks (sharded checkpoints: ``torch.distributed.checkpoint``).

Departure from the paper: the tiny preset replaces Table 7's values for CPU (documented in
``SFTConfig.tiny``); the memory-writing weight c1 defaults to 0 as the paper's all-way-stop setting.
"""

from __future__ import annotations

import dataclasses
import itertools
import logging
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import ClassVar, Literal

import numpy as np
import torch
from tqdm import tqdm
from transformers import get_cosine_with_min_lr_schedule_with_warmup

from admemo import blocks, runid
from admemo.agent.memory import TRAINED_MODES, MemoryMode, TrainedMemoryMode, prompt_memory
from admemo.agent.prompts import AgentSpec, ClipFrames, driving_prompt
from admemo.agent.spec import spec_for
from admemo.blocks import Optim, RunIO, Schedule
from admemo.configfile import config_to_dict, save_config
from admemo.defaults import WINDOW
from admemo.distributed.config import ParallelConfig
from admemo.errors import AdmemoError
from admemo.models.registry import stamp_model
from admemo.schema.clip import FRAMES_PER_KEYFRAME, world_of
from admemo.schema.io import SkipReport, check_disjoint_splits, read_clips
from admemo.training.common import MetricLogger, find_checkpoint, save_checkpoint, seed_everything
from admemo.training.guards import check_finite, check_weights
from admemo.training.samples import SFTSample, clip_samples, corpus, count_samples

log = logging.getLogger(__name__)


@dataclass
class SFTConfig:
    """``admemo train sft``: supervised fine-tuning on the joint loss (eq. 2)."""

    io: RunIO = field(default_factory=lambda: RunIO(out=Path("runs/sft")))
    """Reads DATA/sft.parquet (its first MAX_CLIPS clips); writes the run directory OUT: checkpoint/, metrics.csv,
    sft_config.json, and the final model/. The seed decides the model init, data order and sampling."""
    memory_mode: TrainedMemoryMode = MemoryMode.ours
    """What the driving prompts remember: nothing, the past CoT, or the past memory entries (AD-Memo)."""
    task: Literal["agent", "perception"] = "agent"
    """What to train. ``agent``: eq. 2's samples (driving, memory writing with c1, VQA with c2). ``perception``:
    the perception warm-up (not in the paper): one sample per keyframe, the driving prompt's frames with an
    empty memory, target the keyframe's curated memory entry (``samples.perception_sample``); memory_mode, c1,
    c2, text_vqa and memory_noise do not apply. The CPU stand-in for the visual grounding a pretrained VLM brings:
    a tiny VLA trained on eq. 2 alone ignores its frames (blank frames gave the same memory and trajectories),
    one warmed up first writes its memory from them (docs/design.md 8d)."""
    init: Path | None = None
    """Start from this saved model (tiny or hf directory); default: a new tiny VLA."""
    backend: Literal["tiny", "hf"] = "tiny"
    """Backend of a new model (hf needs --init pointing at a local model directory)."""
    window: int = WINDOW
    """Memory horizon T (entries)."""
    cameras: tuple[str, ...] | None = None
    """Cameras the agent sees, by name (prompt frames are camera-major in this order). None: every camera
    of the data, in the clip's order (the embedded world: front-wide, cross-left, cross-right)."""
    frames_per_camera: tuple[int, ...] | None = None
    """Frames per camera and keyframe (t0-(n-1)*0.1 s ... t0), one count per camera. None: what the data
    declares in ``clip.meta["frames_per_camera"]``, else 4 (App. B.3's four frames)."""
    response_order: Literal["cot-mem-traj", "cot-traj-mem"] = "cot-mem-traj"
    """Order of the driving target's blocks (saved in the model's ``AgentSpec``, so RL, eval and deployment
    generate in it). ``cot-mem-traj``: the paper's y_drive. ``cot-traj-mem`` (not in the paper): the memory entry
    after the trajectory, so the trajectory is not conditioned on the entry being written (docs/design.md 8f).
    A saved model given as ``--init`` is trained in this order, whatever order it was saved with."""
    epochs: float = 2.0
    """Passes over the SFT samples (> 0; fractions allowed)."""
    batch_size: int = 128
    """Samples per optimiser step (global, over all ranks)."""
    optim: Optim = field(default_factory=lambda: Optim(lr=1e-4, weight_decay=0.1))
    """AdamW; ``lr`` is the peak learning rate of the language model (``lr_vision`` the vision encoder's)."""
    lr_vision: float = 1e-5
    """Peak learning rate of the vision encoder."""
    betas: tuple[float, float] = (0.9, 0.95)
    """AdamW betas."""
    eps: float = 1e-8
    """AdamW epsilon."""
    schedule: Schedule = field(default_factory=lambda: Schedule(warmup_steps=100, min_lr_factor=0.01))
    """Cosine schedule with linear warm-up, over both learning rates."""
    c1: float = 0.0
    """Memory-writing weight (1 for general driving, 0 for all-way stop)."""
    memwrite_all: bool = False
    """Give the memory-writing samples (c1 > 0) to every memory mode, not only to those that write memory: the paper's
    general-driving setting (no memory and CoT-as-memory "also train on the same memory writing data"), so every row
    trains on the same samples and optimiser steps and differs only in what its driving prompts remember."""
    c2: float = 10.0
    """VQA weight."""
    micro_batches: int = 1
    """Forward passes per optimiser step: the step's samples (the batch and its ``text_vqa`` rehearsal) sorted by
    their exact length (``Policy.sequence_length``) and cut into at most this many parts with the fewest padded
    positions (:func:`micro_split`), each with its own padding; gradients add up before the one optimiser step and the loss is normalised by the whole batch's
    token count, so the update is the one of a single pass (up to float rounding): only the padding goes
    (benchmarks/bench_padding.py measures the padding and the step time side by side). Unlike transformers'
    ``group_by_length`` it does not change which samples share a batch: sorting whole batches by length
    grouped samples of one kind of behaviour together and made driving worse (measured: Avg. ADE 4.32 vs
    1.93 m, paired difference +2.39 m [+1.64, +3.06], no memory, quick data; docs/design.md 8c)."""
    perception: float = 0.0
    """Weight of one perception sample per keyframe added to the ``agent`` task's samples (0 = none; not in the
    paper): keeps the frames' grounding of the perception warm-up through SFT."""
    text_vqa: int = 0
    """Generated text-only VQA samples added to every batch, with weight c2 (0 = none; not in the paper):
    episodes of :mod:`admemo.training.pretrain` (reference memory, no frames, the full question mix), drawn
    from (seed, step) so ``--resume`` stays exact. A rehearsal that keeps the memory reading of a
    text-pretrained model (``--init``) through SFT, whose one question per clip is too few to keep it. On
    general-driving data the episodes are the general world's (:mod:`admemo.training.text_general`)."""
    text_vqa_hard: float = 0.5
    """General-driving data: share of the ``text_vqa`` samples that ask a generated hard question (the rest easy)."""
    memory_noise: float = 0.0
    """Probability that a driving sample's prompt memory carries a writer's mistake (a vehicle dropped, one
    invented, or a state one step off, from a random entry onward; :mod:`admemo.training.memory_noise`) while
    the target stays the curated entry. Memory mode ``ours`` only; drawn from (seed, step) so ``--resume``
    stays exact. Against exposure bias (a writer that copies its memory copies its own mistakes); not in the
    paper; 0 = off."""
    memory_dropout: float = 0.0
    """Probability that a driving sample's prompt memory is left out (an empty memory block; target and weight
    kept). Memory modes ``ours`` / ``cot`` only; drawn from (seed, step) so ``--resume`` stays exact. Against
    causal confusion: with curated memory in every prompt, the trajectory can be fitted from the memory's coarse
    ego phase instead of the frames and the past trajectory; not in the paper; 0 = off. Measured (docs/design.md 8e,
    standard data, one seed): 0.25 and 0.5 did not change the memory row's stops and cost MCQ."""
    traj_weight: float = 1.0
    """Weight of a driving sample's trajectory tokens (``<|traj_future_start|>`` .. ``<|traj_future_end|>``) in the
    loss, relative to its CoT and memory tokens (1 = eq. 2 as written). The loss stays normalised by the batch's
    token count. A memory-writing row has more text tokens per driving sample than the no-memory row, so the
    trajectory's share of the gradient is smaller; this weight can give it back. Not in the paper. Measured
    (docs/design.md 8e, standard data, one seed): 2 lowered the memory row's Avg. ADE by 0.14 m, left its stops as
    they were and cost MCQ; 1 in every preset."""
    save_every: int = 200
    """Checkpoint every N optimiser steps (and at the end)."""
    max_steps: int | None = None
    """Stop after this many optimiser steps (for tests and resume checks)."""
    stop_after: int | None = None
    """Leave after this many steps with a checkpoint, as if killed (the schedule keeps its full length)."""
    resume: bool = False
    """Continue from OUT/checkpoint (exactly: same data order, RNG and schedule)."""
    tiny: dict[str, int] = field(default_factory=dict)
    """Overrides of the tiny model's config (TinyVLAConfig fields)."""
    dist: ParallelConfig = field(default_factory=ParallelConfig)
    """Parallelism, precision, gradient checkpointing, LoRA and checkpoint format (docs/scale.md)."""

    former_field_names: ClassVar[dict[str, str]] = {"lr_lm": "lr"}
    """Fields renamed since a config file could hold them (old -> new; :mod:`admemo.configfile` reads both)."""

    def __post_init__(self):
        from admemo import checks
        checks.choice(self, "memory_mode", MemoryMode, TRAINED_MODES)
        checks.positive(self, "epochs", "eps")
        checks.at_least(self, 1, "window", "micro_batches", "batch_size", "save_every", "max_steps", "stop_after")
        checks.at_least(self, 0, "text_vqa", "lr_vision", "c1", "c2", "perception")
        checks.unit_closed(self, "memory_noise", "memory_dropout", "text_vqa_hard")
        checks.positive(self, "traj_weight")
        if not all(0 <= b < 1 for b in self.betas):
            checks.fail(self, "betas", "two numbers in [0, 1)", self.betas)

    @classmethod
    def presets(cls) -> dict:
        """Named defaults for ``--preset``: ``tiny`` (CPU) and ``paper`` (Table 7, the plain defaults)."""
        return {"tiny": cls.tiny_preset(), "paper": cls()}

    @staticmethod
    def tiny_preset(**kw) -> "SFTConfig":
        """CPU preset for the tiny VLA: larger learning rates, small batch, short warm-up, window 30."""
        base = dict(batch_size=32, lr=2e-3, lr_vision=2e-3, warmup_steps=20, weight_decay=0.01, window=30)
        base.update(kw)
        return blocks.build(SFTConfig, **base)

    def run(self) -> Path:
        """Train, then log the end-of-run summary (:func:`admemo.training.report.run_summary`; for the agent task
        with a decode check of one clip)."""
        from admemo.training.report import decode_check, run_summary
        t0 = time.perf_counter()
        path = train_sft(self)
        from admemo.distributed.env import init_distributed
        if init_distributed().main and path.name == "model":
            dec = decode_check(path, self.io.data, seed=self.io.seed) if self.task == "agent" else None
            run_summary(f"train sft ({self.task})", self.io.out, path, time.perf_counter() - t0,
                        ("loss", "nll_driving", "nll_vqa", "tokens_per_s"), dec)
        return path


def build_model(cfg, clips):
    """A new tiny VLA with a tokenizer trained on these clips' text, or a saved model."""
    from admemo.models.loading import load_policy
    if cfg.init is not None:
        return load_policy(cfg.init)
    if cfg.backend != "tiny":
        raise AdmemoError("--backend hf needs --init pointing at a local model directory (see HFVLA.from_base)")
    from admemo.models.tiny.configuration_tiny import TinyVLAConfig
    from admemo.models.tiny.modeling_tiny import TinyVLA
    from admemo.models.tiny.tokenizer import TextCodec, build_tokenizer
    tc = TinyVLAConfig.from_overrides(cfg.tiny)
    specs = [AgentSpec.for_bins(tc.n_bins, tc.traj_stride, tc.hist_stride, m, cfg.window) for m in (MemoryMode.ours, MemoryMode.cot)]
    return TinyVLA(tc, TextCodec(build_tokenizer(corpus(specs, clips), tc.n_bins), tc.n_bins))


def data_cameras(clip, cameras: tuple[str, ...] | None = None,
                 frames_per_camera: tuple[int, ...] | None = None) -> tuple[tuple[str, ...], tuple[int, ...]]:
    """The cameras a model trained on ``clip``'s data sees and their frame counts (see SFTConfig)."""
    names = tuple(cameras) if cameras else tuple(c.name for c in clip.cameras)
    known = {c.name for c in clip.cameras}
    missing = [n for n in names if n not in known]
    if missing:
        raise AdmemoError(f"clip {clip.clip_id!r} has no camera {missing[0]!r} (cameras: {sorted(known)})")
    if frames_per_camera is not None:
        if len(frames_per_camera) != len(names):
            raise AdmemoError(f"--frames-per-camera has {len(frames_per_camera)} counts for {len(names)} cameras")
        return names, tuple(int(n) for n in frames_per_camera)
    declared = clip.meta.get("frames_per_camera", {}) or {}
    return names, tuple(int(declared.get(n, FRAMES_PER_KEYFRAME)) for n in names)


def micro_split(samples: list, lengths: list[int] | None, k: int) -> list[list]:
    """``samples`` sorted by ``lengths`` (longest first) and cut into at most ``k`` micro-batches of consecutive
    samples so that the padded positions, sum over parts of (samples x longest length), are fewest (an exact
    dynamic programme over the cut points; of equally good cuts the one with fewer parts). One part (the samples
    as given) when ``k`` is 1 or there are no lengths."""
    if k <= 1 or lengths is None or len(samples) <= 1:
        return [samples] if samples else []
    idx = np.argsort(-np.asarray(lengths), kind="stable")
    ln = np.asarray(lengths, dtype=np.int64)[idx]
    n, k = len(idx), min(k, len(idx))
    # cost[j][i]: fewest padded positions of the first i samples in j parts; a part starting at s costs (i - s) * ln[s]
    cost = np.full((k + 1, n + 1), np.iinfo(np.int64).max // 4, dtype=np.int64)
    cost[0, 0] = 0
    cut = np.zeros((k + 1, n + 1), dtype=np.int64)
    for j in range(1, k + 1):
        for i in range(j, n + 1):
            s = np.arange(j - 1, i)
            c = cost[j - 1, s] + (i - s) * ln[s]
            cut[j, i], cost[j, i] = s[int(np.argmin(c))], c.min()
    j = min(range(1, k + 1), key=lambda q: (cost[q, n], q))
    bounds, i = [], n
    while j > 0:
        bounds.append((int(cut[j, i]), i))
        i, j = int(cut[j, i]), j - 1
    return [[samples[q] for q in idx[a:b]] for a, b in reversed(bounds)]


def step_parts(model, samples: list[SFTSample], k: int) -> tuple[list[list[SFTSample]], list[list[list[int]]]]:
    """One optimiser step's forward passes: ``samples`` cut by :func:`micro_split` into ``k`` micro-batches by
    their exact length (``model.sequence_length``: prompt positions, visual tokens included, + target tokens),
    and each part's target token ids (encoded once per step)."""
    targets = [model.encode_response(s.target) for s in samples]
    lengths = [model.sequence_length(s.prompt, t) for s, t in zip(samples, targets)] if k > 1 else None
    parts = micro_split(list(range(len(samples))), lengths, k)
    return [[samples[i] for i in p] for p in parts], [[targets[i] for i in p] for p in parts]


def rehearsal(model, cfg: SFTConfig, step: int, world: str = "allway") -> list[SFTSample]:
    """The ``cfg.text_vqa`` generated text-only VQA samples of optimiser step ``step`` (weight c2, kind
    ``text_vqa``): a pure function of (seed, step); the episode mix is :class:`PretrainConfig`'s full phase of
    ``world`` (general: ``text_vqa_hard`` of them hard questions)."""
    if not cfg.text_vqa or cfg.c2 <= 0 or cfg.task != "agent":
        return []
    from admemo.training.pretrain import PretrainConfig, draw_episode, text_spec, vqa_text_sample
    pc, spec = PretrainConfig(window=cfg.window), text_spec(model, cfg.window)
    rng = np.random.default_rng([cfg.io.seed, 4, step])
    if world == "general":
        from admemo.training.text_general import general_batch
        return [SFTSample(p, t, cfg.c2, "text_vqa") for p, t in
                general_batch(rng, spec, cfg.text_vqa, 0, tuple(pc.keyframes_general), cfg.text_vqa_hard)]
    return [SFTSample(*vqa_text_sample(spec, draw_episode(rng, tuple(pc.keyframes), pc.two_car, pc.distractor)),
                      cfg.c2, "text_vqa") for _ in range(cfg.text_vqa)]


def _with_prompt_memory(spec: AgentSpec, batch: list[SFTSample], clips, frames, rng, p: float, entries) -> list[SFTSample]:
    """The batch with each driving sample (after the first keyframe) rebuilt, with probability ``p`` (draws from
    ``rng``), with the prompt memory ``entries(clip, k)``; targets and weights kept."""
    out = []
    for s, clip, fr in zip(batch, clips, frames):
        if s.kind == "driving" and s.k and rng.random() < p:
            s = dataclasses.replace(s, prompt=driving_prompt(spec, clip, fr, s.k, entries(clip, s.k)))
        out.append(s)
    return out


def noisy_memory(spec: AgentSpec, cfg: SFTConfig, step: int, batch: list[SFTSample], clips, frames) -> list[SFTSample]:
    """The batch of step ``step`` with each driving sample's prompt memory perturbed with probability
    ``cfg.memory_noise`` (:func:`~admemo.training.memory_noise.perturb_entries`; target and weight kept): a pure
    function of (seed, step) and the batch."""
    from admemo.training.memory_noise import perturb_entries
    rng = np.random.default_rng([cfg.io.seed, 5, step])
    return _with_prompt_memory(spec, batch, clips, frames, rng, cfg.memory_noise,
                               lambda clip, k: perturb_entries(prompt_memory(spec, clip, k), rng))


def dropped_memory(spec: AgentSpec, cfg: SFTConfig, step: int, batch: list[SFTSample], clips, frames) -> list[SFTSample]:
    """The batch of step ``step`` with each driving sample's prompt memory left out with probability
    ``cfg.memory_dropout`` (target and weight kept): a pure function of (seed, step) and the batch."""
    return _with_prompt_memory(spec, batch, clips, frames, np.random.default_rng([cfg.io.seed, 6, step]),
                               cfg.memory_dropout, lambda clip, k: [])


def token_weights(samples: list[SFTSample], targets: list[list[int]], markers: tuple[int, int], traj_weight: float,
                  width: int, device) -> torch.Tensor | None:
    """(B, width) per-token loss weights of right-aligned responses (``score``'s layout): ``traj_weight`` on the
    trajectory block of driving samples, 1 elsewhere; None when ``traj_weight`` is 1 (every weight 1)."""
    if traj_weight == 1.0:
        return None
    from admemo.rollout.engine import BLOCK_TRAJ, block_labels
    w = torch.ones((len(samples), width), device=device)
    for i, (s, t) in enumerate(zip(samples, targets)):
        if s.kind == "driving":
            lab = torch.tensor(block_labels(markers, t, "driving"), device=device)
            w[i, width - len(t):] = torch.where(lab == BLOCK_TRAJ, traj_weight, 1.0)
    return w


@runid.guarded("train sft", ignore=("out", "resume", "stop_after", "save_every", "skip_invalid"))
def train_sft(cfg: SFTConfig) -> Path:
    from admemo.distributed import checkpoint as dck
    from admemo.distributed.env import init_distributed
    from admemo.distributed.parallel import Parallel, padded_count
    from admemo.rollout.engine import traj_marker_ids
    env = init_distributed()
    rank, world = env.rank, env.world
    if cfg.batch_size < world:
        raise AdmemoError(f"--batch-size {cfg.batch_size} is smaller than the {world} ranks: every rank needs a sample")
    seed_everything(cfg.io.seed)
    cfg.io.out.mkdir(parents=True, exist_ok=True)
    run_cfg = cfg  # as given (a resume below points init at the checkpoint)
    report = SkipReport()
    check_disjoint_splits(cfg.io.data)  # no clip in two splits (a leak into the test split)
    on_invalid = "skip" if cfg.io.skip_invalid else "raise"
    clips = list(itertools.islice(read_clips(cfg.io.data / "sft.parquet", on_invalid=on_invalid, report=report),
                                  cfg.io.max_clips))
    if not clips:
        raise AdmemoError(f"no SFT clips in {cfg.io.data / 'sft.parquet'}" + (f" ({report.summary()})" if report.count else ""))
    ckpt = find_checkpoint(cfg.io.out) if cfg.resume else None  # also finds a swap cut short by a kill
    resuming = ckpt is not None
    sharded = resuming and dck.is_sharded(ckpt)
    if resuming and not sharded:  # a full checkpoint is a model directory
        cfg = dataclasses.replace(cfg, init=ckpt)
    model = dck.load_skeleton(ckpt / "skeleton") if sharded else build_model(cfg, clips)  # sharded: weights below
    prior = getattr(model, "agent_spec", None)
    if cfg.cameras is None and prior is not None and prior.cameras is not None:
        # a saved model (a resume, or --init from a trained model) keeps the cameras it was trained with
        cams, fpc = tuple(prior.cameras), prior.camera_counts(len(prior.cameras))
    else:
        cams, fpc = data_cameras(clips[0], cfg.cameras, cfg.frames_per_camera)
    spec = spec_for(model, cfg.memory_mode, cfg.window).replace(cameras=list(cams), frames_per_camera=list(fpc),
                                                                response_order=cfg.response_order)
    stamp_model(model, spec, clips[0], "sft" if cfg.task == "agent" else "perception", cfg.io.out, config_to_dict(run_cfg))
    dev = env.device
    markers = traj_marker_ids(model)
    par = Parallel(model, cfg.dist, env)  # LoRA, gradient checkpointing, device, DDP / FSDP
    frames = [ClipFrames(c) for c in clips]
    data_world = world_of(clips[0])  # the world decides the rehearsal's episodes
    sample_kw = dict(c1=cfg.c1, c2=cfg.c2, perception=cfg.perception, task=cfg.task, memwrite_all=cfg.memwrite_all)
    index = [(ci, si) for ci, c in enumerate(clips) for si in range(count_samples(spec, c, **sample_kw))]
    steps_per_epoch = max(1, len(index) // cfg.batch_size)
    total = int(np.ceil(cfg.epochs * steps_per_epoch)) if cfg.max_steps is None else min(cfg.max_steps, int(np.ceil(cfg.epochs * steps_per_epoch)))
    opt = torch.optim.AdamW(par.param_groups([(model.vision_parameters(), cfg.lr_vision),
                                              (model.language_parameters(), cfg.optim.lr)]),
                            betas=cfg.betas, eps=cfg.eps, weight_decay=cfg.optim.weight_decay)
    # transformers' schedule: linear warm-up from 0 over warmup_steps, then cosine to min_lr_factor x lr
    sched = get_cosine_with_min_lr_schedule_with_warmup(opt, cfg.schedule.warmup_steps, total,
                                                        min_lr_rate=cfg.schedule.min_lr_factor)
    if rank == 0 and not resuming:
        from admemo.training.report import schedule_warnings
        schedule_warnings("train sft", total, cfg.schedule.warmup_steps, len(index), cfg.batch_size)
    step = dck.restore(ckpt, model, opt, sharded, sched) if resuming else 0
    lora = dict(r=cfg.dist.lora_rank, alpha=cfg.dist.lora_alpha, dropout=cfg.dist.lora_dropout) if cfg.dist.lora_rank else None
    save_sharded = cfg.dist.sharded_checkpoints() or lora is not None  # LoRA adapters resume from a sharded one
    logger = MetricLogger(cfg.io.out, resume=resuming, resume_step=step) if rank == 0 else None
    if rank == 0:  # one writer: two ranks renaming the same temporary file race
        save_config(cfg.io.out / "sft_config.json", run_cfg, command="train sft")
    cache: dict = {}

    def sample(ci, si):
        if ci not in cache:
            if len(cache) > 256:
                cache.clear()
            cache[ci] = clip_samples(spec, clips[ci], frames=frames[ci], **sample_kw)
        return cache[ci][si]

    bar = tqdm(total=total, initial=step, desc=f"sft[{cfg.memory_mode if cfg.task == 'agent' else cfg.task}]", disable=rank != 0)
    t0 = time.perf_counter()
    while step < total:
        t_step = time.perf_counter()
        epoch, b = divmod(step, steps_per_epoch)
        order = np.random.default_rng([cfg.io.seed, epoch]).permutation(len(index))
        chosen = order[b * cfg.batch_size:(b + 1) * cfg.batch_size]
        batch = [sample(*index[i]) for i in chosen]
        if cfg.memory_noise > 0 and cfg.memory_mode is MemoryMode.ours and cfg.task == "agent":
            batch = noisy_memory(spec, cfg, step, batch, [clips[index[i][0]] for i in chosen],
                                 [frames[index[i][0]] for i in chosen])
        if cfg.memory_dropout > 0 and cfg.memory_mode.feeds_own_entries and cfg.task == "agent":
            batch = dropped_memory(spec, cfg, step, batch, [clips[index[i][0]] for i in chosen],
                                   [frames[index[i][0]] for i in chosen])
        extra = rehearsal(model, cfg, step, data_world)
        # this rank's samples (batch and rehearsal) in micro-batches of similar length, each its own forward pass
        # (own padding); gradients add up before the one optimiser step, the loss is normalised by the batch's tokens
        parts, targets = step_parts(model, batch[rank::world] + extra[rank::world], cfg.micro_batches)
        local = [s for p in parts for s in p]
        ntok_local = torch.tensor(float(sum(len(t) for tp in targets for t in tp)), device=dev)
        ntok = ntok_local.clone()
        if world > 1:
            torch.distributed.all_reduce(ntok)
        opt.zero_grad(set_to_none=True)
        loss, per_tok = torch.zeros((), device=dev), []
        n_parts = padded_count(env, len(parts)) if par.fsdp else len(parts)  # FSDP: the same passes on every rank
        for j in range(n_parts):
            pad = j >= len(parts)  # a rank with fewer parts repeats its first one with weight 0
            part, tp = parts[0 if pad else j], targets[0 if pad else j]
            with par.sync(last=j == n_parts - 1):
                logp, mask = par([s.prompt for s in part], tp)
                w = torch.tensor([0.0 if pad else s.weight for s in part], device=dev, dtype=logp.dtype)
                tw = token_weights(part, tp, markers, cfg.traj_weight, logp.shape[1], dev)
                nll = -(logp * mask * (1.0 if tw is None else tw)).sum(1)
                part_loss = (w * nll).sum() / ntok * world  # DDP / FSDP average gradients over ranks
                part_loss.backward()
            if pad:
                continue
            loss = loss + part_loss.detach()
            plain = nll if tw is None else -(logp * mask).sum(1)  # the log shows the unweighted NLL
            per_tok.append((plain / mask.sum(1).clamp(min=1)).detach())
        per_tok = torch.cat(per_tok)
        gn = par.clip_grad_norm(cfg.optim.grad_clip)
        check_finite("train sft", step + 1, cfg.io.out, loss=loss, grad_norm=gn)  # NaN / inf: stop, checkpoint kept
        opt.step()
        sched.step()
        step += 1
        loss_all = loss.detach() / world  # this rank's share of the global-batch loss
        if world > 1:
            torch.distributed.all_reduce(loss_all)
        if logger:
            with torch.no_grad():
                kinds = {k: [i for i, s in enumerate(local) if s.kind == k] for k in ("driving", "vqa", "text_vqa", "perception")}
                logger.log(step, {"loss": float(loss_all), "grad_norm": float(gn),
                                  "lr": sched.get_last_lr()[-1], "tokens_per_s": float(ntok) * step / (time.perf_counter() - t0),
                                  "step_s": time.perf_counter() - t_step,
                                  **({"peak_mem_gb": torch.cuda.max_memory_allocated(dev) / 2**30} if dev.type == "cuda" else {}),
                                  **{f"nll_{k}": float(per_tok[v].mean()) if v else float("nan") for k, v in kinds.items()}})
            bar.update(1)
            bar.set_postfix(loss=f"{float(loss_all):.3f}")
        stop = cfg.stop_after is not None and step >= cfg.stop_after
        if step % cfg.save_every == 0 or step == total or stop:
            extra = {"memory_mode": cfg.memory_mode, "window": cfg.window}
            check_weights("train sft", step, cfg.io.out, model)  # never a checkpoint of NaN weights
            if save_sharded:
                dck.save_sharded(cfg.io.out, model, opt, sched, step, extra, env, lora)
            elif rank == 0:
                save_checkpoint(cfg.io.out, model, opt, sched, step, extra)
        if stop:
            bar.close()
            return cfg.io.out / "checkpoint"
    bar.close()
    if report.count and rank == 0:
        log.warning("train sft: %s", report.summary())
    par.save_model(cfg.io.out / "model")
    if rank == 0:
        logger.close()
    if world > 1:
        torch.distributed.barrier()
    return cfg.io.out / "model"
