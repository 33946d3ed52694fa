"""Rows over several training seeds (issue 10 item 6): per-seed values and seed-pooled paired comparisons.

Used for the RL rows (``ReproduceConfig.rl_seeds``) and the SFT rows of C1 / C2 (``sft_seeds``). A row trained
with several seeds is evaluated once per seed on the same test clips. For the
comparison the seeds are pooled per clip: each metric's per-clip (sum, count) pairs are added over
the seeds, as if the seeds' rollouts were more rollouts of one row, and rows are compared with the
paired clip bootstrap (:func:`admemo.metrics.bootstrap.difference_table`). The interval resamples clips only:
the seeds enter as more rollouts, so a difference that holds for the mean over these seeds is shown, but
the spread between seeds is not in the interval (with 2-3 seeds it cannot be estimated; measured on the
standard data, one SFT seed to the next moved Avg. ADE by up to 0.29 m with the same config, docs/design.md
8e). A row with one seed (e.g. the SFT model) is just its one evaluation. The per-seed table shows the
spread that pooling hides: read a direction only where every seed of one row is on the same side.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from admemo.metrics.bootstrap import align_clips, difference_table, ratio
from admemo.metrics.predictions import clip_metric_sums, load_predictions
from admemo.metrics.table import RATE_KEYS, fmt

SEED_METRICS = ("avg_ade", "min_ade", "stop_sr", "go_sr", "mcq_acc")
"""Metrics of the seed tables."""


def seed_sums(groups: dict[str, list[Path]]) -> dict[str, list[dict]]:
    """groups: row name -> the eval directories of its seeds (each with ``predictions.npz``) -> row -> per seed,
    :func:`admemo.metrics.predictions.clip_metric_sums` of its predictions (each file read once)."""
    return {n: [clip_metric_sums(load_predictions(Path(d) / "predictions.npz")) for d in dirs] for n, dirs in groups.items()}


def pooled_rows(sums: dict[str, list[dict]], metrics=SEED_METRICS) -> dict[str, dict[str, tuple[np.ndarray, np.ndarray]]]:
    """sums: :func:`seed_sums`. Returns row -> metric -> per-clip (sums (C,), counts (C,)) summed over the seeds,
    every row over the same C clips (the union of their clips; a clip missing from an evaluation adds (0, 0))."""
    out: dict[str, dict] = {n: {} for n in sums}
    for m in metrics:
        flat = [(n, i) for n in sums for i in range(len(sums[n])) if m in sums[n][i]]
        for (n, _), (s, c) in zip(flat, align_clips(*(sums[n][i][m] for n, i in flat))):
            prev = out[n].get(m)
            out[n][m] = (s, c) if prev is None else (prev[0] + s, prev[1] + c)
    return out


def per_seed_table(sums: dict[str, list[dict]], seeds: dict[str, list[int]], metrics=SEED_METRICS) -> str:
    """Markdown: one line per (row, seed) with each metric of that seed's evaluation (sums: :func:`seed_sums`)."""
    lines = ["| row | seed | " + " | ".join(metrics) + " |", "|---|---|" + "---|" * len(metrics)]
    for n, per in sums.items():
        for s, cm in zip(seeds[n], per):
            lines.append(f"| {n} | {s} | " + " | ".join(fmt(ratio(*cm[m][1:]) if m in cm else float("nan"), m in RATE_KEYS)
                                                       for m in metrics) + " |")
    return "\n".join(lines)


def seeds_section(groups: dict[str, list[Path]], seeds: dict[str, list[int]], pairs: list[tuple[str, str]],
                  n_boot: int = 1000, seed: int = 0, metrics=SEED_METRICS) -> str:
    """The per-seed table and the seed-pooled paired comparisons ``a - b`` of ``pairs`` (groups: row -> the eval
    directories of its seeds)."""
    sums = seed_sums(groups)
    return (per_seed_table(sums, seeds, metrics) + "\n\nSeeds pooled per clip (their rollouts added), paired over "
            "clips:\n\n" + difference_table(pooled_rows(sums, metrics), pairs, list(metrics), n_boot, seed, RATE_KEYS))
