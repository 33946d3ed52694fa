"""``admemo train rl``: Da Capo semi-closed-loop RL (Sec. 3.2) around the pure math in ``core``.

Each RL step: ``clips_per_step`` clips from the RL split, ``k`` rollouts each from the batched
engine (temperature 0.6, top-p 0.98), rewards (driving ``max(-0.2 ADE, -1)``, MCQ 0/1), advantages
of the chosen ``variant`` per clip, one sample row per (clip, rollout, step) with per-token
advantages by block. One epoch of updates over the rows in accumulation intervals of
``accum_rows`` rows (final partial interval flushed), each ending in an optimiser step, so later
intervals see pi_theta != pi_old and the PPO clip acts. pi_old log-probs are recomputed at the start
of the step; the sampler's log-probs give the truncated IS weight; the frozen pre-RL policy gives
the k3 KL. Logs what the paper plots (Fig. 12-13): mean reward, L2 (ADE), VQA accuracy, decode rate,
plus loss, KL, clip fraction and grad norm.

Across ranks (``torchrun``; ``--dist.*``, :mod:`admemo.distributed`): each rank rolls out its share of the step's
clips (a clip's K rollouts on one rank, :mod:`admemo.distributed.shard`), recomputes the pi_old and reference
log-probs of its rows, and the loss of every accumulation interval is normalised by the interval's global row
count, in one process's row order: N ranks make one process's updates (up to float summation order). That needs
rollouts that do not depend on which clips share a batch: ``--sampling-seeds per_request``. Generation goes to
a rollout engine (``--engine hf|vllm``, :mod:`admemo.rollout.engines`); weights are pushed to it before each
step's rollouts when it is not the trainer's own module.
"""

from __future__ import annotations

import itertools
import logging
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np
import torch
from tqdm import tqdm

from admemo import blocks, runid
from admemo.agent.memory import TRAINED_MODES, MemoryMode, TrainedMemoryMode
from admemo.blocks import Optim, RunIO, Sampling
from admemo.configfile import config_to_dict, save_config
from admemo.defaults import WINDOW
from admemo.distributed.config import ParallelConfig
from admemo.errors import AdmemoError
from admemo.metrics.core import ade_per_rollout
from admemo.models.loading import load_policy
from admemo.models.registry import stamp_model
from admemo.rollout.engine import run_rollouts
from admemo.schema.io import SkipReport, check_disjoint_splits, read_clips
from admemo.training.common import MetricLogger, find_checkpoint, save_checkpoint, seed_everything
from admemo.training.guards import check_finite, check_weights
from admemo.training.rl.core import dacapo_advantages, ppo_loss, token_advantages
from admemo.training.sft import spec_for

log = logging.getLogger(__name__)


