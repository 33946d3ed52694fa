"""``admemo reproduce --preset quick|full --out DIR``: the paper's all-way-stop tables from scratch.

Stages (each writes a ``done`` marker; a killed run started again skips finished stages):
data -> SFT (none, cot, ours) -> eval of the SFT rows and the reference-memory rows -> Da Capo on
each SFT model and the ablations on AD-Memo (capo, capo_const, grpo_traj) -> eval -> tables
(Table 1 and 2 analogues with bootstrap 95% CIs over clips), decode-rate table, RL curves, the
memory-horizon ablation (App. E) and a qualitative figure.
"""

from __future__ import annotations

import dataclasses
import json
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np
import torch

from admemo.data.allway import BuildConfig, build
from admemo.eval.evaluate import EvalConfig, evaluate
from admemo.metrics.table import markdown_table
from admemo.training.common import write_json
from admemo.training.rl.trainer import RLConfig, train_rl
from admemo.training.sft import SFTConfig, train_sft

TINY_MODEL = dict(hidden_size=96, num_layers=3, num_heads=4, intermediate_size=256)


@dataclass
class Preset:
    clips: int
    sft: dict
    rl: dict
    eval: dict
    horizons: tuple[int, ...]
    horizon_clips: int
    window: int


PRESETS = {
    "quick": Preset(clips=100, sft=dict(epochs=2.0, tiny=TINY_MODEL), rl=dict(steps=2, clips_per_step=4, k=6),
                    eval=dict(rollouts=6, clips_per_batch=20, max_new_tokens=48, bootstrap=500),
                    horizons=(2, 8, 30), horizon_clips=6, window=30),
    "full": Preset(clips=3000, sft=dict(epochs=2.0), rl=dict(steps=100, clips_per_step=12, k=12),
                   eval=dict(rollouts=6, clips_per_batch=32, max_new_tokens=64, bootstrap=1000),
                   horizons=(2, 5, 10, 20, 30, 50), horizon_clips=100, window=50),
}

SFT_ROWS = (("No mem. (SFT only)", "none", "none", "memory"), ("CoT mem. (SFT only)", "cot", "cot", "memory"),
            ("AD-Memo (SFT only)", "ours", "ours", "memory"), ("CoT mem. (SFT+ref. mem)", "cot", "reference", "cot"),
            ("AD-Memo (SFT+ref. mem)", "ours", "reference", "memory"))
RL_ROWS = (("No mem. (SFT+Da Capo)", "none", "dacapo"), ("CoT mem. (SFT+Da Capo)", "cot", "dacapo"),
           ("AD-Memo (Ours)", "ours", "dacapo"))
ABLATION_ROWS = (("Da Capo (Ours)", "dacapo"), ("Capo (no std)", "capo"), ("Capo + const. scaling", "capo_const"),
                 ("GRPO (traj-level reward)", "grpo_traj"))
TABLE1_KEYS = ["min_ade", "avg_ade", "ml_ade", "stop_sr", "go_sr", "d_pos", "d_dur", "roll", "mcq_acc"]


@dataclass
class ReproduceConfig:
    """``admemo reproduce``: build data, train and evaluate every row of Tables 1-2 on the embedded world."""

    preset: Literal["quick", "full"] = "quick"
    out: Path = Path("runs/reproduce")
    seed: int = 0
    workers: int = 2
    """Processes for the data build."""
    overrides: dict = field(default_factory=dict)
    """Preset field overrides (for the reduced CI test)."""

    def run(self) -> dict:
        return reproduce(self)


def _stage(out: Path, name: str, fn, times: dict):
    marker = out / "stages" / f"{name}.done"
    if marker.exists():
        times[name] = json.loads(marker.read_text())["seconds"]
        return
    t = time.perf_counter()
    fn()
    marker.parent.mkdir(parents=True, exist_ok=True)
    marker.write_text(json.dumps({"seconds": time.perf_counter() - t}))
    times[name] = time.perf_counter() - t
    print(f"[reproduce] {name}: {times[name]:.1f} s", flush=True)


