"""``admemo eval``: semi-closed-loop evaluation over the test split (Sec. 4.1 settings).

K rollouts per clip with their own memories (temperature 0.6, top-p 0.98), the all-way-stop
metrics on keyframes before the ground-truth stop (the ego's last stop in the clip, found with the
App. B.1 rule that the metrics use: speed < 0.5 m/s for >= 0.2 s; :func:`before_stop_mask`), MCQ accuracy over (clip, rollout) answers and decode success rates per
part. Writes ``predictions.npz`` (docs/format.md), ``metrics.json`` and ``metrics.md``.
"""

from __future__ import annotations

import dataclasses
import itertools
import logging
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np
import torch
from tqdm import tqdm

from admemo.cli.configfile import save_config
from admemo.defaults import MAX_NEW_TOKENS, ROLLOUTS, TEMPERATURE, TOP_P
from admemo.errors import AdmemoError
from admemo.eval.memory import memory_report, own_entries
from admemo.geometry import METRICS, stop_runs, track_speeds
from admemo.metrics.language import correct_mask
from admemo.metrics.predictions import metrics_from_predictions, save_predictions
from admemo.metrics.table import markdown_table
from admemo.models.card import record_eval
from admemo.models.loading import load_policy
from admemo.models.registry import check_frame_sizes
from admemo.rollout.engine import run_rollouts
from admemo.schema.clip import FUTURE_STEPS, Clip
from admemo.schema.io import SkipReport, read_clips
from admemo.training.common import write_json
from admemo.training.sft import spec_for

log = logging.getLogger(__name__)


@dataclass
class EvalConfig:
    """``admemo eval``: evaluate a model on the test split (the agent format comes from the model)."""

    model: Path
    """Saved model directory (its admemo_model.json gives the memory mode, horizon and format)."""
    data: Path = Path("data/allway")
    """Dataset directory (reads SPLIT.parquet)."""
    out: Path | None = None
    """Output directory (default: MODEL/eval-<memory_mode>)."""
    memory_mode: Literal["none", "cot", "ours", "reference"] | None = None
    """Memory the prompts show (default: the model's). "reference" (an eval-time choice) feeds the curated text."""
    reference_kind: Literal["memory", "cot"] | None = None
    """With --memory-mode reference: curated memory (AD-Memo) or curated CoT (CoT-as-memory); default: "cot" for
    a model trained with CoT memory, else "memory"."""
    rollouts: int = ROLLOUTS
    """K: rollouts per clip, each with its own memory."""
    horizon: int | None = None
    """Memory horizon T (entries; default: the model's window)."""
    temperature: float = TEMPERATURE
    """Sampling temperature (0 = greedy)."""
    top_p: float = TOP_P
    """Nucleus threshold, in (0, 1]."""
    split: str = "test"
    """Split file to evaluate (SPLIT.parquet in --data)."""
    clips_per_batch: int = 16
    """Clips rolled out together (memory vs speed)."""
    max_clips: int | None = None
    """Evaluate only the first N clips (default: all)."""
    max_new_tokens: int = MAX_NEW_TOKENS
    """Most tokens per generated response."""
    bootstrap: int = 1000
    """Bootstrap resamples over clips for the 95% CIs (0: none)."""
    name: str = "model"
    """Row name in the table and the model card."""
    seed: int = 0
    """Seed of the rollouts and the bootstrap."""
    skip_invalid: bool = False
    """Skip invalid clips (counted, reasons listed at the end) instead of refusing the file."""

    def __post_init__(self):
        from admemo.cli import checks
        checks.at_least(self, 1, "rollouts", "clips_per_batch", "max_clips", "max_new_tokens")
        checks.at_least(self, 0, "horizon", "temperature", "bootstrap")
        checks.unit_open_closed(self, "top_p")

    def run(self) -> dict:
        return evaluate(self)


def resolve_eval_spec(policy, cfg: EvalConfig):
    """The :class:`AgentSpec` to evaluate with: the model's saved spec with the flags given on top.

    Without a saved spec (a model saved before admemo_model.json, or a base model) the memory mode and
    horizon must be given; the format (bins, strides) then comes from the model's config as before."""
    saved = getattr(policy, "agent_spec", None)
    if saved is None:
        missing = [f"--{f.replace('_', '-')}" for f in ("memory_mode", "horizon") if getattr(cfg, f) is None]
        if missing:
            raise AdmemoError(f"{cfg.model}: the model records no agent format (no agent_spec in admemo_model.json); "
                              f"pass {' and '.join(missing)}")
        return spec_for(policy, cfg.memory_mode, cfg.horizon, cfg.reference_kind or "memory")
    mode = cfg.memory_mode or saved.memory_mode
    kind = cfg.reference_kind
    if kind is None:
        kind = ("cot" if saved.memory_mode == "cot" else "memory") if mode == "reference" and saved.memory_mode != "reference" \
            else saved.reference_kind
    return saved.replace(memory_mode=mode, window=saved.window if cfg.horizon is None else cfg.horizon, reference_kind=kind)


def before_stop_mask(clip: Clip) -> np.ndarray:
    """(n,) bool: keyframes whose t0 is before the ego's (last) ground-truth stop starts.

    The stop is App. B.1's (``geometry.METRICS``: speed < 0.5 m/s for >= 0.2 s), on the speeds the
    metrics use: finite differences of the ego positions at 10 Hz. Timeline speed sample ``s`` covers
    ``(t_{s-1}, t_s]``, so a stop run starting at sample ``s`` starts at ``t_{s-1}``, and keyframe ``t0``
    is before it when ``index < s - 1`` (the metrics' "stop starts after t0": first stop sample >= 1).
    The last stop is the one at the crossing (earlier ones are queueing).
    """
    runs = stop_runs(track_speeds(clip.ego.xyz_m[:, :2]), METRICS, valid=np.asarray(clip.ego.valid, bool))
    if not runs:
        return np.zeros(len(clip.keyframes), bool)
    start = runs[-1][0]
    return np.array([kf.index < start - 1 for kf in clip.keyframes], bool)


