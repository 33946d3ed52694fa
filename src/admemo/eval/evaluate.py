"""``admemo eval``: semi-closed-loop evaluation over the test split (Sec. 4.1 settings).

K rollouts per clip with their own memories (temperature 0.6, top-p 0.98), the all-way-stop
metrics on keyframes before the ground-truth stop (the ego's last stop in the clip, found from its
speed with the App. D.1 rule), MCQ accuracy over (clip, rollout) answers and decode success rates per
part. Writes ``predictions.npz`` (docs/format.md), ``metrics.json`` and ``metrics.md``.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np
import torch
from tqdm import tqdm

from admemo.curation.allway import stop_runs
from admemo.metrics.predictions import metrics_from_predictions, save_predictions
from admemo.metrics.table import markdown_table
from admemo.models.loading import load_policy
from admemo.rollout.engine import run_rollouts
from admemo.schema.clip import Clip
from admemo.schema.io import read_clips
from admemo.training.common import write_json
from admemo.training.sft import spec_for


@dataclass
class EvalConfig:
    """``admemo eval``: evaluate a model on the test split."""

    model: Path
    data: Path = Path("data/allway")
    out: Path | None = None
    """Output directory (default: MODEL/eval-<memory_mode>)."""
    memory_mode: Literal["none", "cot", "ours", "reference"] = "ours"
    reference_kind: Literal["memory", "cot"] = "memory"
    """With --memory-mode reference: curated memory (AD-Memo) or curated CoT (CoT-as-memory)."""
    rollouts: int = 6
    horizon: int = 50
    """Memory horizon T (entries)."""
    temperature: float = 0.6
    top_p: float = 0.98
    split: str = "test"
    clips_per_batch: int = 16
    max_clips: int | None = None
    max_new_tokens: int = 64
    bootstrap: int = 1000
    name: str = "model"
    seed: int = 0

    def run(self) -> dict:
        return evaluate(self)


def before_stop_mask(clip: Clip) -> np.ndarray:
    """(n,) keyframes whose t0 is before the ego's (last) ground-truth stop starts."""
    runs = stop_runs(clip.ego.speed_mps)
    if not runs:
        return np.zeros(len(clip.keyframes), bool)
    start = runs[-1][0]
    return np.array([kf.index < start for kf in clip.keyframes])


def evaluate(cfg: EvalConfig, policy=None) -> dict:
    out = cfg.out or Path(cfg.model) / f"eval-{cfg.memory_mode}"
    out.mkdir(parents=True, exist_ok=True)
    policy = policy or load_policy(cfg.model)
    policy.eval()
    spec = spec_for(policy, cfg.memory_mode, cfg.horizon, cfg.reference_kind)
    clips = list(itertools.islice(read_clips(cfg.data / f"{cfg.split}.parquet"), cfg.max_clips))
    gen = torch.Generator().manual_seed(cfg.seed)
    K = cfg.rollouts
    pred, gt, lp, valid, cidx, sel = [], [], [], [], [], []
    chosen, correct, ok = [], [], []
    bar = tqdm(total=len(clips), desc=f"eval[{cfg.memory_mode}]", unit="clip")
    for b0 in range(0, len(clips), cfg.clips_per_batch):
        batch = clips[b0:b0 + cfg.clips_per_batch]
        res = run_rollouts(policy, spec, batch, K, cfg.temperature, cfg.top_p, gen, cfg.max_new_tokens)
        for c, clip in enumerate(batch):
            n = len(clip.keyframes)
            p = np.zeros((n, K, 64, 2))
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
                correct.append(np.isin(np.arange(6), clip.mcq.correct) & (np.arange(6) < len(clip.mcq.options)))
        bar.update(len(batch))
    bar.close()
    allkf = {"pred_xy": np.concatenate(pred), "gt_xy": np.concatenate(gt), "logp": np.concatenate(lp),
             "pred_valid": np.concatenate(valid), "clip_index": np.concatenate(cidx)}
    m = np.concatenate(sel)
    arrays = {k: v[m] for k, v in allkf.items()}
    arrays.update(mcq_chosen=np.array(chosen).reshape(-1, K), mcq_correct=np.array(correct).reshape(-1, 6),
                  decode_ok=np.array(ok, bool))
    save_predictions(out / "predictions.npz", **arrays)
    save_predictions(out / "predictions_all_keyframes.npz", **allkf)  # every keyframe, for figures
    res_m, cis = metrics_from_predictions(arrays, n_boot=cfg.bootstrap, seed=cfg.seed)
    all_m, _ = metrics_from_predictions({**allkf, "decode_ok": arrays["decode_ok"]})
    table = markdown_table({cfg.name: res_m}, cis={cfg.name: cis} if cis else None)
    (out / "metrics.md").write_text(table + "\n")
    summary = {"metrics": res_m, "ci95": cis, "all_keyframes": all_m, "keyframes_before_stop": int(m.sum()),
               "clips": len(clips), "memory_mode": cfg.memory_mode, "rollouts": K, "horizon": cfg.horizon}
    write_json(out / "metrics.json", summary)
    print(table)
    return summary