def reproduce(cfg: ReproduceConfig) -> dict:
    p = dataclasses.replace(PRESETS[cfg.preset], **cfg.overrides)
    out, data = cfg.out, cfg.out / "data"
    out.mkdir(parents=True, exist_ok=True)
    torch.set_num_threads(max(1, torch.get_num_threads()))
    times: dict[str, float] = {}
    tiny = cfg.preset == "quick" or "tiny" in p.sft
    _stage(out, "data", lambda: build(BuildConfig(out=data, clips=p.clips, seed=cfg.seed, workers=cfg.workers)), times)
    for mode in ("none", "cot", "ours"):
        mk = SFTConfig.tiny_preset if tiny else SFTConfig
        _stage(out, f"sft_{mode}", lambda mode=mode: train_sft(mk(data=data, out=out / f"sft_{mode}", memory_mode=mode,
                                                                     seed=cfg.seed, window=p.window, **p.sft)), times)

    def ev(model_dir: Path, mode: str, ref_kind: str, tag: str, **kw):
        o = out / "eval" / tag
        _stage(out, f"eval_{tag}", lambda: evaluate(EvalConfig(model=model_dir, data=data, out=o, memory_mode=mode,
                                                                 reference_kind=ref_kind, horizon=kw.pop("horizon", p.window),
                                                                 seed=cfg.seed, name=tag, **{**p.eval, **kw})), times)
        return json.loads((o / "metrics.json").read_text())

    results, cis = {}, {}
    for name, trained, mode, ref_kind in SFT_ROWS:
        r = ev(out / f"sft_{trained}" / "model", mode, ref_kind, f"sft_{trained}_{mode}")
        results[name], cis[name] = r["metrics"], r["ci95"]
    mk_rl = RLConfig.tiny_preset if tiny else RLConfig
    rl_runs = {}
    for name, mode, variant in RL_ROWS + tuple((n, "ours", v) for n, v in ABLATION_ROWS[1:]):
        tag = f"rl_{mode}_{variant}"
        rl_runs[tag] = out / tag
        _stage(out, tag, lambda mode=mode, variant=variant, tag=tag: train_rl(mk_rl(
            init=out / f"sft_{mode}" / "model", data=data, out=out / tag, memory_mode=mode, variant=variant,
            seed=cfg.seed, window=p.window, **p.rl)), times)
        r = ev(out / tag / "model", mode, "memory", tag)
        results[name] = r["metrics"]
        cis[name] = r["ci95"]
    t1_rows = [n for n, *_ in SFT_ROWS] + [n for n, *_ in RL_ROWS]
    table1 = markdown_table({n: results[n] for n in t1_rows}, TABLE1_KEYS, {n: cis[n] for n in t1_rows})
    abl = {"Da Capo (Ours)": results["AD-Memo (Ours)"], **{n: results[n] for n, _ in ABLATION_ROWS[1:]},
           "AD-Memo (SFT only)": results["AD-Memo (SFT only)"]}
    abl_ci = {"Da Capo (Ours)": cis["AD-Memo (Ours)"], **{n: cis[n] for n, _ in ABLATION_ROWS[1:]},
              "AD-Memo (SFT only)": cis["AD-Memo (SFT only)"]}
    table2 = markdown_table(abl, TABLE1_KEYS, abl_ci)
    decode = "| Model | Decode success rate |\n|---|---|\n" + "\n".join(
        f"| {n} | {100 * results[n].get('decode_rate', float('nan')):.2f}% |" for n in results)
    # memory horizon ablation (App. E) on the RL models with memory
    hz = {}
    for tag, mode in (("rl_ours_dacapo", "ours"), ("rl_cot_dacapo", "cot")):
        hz[mode] = []
        for T in p.horizons:
            r = ev(out / tag / "model", mode, "memory", f"horizon_{mode}_T{T}", horizon=T, max_clips=p.horizon_clips,
                   bootstrap=0)
            hz[mode].append(r["metrics"])
    _figures(out, rl_runs, hz, p.horizons, data)
    md = (f"# admemo reproduce --preset {cfg.preset}\n\n## Table 1 analogue (all-way stop, keyframes before the GT stop; "
          f"95% bootstrap CIs over clips)\n\n{table1}\n\n## Table 2 analogue (Da Capo ablation)\n\n{table2}\n\n"
          f"## Decode success rate\n\n{decode}\n\n## Wall time per stage (s)\n\n" +
          "\n".join(f"- {k}: {v:.1f}" for k, v in times.items()) + f"\n- total: {sum(times.values()):.1f}\n")
    (out / "tables.md").write_text(md)
    write_json(out / "results.json", {"results": results, "ci95": cis, "stage_seconds": times, "horizon": hz,
                                      "horizons": list(p.horizons)})
    print(md)
    return results


def _figures(out: Path, rl_runs: dict, hz: dict, horizons, data: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from admemo.viz.curves import plot_runs
    plot_runs(rl_runs, out / "rl_curves.png")
    keys = ["min_ade", "avg_ade", "go_sr", "mcq_acc"]
    fig, axes = plt.subplots(1, len(keys), figsize=(12, 2.8))
    for mode, rows in hz.items():
        for ax, k in zip(axes, keys):
            ax.plot(horizons, [r.get(k, np.nan) for r in rows], marker="o", label="AD-Memo" if mode == "ours" else "CoT-as-memory")
    for ax, k in zip(axes, keys):
        ax.set(title=k, xlabel="memory horizon T (keyframes)")
    axes[0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out / "memory_horizon.png", dpi=110)
    plt.close(fig)
    _qualitative(out, data)


def _qualitative(out: Path, data: Path) -> None:
    """Frames at a co-wait moment, memory timeline, and ML trajectories of the three RL models vs GT."""
    from admemo.metrics.predictions import load_predictions
    from admemo.schema.io import read_clips
    from admemo.viz.clip_figure import clip_figure

    clips = list(read_clips(data / "test.parquet"))
    preds = {name: load_predictions(out / "eval" / tag / "predictions_all_keyframes.npz")
             for name, tag in (("no memory", "rl_none_dacapo"), ("CoT as memory", "rl_cot_dacapo"), ("AD-Memo", "rl_ours_dacapo"))}
    # the clip with the longest co-wait, at the keyframe in the middle of the ego's wait
    ci = int(np.argmax([c.meta.get("cowait_s", 0) for c in clips]))
    clip = clips[ci]
    arr, go = clip.meta.get("arrivals", {}).get("ego"), clip.meta.get("goes", {}).get("ego")
    t_kf = np.array([clip.ego.t_s[k.index] for k in clip.keyframes])
    mid = 0.5 * (arr + go) if arr is not None and go is not None else t_kf[len(t_kf) // 2]
    k_local = int(np.argmin(np.abs(t_kf - mid)))
    first = next(iter(preds.values()))
    rows = np.flatnonzero(first["clip_index"] == ci)
    if len(rows) <= k_local:
        return
    row = rows[k_local]
    trajs = {}
    for name, d in preds.items():
        lp = np.where(d["pred_valid"][row], d["logp"][row], -np.inf)
        if np.isfinite(lp).any():
            trajs[name] = d["pred_xy"][row, int(np.argmax(lp))]  # the most likely rollout
    clip_figure(clip, out / "qualitative.png", trajectories_at=trajs, at_keyframe=k_local)