def evaluate(cfg: EvalConfig, policy=None) -> dict:
    policy = policy or load_policy(cfg.model)
    policy.eval()
    spec = resolve_eval_spec(policy, cfg)
    cfg = dataclasses.replace(cfg, memory_mode=spec.memory_mode, horizon=spec.window, reference_kind=spec.reference_kind)
    out = cfg.out or Path(cfg.model) / f"eval-{cfg.memory_mode}"
    out.mkdir(parents=True, exist_ok=True)
    save_config(out / "eval_config.json", cfg, command="eval")
    report = SkipReport()
    clips = list(itertools.islice(read_clips(cfg.data / f"{cfg.split}.parquet", on_invalid="skip" if cfg.skip_invalid else "raise",
                                             report=report), cfg.max_clips))
    if not clips:
        raise AdmemoError(f"no clips to evaluate in {cfg.data / f'{cfg.split}.parquet'}" + (f" ({report.summary()})" if report.count else ""))
    check_frame_sizes(policy, clips[0], spec)
    gen = torch.Generator().manual_seed(cfg.seed)
    K = cfg.rollouts
    pred, gt, lp, valid, cidx, sel = [], [], [], [], [], []
    chosen, correct, n_opts, mcq_clip, ok = [], [], [], [], []
    own: list = []
    bar = tqdm(total=len(clips), desc=f"eval[{cfg.memory_mode}]", unit="clip")
    for b0 in range(0, len(clips), cfg.clips_per_batch):
        batch = clips[b0:b0 + cfg.clips_per_batch]
        res = run_rollouts(policy, spec, batch, K, cfg.temperature, cfg.top_p, gen, cfg.max_new_tokens)
        own.extend(own_entries(res))  # each rollout's written memory, for the memory metrics (H5b)
        for c, clip in enumerate(batch):
            n = len(clip.keyframes)
            p = np.zeros((n, K, FUTURE_STEPS, 2))
            v = np.zeros((n, K), bool)
            l = np.zeros((n, K))
            for r in res.driving(c):
                if r.traj_xy is not None:
                    p[r.step, r.rollout], v[r.step, r.rollout] = r.traj_xy, True
                l[r.step, r.rollout] = sum(r.logps)
                ok.extend(s == "ok" for key, s in r.status.items() if key in ("cot", "memory", "traj"))
            pred.append(p), valid.append(v), lp.append(l)
            gt.append(np.stack([kf.future_xy_m for kf in clip.keyframes]))
            cidx.append(np.full(n, b0 + c)), sel.append(before_stop_mask(clip))
            if clip.mcq is not None:
                ans = np.full(K, -1)
                for r in res.records:
                    if r.clip == c and r.step < 0:
                        ans[r.rollout] = r.answer
                        ok.append(r.status.get("answer") == "ok")
                chosen.append(ans)
                correct.append(clip.mcq.correct)
                n_opts.append(len(clip.mcq.options))
                mcq_clip.append(b0 + c)
        bar.update(len(batch))
    bar.close()
    allkf = {"pred_xy": np.concatenate(pred), "gt_xy": np.concatenate(gt), "logp": np.concatenate(lp),
             "pred_valid": np.concatenate(valid), "clip_index": np.concatenate(cidx)}
    m = np.concatenate(sel)
    arrays = {k: v[m] for k, v in allkf.items()}
    # MCQ: (C, K) chosen indices and a (C, O) bool mask, O = the most options of any question (padding is False)
    arrays.update(mcq_chosen=np.array(chosen, np.int64).reshape(-1, K), mcq_correct=correct_mask(correct, n_opts),
                  mcq_clip_index=np.array(mcq_clip, np.int64), decode_ok=np.array(ok, bool))
    save_predictions(out / "predictions.npz", **arrays)
    save_predictions(out / "predictions_all_keyframes.npz", **allkf)  # every keyframe, for figures
    res_m, cis = metrics_from_predictions(arrays, n_boot=cfg.bootstrap, seed=cfg.seed)
    # -- memory itself (issue 10 item 5, admemo.eval.memory): fidelity of the written memory, rule-based reader
    try:
        mem_m, mem_ci = memory_report(clips, own, spec, cfg.bootstrap, cfg.seed)
        res_m.update(mem_m), cis.update(mem_ci)
        memory_error = None
    except ValueError as e:  # reference memory outside the grammar (a dataset built before it): say so, keep the rest
        memory_error = str(e)
        log.warning("eval: no memory metrics: %s", e)
    # -- end of memory metrics
    all_m, _ = metrics_from_predictions({**allkf, "decode_ok": arrays["decode_ok"]})
    table = markdown_table({cfg.name: res_m}, cis={cfg.name: cis} if cis else None)
    (out / "metrics.md").write_text(table + "\n")
    summary = {"metrics": res_m, "ci95": cis, "all_keyframes": all_m, "keyframes_before_stop": int(m.sum()),
               "clips": len(clips), "memory_mode": cfg.memory_mode, "rollouts": K, "horizon": cfg.horizon}
    if memory_error:
        summary["memory_metrics_error"] = memory_error
    write_json(out / "metrics.json", summary)
    print(table)
    if report.count:
        log.warning("eval: %s", report.summary())
    record_eval(cfg.model, out, {**summary, "reference_kind": cfg.reference_kind}, cfg.name, cfg.split)
    return summary
