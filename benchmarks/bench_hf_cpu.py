"""A real-architecture HF backbone of >= 0.5B parameters (Qwen2.5-VL, random weights from a config, no download)
through admemo's own SFT and Da Capo code on CPU with gradient checkpointing: 2 SFT steps, 1 RL step.

    python benchmarks/bench_hf_cpu.py [--out runs/bench_hf_cpu] [--data DIR]

Not a test (minutes on 2 cores, ~12 GB of memory): it shows that the training path a GPU run takes
(``train_sft`` / ``train_rl`` with ``--backend hf``, ``--dist.grad-checkpointing``) runs a model of this size. The
language model has Qwen2.5-0.5B's sizes (hidden 896, 24 layers, 14 heads, 2 KV heads, MLP 4864, the 151936-row
vocabulary) and the vision tower 4 of Qwen2.5-VL's blocks; prompts show one front frame per keyframe to keep the
CPU time in minutes.
"""

from __future__ import annotations

import argparse
import csv
import resource
import shutil
import time
from pathlib import Path

import hf_config_model

HALF_B = dict(hidden_size=896, intermediate_size=4864, num_hidden_layers=24, num_attention_heads=14, num_key_value_heads=2,
              rope_scaling={"type": "mrope", "mrope_section": [8, 12, 12]},  # head dim 64 (Qwen2.5-VL's split, halved)
              vision_config=dict(depth=4, out_hidden_size=896, fullatt_block_indexes=[3]))


def rows(run: Path) -> list[dict]:
    with open(run / "metrics.csv") as f:
        return list(csv.DictReader(f))


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("runs/bench_hf_cpu"))
    ap.add_argument("--data", type=Path)
    a = ap.parse_args()
    from admemo import blocks
    from admemo.data.allway import BuildConfig, build
    from admemo.distributed.config import ParallelConfig
    from admemo.schema import read_clips
    from admemo.training.rl.trainer import RLConfig, train_rl
    from admemo.training.sft import SFTConfig, train_sft
    a.out.mkdir(parents=True, exist_ok=True)
    data = a.data or a.out / "data"
    if a.data is None and not (data / "manifest.json").exists():
        build(BuildConfig(out=data, clips=5, seed=3, shard_size=5))
    clips = list(read_clips(data / "sft.parquet"))
    t = time.perf_counter()
    policy = hf_config_model.build(overrides=HALF_B, clips=clips)
    n = hf_config_model.n_params(policy)
    print(f"backbone: Qwen2.5-VL architecture, {n / 1e9:.3f} B parameters (built in {time.perf_counter() - t:.0f} s)", flush=True)
    assert n >= 5e8, n
    policy.save_pretrained(a.out / "init")
    del policy
    cam = clips[0].cameras[0].name
    dist = ParallelConfig(grad_checkpointing=True)
    t = time.perf_counter()
    sft = train_sft(blocks.build(SFTConfig, init=a.out / "init", backend="hf", data=data, out=a.out / "sft", batch_size=2, max_steps=2,
                              warmup_steps=1, window=4, cameras=(cam,), frames_per_camera=(1,), lr=1e-5, lr_vision=1e-6,
                              save_every=1000, dist=dist))
    t_sft = time.perf_counter() - t
    shutil.rmtree(a.out / "sft" / "checkpoint", ignore_errors=True)  # 6 GB of optimizer state, not needed here
    t = time.perf_counter()
    train_rl(blocks.build(RLConfig, init=sft, data=data, out=a.out / "rl", steps=1, clips_per_step=1, k=2, max_new_tokens=12, accum_rows=8,
                      micro_batch=4, window=4, lr=1e-6, sampling_seeds="per_request", save_every=1000, dist=dist))
    t_rl = time.perf_counter() - t
    s, r = rows(a.out / "sft"), rows(a.out / "rl")
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20
    print("\n| run | steps | loss per step | s per step | tokens/s | rollouts/s | wall s |")
    print("|---|---|---|---|---|---|---|")
    losses = ", ".join(f"{float(x['loss']):.3f}" for x in s)
    secs = ", ".join(f"{float(x['step_s']):.1f}" for x in s)
    print(f"| SFT (grad ckpt) | {len(s)} | {losses} | {secs} | {float(s[-1]['tokens_per_s']):.1f} | - | {t_sft:.0f} |")
    print(f"| Da Capo (grad ckpt) | {len(r)} | {float(r[0]['loss']):.4g} | {float(r[0]['step_s']):.1f} | - | "
          f"{float(r[0]['rollouts_per_s']):.2f} | {t_rl:.0f} |")
    print(f"\nparameters {n:,}; peak resident memory {peak:.1f} GiB; RL decode rate {float(r[0]['decode_rate']):.2f} "
          f"(random weights: nothing decodes, rewards are the floor)")
    shutil.rmtree(a.out / "rl" / "checkpoint", ignore_errors=True)


if __name__ == "__main__":
    main()