@dataclass
class RLConfig:
    """``admemo train rl``: Da Capo on the RL split, starting from an SFT model."""

    init: Path
    """The SFT model directory (also the frozen KL reference)."""
    io: RunIO = field(default_factory=lambda: RunIO(out=Path("runs/rl")))
    """Reads DATA/rl.parquet; writes the run directory OUT: checkpoint/, metrics.csv, rl_config.json, and the final
    model/. The seed decides the clip sampling and the rollouts."""
    memory_mode: TrainedMemoryMode = MemoryMode.ours
    """Memory the rollouts carry (as the SFT model was trained)."""
    variant: Literal["dacapo", "capo", "capo_const", "grpo_traj"] = "dacapo"
    """Advantage estimator: Da Capo, Capo without std, Capo with constant scaling, trajectory-level GRPO."""
    window: int = WINDOW
    """Memory horizon T (entries)."""
    steps: int = 420
    """RL steps (each: rollouts on clips_per_step clips, then one epoch of updates)."""
    clips_per_step: int = 12
    """Clips sampled per RL step."""
    k: int = 12
    """Rollouts per clip (the group)."""
    lam: float = 0.5
    """lambda_VQA."""
    optim: Optim = field(default_factory=lambda: Optim(lr=3e-6))
    """AdamW (constant learning rate)."""
    betas: tuple[float, float] = (0.9, 0.999)
    """AdamW betas."""
    eps: float = 1e-6
    """AdamW epsilon."""
    accum_rows: int = 60
    """Sample rows per optimiser step (a multiple of micro_batch)."""
    eps_low: float = 0.20
    """PPO clip below: ratio >= 1 - eps_low."""
    eps_high: float = 0.28
    """PPO clip above: ratio <= 1 + eps_high."""
    kl_coef: float = 0.001
    """Weight of the k3 KL to the frozen SFT model."""
    is_cap: float = 2.0
    """Cap of the truncated importance weight (sampler vs pi_old)."""
    sampling: Sampling = field(default_factory=Sampling)
    """Decoding of the rollouts."""
    micro_batch: int = 20
    """Rows per forward pass (a divisor of accum_rows; the paper's 60-row intervals take 3)."""
    save_every: int = 20
    """Checkpoint every N RL steps (and at the end)."""
    resume: bool = False
    """Continue from OUT/checkpoint."""
    sampling_seeds: Literal["shared", "per_request"] = "shared"
    """Randomness of the rollouts: ``shared``, one generator for the step's batch (a rollout depends on the batch it
    is in); ``per_request``, a seed per (clip, rollout, step) from the step's seed (vLLM's per-request seed;
    :func:`admemo.rollout.engine.request_seed`): needed to split the rollouts over ranks."""
    engine: Literal["hf", "vllm"] = "hf"
    """Rollout engine: ``hf`` (the policy's batched generate) or ``vllm`` (vLLM's offline engine colocated on each
    rank's GPU, weights pushed before each step's rollouts; hf backbones, CUDA)."""
    vllm_gpu_memory: float = 0.3
    """vLLM's ``gpu_memory_utilization`` (its share of the GPU: weights + KV cache; the rest stays for training)."""
    vllm_sleep: bool = False
    """Put vLLM to sleep between generations (level 1: weights to CPU, KV cache freed)."""
    dist: ParallelConfig = field(default_factory=ParallelConfig)
    """Parallelism, precision, gradient checkpointing, LoRA and checkpoint format (docs/scale.md)."""

    @classmethod
    def presets(cls) -> dict:
        """Named defaults for ``--preset``: ``tiny`` (CPU) and ``paper`` (Table 7, the plain defaults);
        ``--init`` stays required."""
        from tyro import MISSING
        return {"tiny": cls.tiny_preset(init=MISSING), "paper": cls(init=MISSING)}

    @staticmethod
    def tiny_preset(**kw) -> "RLConfig":
        """CPU preset: larger learning rate, small groups and batches, window 30."""
        base = dict(steps=8, clips_per_step=4, k=6, lr=2e-4, accum_rows=192, micro_batch=64, window=30, max_new_tokens=48)
        base.update(kw)
        return blocks.build(RLConfig, **base)

    def run(self) -> Path:
        """Train, then log the end-of-run summary (:func:`admemo.training.report.run_summary`: the last step's
        reward, L2, VQA accuracy and decode rate)."""
        from admemo.training.report import run_summary
        t0 = time.perf_counter()
        path = train_rl(self)
        run_summary(f"train rl ({self.variant})", self.io.out, path, time.perf_counter() - t0,
                    ("reward", "l2", "vqa_acc", "decode_rate"))
        return path

    def __post_init__(self):
        from admemo import checks
        checks.choice(self, "memory_mode", MemoryMode, TRAINED_MODES)
        checks.at_least(self, 1, "steps", "clips_per_step", "window", "accum_rows", "micro_batch", "save_every")
        checks.at_least(self, 2, "k")  # a group of one has no baseline: every advantage would be 0
        checks.at_least(self, 0, "lam", "kl_coef")
        checks.unit_open(self, "eps_low")  # the ratio's lower clip 1 - eps_low must stay in (0, 1)
        checks.positive(self, "eps", "is_cap", "eps_high")
        if not all(0 <= b < 1 for b in self.betas):
            checks.fail(self, "betas", "two numbers in [0, 1)", self.betas)
        if self.accum_rows % self.micro_batch:
            raise AdmemoError(f"--accum-rows ({self.accum_rows}) must be a multiple of --micro-batch ({self.micro_batch})")
        checks.unit_open_closed(self, "vllm_gpu_memory")


