"""SFT with length-sorted micro-batches vs one padded pass per batch (issue 10 item 8), side by side in one run.

    python benchmarks/bench_padding.py [--data DIR] [--steps 12] [--repeats 2]

Prints, for the tiny preset on the same data (same batches: micro-batching changes only the padding): the
length units processed per real unit (padding overhead) with 1 and 4 micro-batches over one epoch, and the
mean seconds per optimiser step of short SFT runs, alternated (1, 4, 1, 4, ...) so that machine noise hits
both alike; the ratio is the claim, not the absolute times. The first step of each run (warm-up) is left out.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import tempfile
from pathlib import Path

import numpy as np

from admemo.data.allway import BuildConfig, build
from admemo.eval.reproduce import TINY_MODEL as TINY
from admemo.schema.io import read_clips
from admemo.training.samples import count_samples, sample_lengths
from admemo.training.sft import SFTConfig, build_model, micro_split, spec_for, train_sft



def step_seconds(run: Path) -> float:
    with open(run / "metrics.csv") as f:
        rows = list(csv.DictReader(f))
    return float(np.median([float(r["step_s"]) for r in rows[1:]]))  # median: robust to a noisy neighbour


def pad_ratio(cfg: SFTConfig) -> float:
    """Processed (padded) / real length-key units over epoch 0's batches."""
    clips = list(read_clips(cfg.data / "sft.parquet"))
    spec = spec_for(build_model(cfg, clips[:4]), cfg.memory_mode, cfg.window)
    lengths = np.array([n for c in clips for n in sample_lengths(spec, c, cfg.c1, cfg.c2)])
    assert len(lengths) == sum(count_samples(spec, c, cfg.c1, cfg.c2) for c in clips)
    order = np.random.default_rng([cfg.seed, 0]).permutation(len(lengths))
    real = padded = 0
    for i in range(0, len(order) - cfg.batch_size + 1, cfg.batch_size):
        chosen = order[i:i + cfg.batch_size]
        for part in micro_split(list(chosen), [lengths[j] for j in chosen], cfg.micro_batches):
            x = lengths[part]
            real, padded = real + x.sum(), padded + len(x) * x.max()
    return padded / real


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
                                         micro_batches=4 if g else 1) for g in (False, True)}
        pads = {g: pad_ratio(c) for g, c in cfgs.items()}
        secs: dict[bool, list[float]] = {False: [], True: []}
        for r in range(a.repeats):
            for g, c in cfgs.items():
                out = d / f"sft_{g}_{r}"
                train_sft(dataclasses.replace(c, out=out))
                secs[g].append(step_seconds(out))
        plain, grouped = np.mean(secs[False]), np.mean(secs[True])
        print(f"padded/real length: one pass {pads[False]:.2f}, 4 micro-batches {pads[True]:.2f} "
              f"(ratio {pads[False] / pads[True]:.2f}x)")
        print(f"s per SFT step (batch 32, {a.steps - 1} steps x {a.repeats} alternated runs): one pass {plain:.3f}, "
              f"4 micro-batches {grouped:.3f} -> speed-up {plain / grouped:.2f}x")


if __name__ == "__main__":
    main()
