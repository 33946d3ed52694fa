"""SFT and RL throughput of the tiny preset on this machine (tokens/s, rollouts/s).

    python benchmarks/bench_training.py [--data DIR] [--sft-steps 10] [--rl-steps 2]
"""

from __future__ import annotations

import argparse
import csv
import tempfile
from pathlib import Path

from admemo.data.allway import BuildConfig, build
from admemo.training.rl.trainer import RLConfig, train_rl
from admemo.training.sft import SFTConfig, train_sft

TINY = dict(hidden_size=96, num_layers=3, num_heads=4, intermediate_size=256)


def last(run: Path, key: str) -> float:
    with open(run / "metrics.csv") as f:
        rows = list(csv.DictReader(f))
    return sum(float(r[key]) for r in rows[1:]) / max(1, len(rows) - 1) if len(rows) > 1 else float(rows[0][key])


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--data", type=Path)
    ap.add_argument("--sft-steps", type=int, default=10)
    ap.add_argument("--rl-steps", type=int, default=2)
    a = ap.parse_args()
    with tempfile.TemporaryDirectory() as d:
        d = Path(d)
        data = a.data or (build(BuildConfig(out=d / "data", clips=40, seed=2)) and d / "data")
        model = train_sft(SFTConfig.tiny_preset(data=data, out=d / "sft", max_steps=a.sft_steps, tiny=TINY))
        print(f"SFT: {last(d / 'sft', 'tokens_per_s'):.0f} response tokens/s (batch 32)")
        train_rl(RLConfig.tiny_preset(init=model, data=data, out=d / "rl", steps=a.rl_steps))
        print(f"RL: {last(d / 'rl', 'rollouts_per_s'):.1f} responses/s generated, {last(d / 'rl', 'step_s'):.1f} s per step "
              f"(4 clips x 6 rollouts)")


if __name__ == "__main__":
    main()