def _rows(res, variant: str, lam: float):
    """Sample rows with per-token advantages; also the per-step metrics."""
    rows = []
    for c in range(len(res.clips)):
        rd, rv = res.rewards(c)
        a_d, a_m, a_v = dacapo_advantages(torch.from_numpy(rd), torch.from_numpy(rv), lam, variant)
        for r in (x for x in res.records if x.clip == c):
            blocks = torch.tensor([r.blocks])
            adv = token_advantages(blocks, a_d, a_m, a_v, torch.tensor([r.step]), torch.tensor([r.rollout]))[0]
            rows.append((r, adv.float()))
    return rows


def _score_rows(par, rows, micro, temperature, n_chunks=None) -> list[torch.Tensor]:
    """Per-row log-probs (len(ids),) of ``rows`` without gradients, ``micro`` rows per pass; ``n_chunks`` passes in
    all (FSDP: every rank runs as many; the extra ones repeat the first chunk and are dropped)."""
    chunks = [rows[i:i + micro] for i in range(0, len(rows), micro)]
    out = []
    for c in range(max(len(chunks), n_chunks or 0)):
        chunk = chunks[c] if c < len(chunks) else chunks[0]
        with torch.no_grad():
            lp, m = par.infer([r.prompt for r, _ in chunk], [r.ids for r, _ in chunk], temperature)
        if c < len(chunks):
            out.extend(lp[b][m[b]] for b in range(len(chunk)))
    return out


