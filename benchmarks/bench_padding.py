"""SFT with length-grouped batches vs random batches (issue 10 item 8), side by side in one run.

    python benchmarks/bench_padding.py [--data DIR] [--steps 12] [--repeats 2]

Prints, for the tiny preset on the same data: the tokens the model processes per real token (padding
overhead) for both batchings over one epoch's order, and the mean seconds per optimiser step of short SFT
runs, alternated (plain, grouped, plain, grouped, ...) so that machine noise hits both alike; the ratio is
the claim, not the absolute times. The first step of each run (warm-up) is left out.
"""

from __future__ import annotations

import argparse
import csv
import tempfile
from pathlib import Path

import numpy as np

from admemo.data.allway import BuildConfig, build
from admemo.schema.io import read_clips
from admemo.training.samples import count_samples, sample_lengths
from admemo.training.sft import SFTConfig, build_model, epoch_order, spec_for, train_sft

TINY = dict(hidden_size=96, num_layers=3, num_heads=4, intermediate_size=256)


def step_seconds(run: Path) -> float:
    with open(run / "metrics.csv") as f:
        rows = list(csv.DictReader(f))
    return float(np.mean([float(r["step_s"]) for r in rows[1:]]))


def pad_ratio(cfg: SFTConfig) -> float:
    """Processed (padded) / real length-key units over epoch 0's batches."""
    clips = list(read_clips(cfg.data / "sft.parquet"))
    spec = spec_for(build_model(cfg, clips[:4]), cfg.memory_mode, cfg.window)
    lengths = np.array([n for c in clips for n in sample_lengths(spec, c, cfg.c1, cfg.c2)])
    assert len(lengths) == sum(count_samples(spec, c, cfg.c1, cfg.c2) for c in clips)
    order = epoch_order(cfg, 0, len(lengths), list(lengths) if cfg.group_by_length else None)
    b = [lengths[order[i:i + cfg.batch_size]] for i in range(0, len(order) - cfg.batch_size + 1, cfg.batch_size)]
    return sum(len(x) * x.max() for x in b) / sum(x.sum() for x in b)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--data", type=Path)
    ap.add_argument("--steps", type=int, default=12)
    ap.add_argument("--repeats", type=int, default=2)
    a = ap.parse_args()
    with tempfile.TemporaryDirectory() as d:
        d = Path(d)
        data = a.data or (build(BuildConfig(out=d / "data", clips=40, seed=2)) and d / "data")
        cfgs = {g: SFTConfig.tiny_preset(data=data, out=d / f"sft_{g}", max_steps=a.steps, tiny=TINY, window=20,
                                         group_by_length=g) for g in (False, True)}
        pads = {g: pad_ratio(c) for g, c in cfgs.items()}
        secs: dict[bool, list[float]] = {False: [], True: []}
        for r in range(a.repeats):
            for g, c in cfgs.items():
                out = d / f"sft_{g}_{r}"
                train_sft(SFTConfig(**{**c.__dict__, "out": out}))
                secs[g].append(step_seconds(out))
        plain, grouped = np.mean(secs[False]), np.mean(secs[True])
        print(f"padded/real length: random batches {pads[False]:.2f}, grouped {pads[True]:.2f} "
              f"(ratio {pads[False] / pads[True]:.2f}x)")
        print(f"s per SFT step (batch 32, {a.steps - 1} steps x {a.repeats} alternated runs): random {plain:.3f}, "
              f"grouped {grouped:.3f} -> speed-up {plain / grouped:.2f}x")


if __name__ == "__main__":
    main()