def _aligned(rows_vals: list[torch.Tensor], like: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Per-row values right-aligned into ``like``'s (B, L) layout; positions outside ``mask`` take ``like``'s own
    (detached) values, so they add nothing to any term of the loss."""
    out = like.detach().clone()
    L = like.shape[1]
    for b, v in enumerate(rows_vals):
        out[b, L - len(v):] = v.to(out.dtype)
    return torch.where(mask, out, like.detach())


def _step_rows(res, cfg, env, clip_pos):
    """This rank's rows with advantages, their global positions and the global row count."""
    from admemo.distributed.shard import global_positions, row_key
    rows = [r for r in _rows(res, cfg.variant, cfg.lam) if len(r[0].ids)]
    keys = [row_key(r.step, clip_pos[r.clip], r.rollout) for r, _ in rows]
    pos, total = global_positions(env, keys)
    order = sorted(range(len(rows)), key=lambda i: pos[i])
    return [rows[i] for i in order], [pos[i] for i in order], total


def _update(par, opt, cfg, env, rows, pos, total, old, refs, stats, step) -> int:
    """One epoch of PPO updates over the step's rows in intervals of ``accum_rows`` global rows (module docstring)."""
    from admemo.distributed.parallel import padded_count
    n_updates = 0
    for a in range(0, total, cfg.accum_rows):
        n_int = min(total, a + cfg.accum_rows) - a
        local = [i for i, p in enumerate(pos) if a <= p < a + n_int]
        chunks = [local[i:i + cfg.micro_batch] for i in range(0, len(local), cfg.micro_batch)]
        n_chunks = padded_count(env, max(1, len(chunks)))
        opt.zero_grad(set_to_none=True)
        for c in range(n_chunks):
            pad = c >= len(chunks)  # no rows of this interval here (or fewer chunks than another rank): weight 0
            idx = chunks[0] if chunks and pad else ([0] if pad else chunks[c])
            chunk = [rows[i] for i in idx]
            with par.sync(last=c == n_chunks - 1):
                lp, mask = par([r.prompt for r, _ in chunk], [r.ids for r, _ in chunk], cfg.sampling.temperature)
                old_lp, ref_lp = _aligned([old[i] for i in idx], lp, mask), _aligned([refs[i] for i in idx], lp, mask)
                adv = _aligned([ad for _, ad in chunk], torch.zeros_like(lp), mask)
                roll = _aligned([torch.tensor(r.logps) for r, _ in chunk], lp, mask)
                loss, st = ppo_loss(lp, old_lp, adv, mask, roll, ref_lp, cfg.eps_low, cfg.eps_high, cfg.kl_coef, cfg.is_cap)
                w = 0.0 if pad else len(idx) / n_int
                (loss * w * env.world).backward()  # DDP / FSDP average gradients over ranks
            if not pad:
                for k in ("kl", "clip_frac"):
                    stats[k] += st.get(k, 0.0) * len(idx) / total
                stats["loss"] += float(loss.detach()) * len(idx) / total
        stats["grad_norm"] += par.clip_grad_norm(cfg.optim.grad_clip)
        check_finite("train rl", step + 1, cfg.io.out, loss=stats["loss"], grad_norm=stats["grad_norm"])
        opt.step()
        n_updates += 1
    return n_updates


def _step_metrics(res, env) -> dict:
    """Reward, L2, VQA accuracy and decode rate over every rank's rollouts (sums and counts all-reduced)."""
    from admemo.distributed.env import all_sum
    drive = [r for r in res.records if r.step >= 0]
    vqa = [r for r in res.records if r.step < 0]
    ade = [float(ade_per_rollout(r.traj_xy[None], res.clips[r.clip].keyframes[r.step].future_xy_m)[0])
           for r in drive if r.traj_xy is not None]
    ok = [all(v == "ok" for v in r.status.values()) for r in res.records]
    s = all_sum(env, [sum(r.reward for r in drive), len(drive), sum(ade), len(ade), sum(r.reward for r in vqa), len(vqa),
                      sum(ok), len(ok)])
    mean = lambda x, n: x / n if n else float("nan")  # noqa: E731
    return {"reward": mean(s[0], s[1]), "l2": mean(s[2], s[3]), "vqa_acc": mean(s[4], s[5]),
            "decode_rate": mean(s[6], s[7]), "records": s[7]}


@runid.guarded("train rl", ignore=("out", "resume", "steps", "save_every", "skip_invalid"))
def train_rl(cfg: RLConfig) -> Path:
    from admemo.distributed import checkpoint as dck
    from admemo.distributed.env import all_sum, init_distributed
    from admemo.distributed.parallel import Parallel, padded_count
    from admemo.distributed.shard import rank_share
    from admemo.rollout.engines import make_engine
    env = init_distributed()
    if env.world > 1 and cfg.sampling_seeds != "per_request":
        raise AdmemoError(f"train rl on {env.world} ranks needs --sampling-seeds per_request (a shared generator's "
                          "rollouts depend on the batch, which the ranks split)")
    if env.world > cfg.clips_per_step:
        raise AdmemoError(f"--clips-per-step {cfg.clips_per_step} is smaller than the {env.world} ranks: every rank needs a clip")
    seed_everything(cfg.io.seed)
    cfg.io.out.mkdir(parents=True, exist_ok=True)
    report = SkipReport()
    check_disjoint_splits(cfg.io.data)  # no clip in two splits (a leak into the test split)
    on_invalid = "skip" if cfg.io.skip_invalid else "raise"
    clips = [c for c in itertools.islice(read_clips(cfg.io.data / "rl.parquet", on_invalid=on_invalid, report=report),
                                         cfg.io.max_clips) if c.mcq is not None]
    if not clips:
        raise AdmemoError(f"no RL clips with a question in {cfg.io.data / 'rl.parquet'}"
                          + (f" ({report.summary()})" if report.count else ""))
    ckpt = find_checkpoint(cfg.io.out) if cfg.resume else None  # also finds a swap cut short by a kill
    resuming = ckpt is not None
    sharded = resuming and dck.is_sharded(ckpt)
    model = dck.load_skeleton(ckpt / "skeleton") if sharded else load_policy(ckpt if resuming else cfg.init)
    ref = load_policy(cfg.init).eval()
    for p in ref.parameters():
        p.requires_grad_(False)
    # the SFT model's own format (cameras, frames, bins) with this run's memory mode and window
    spec = model.agent_spec.replace(memory_mode=cfg.memory_mode, window=cfg.window) if model.agent_spec is not None \
        else spec_for(model, cfg.memory_mode, cfg.window)
    stamp_model(model, spec, clips[0], "rl", cfg.io.out, config_to_dict(cfg))
    fsdp = env.group and cfg.dist.strategy == "fsdp"
    # the rollout engine: the trainer's own module, or (FSDP: a sharded module cannot generate) a plain copy
    infer = None
    if cfg.engine == "hf" and fsdp:
        import copy
        infer = copy.deepcopy(model).to(env.device).eval()
    par = Parallel(model, cfg.dist, env)
    ref_par = Parallel(ref, cfg.dist, env, train=False)
    opt = torch.optim.AdamW(par.param_groups([(list(model.parameters()), cfg.optim.lr)]), betas=cfg.betas, eps=cfg.eps,
                            weight_decay=cfg.optim.weight_decay)
    if cfg.engine == "vllm":  # built from the SFT model directory; the current weights are pushed before each step
        engine = make_engine("vllm", model, model_dir=cfg.init, gpu_memory_utilization=cfg.vllm_gpu_memory,
                             sleep=cfg.vllm_sleep, seed=env.rank)
    else:
        engine = make_engine("hf", model if infer is None else infer, colocated=infer is None)
    try:  # the engine is closed however the loop ends (the vllm engine's launcher variables end with it)
        step = dck.restore(ckpt, model, opt, sharded) if resuming else 0
        lora = dict(r=cfg.dist.lora_rank, alpha=cfg.dist.lora_alpha, dropout=cfg.dist.lora_dropout) if cfg.dist.lora_rank else None
        save_sharded = cfg.dist.sharded_checkpoints() or lora is not None
        logger = MetricLogger(cfg.io.out, resume=resuming, resume_step=step) if env.main else None
        if env.main:
            save_config(cfg.io.out / "rl_config.json", cfg, command="train rl")
        bar = tqdm(total=cfg.steps, initial=step, desc=f"rl[{cfg.variant}/{cfg.memory_mode}]", disable=not env.main)
        while step < cfg.steps:
            t0 = time.perf_counter()
            rng = np.random.default_rng([cfg.io.seed, step])
            batch = [clips[i] for i in rng.choice(len(clips), min(cfg.clips_per_step, len(clips)), replace=False)]
            seed = int(rng.integers(2**31))
            mine = rank_share(len(batch), env)  # a clip's K rollouts stay together on one rank
            if not getattr(engine, "colocated", False):
                engine.sync_weights(par.named_weights())  # the weights of the last update, before this step's rollouts
            model.eval()
            res = run_rollouts(model, spec, [batch[i] for i in mine], cfg.k, cfg.sampling.temperature, cfg.sampling.top_p,
                               None if cfg.sampling_seeds == "per_request" else torch.Generator().manual_seed(seed),
                               cfg.sampling.max_new_tokens, engine=engine, seed=seed if cfg.sampling_seeds == "per_request" else None)
            t_roll = time.perf_counter() - t0
            rows, pos, total = _step_rows(res, cfg, env, mine)
            n_score = padded_count(env, -(-len(rows) // cfg.micro_batch)) if fsdp else None
            old = _score_rows(par, rows, cfg.micro_batch, cfg.sampling.temperature, n_score)
            refs = _score_rows(ref_par, rows, cfg.micro_batch, cfg.sampling.temperature, n_score)
            model.train()
            stats = {"loss": 0.0, "kl": 0.0, "clip_frac": 0.0, "grad_norm": 0.0}
            n_updates = _update(par, opt, cfg, env, rows, pos, total, old, refs, stats, step) if total else 0
            stats["grad_norm"] /= max(1, n_updates)
            stats.update(zip(("loss", "kl", "clip_frac"), all_sum(env, [stats["loss"], stats["kl"], stats["clip_frac"]])))
            step += 1
            m = _step_metrics(res, env)
            if logger:
                logger.log(step, {**stats, **{k: v for k, v in m.items() if k != "records"},
                                  "rollouts_per_s": m["records"] / t_roll, "step_s": time.perf_counter() - t0})
            bar.update(1)
            if step % cfg.save_every == 0 or step == cfg.steps:
                check_weights("train rl", step, cfg.io.out, model)  # never a checkpoint of NaN weights
                if save_sharded:
                    dck.save_sharded(cfg.io.out, model, opt, None, step, {"variant": cfg.variant}, env, lora)
                elif env.main:
                    save_checkpoint(cfg.io.out, model, opt, None, step, {"variant": cfg.variant})
        bar.close()
    finally:
        engine.close()
    if logger:
        logger.close()
    if report.count and env.main:
        log.warning("train rl: %s", report.summary())
    par.save_model(cfg.io.out / "model")
    if env.group:
        torch.distributed.barrier()
    return cfg.io.out / "model"
