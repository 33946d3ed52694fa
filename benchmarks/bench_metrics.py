"""All App. B.1 metrics on a paper-sized evaluation, vectorised vs. a per-keyframe Python loop.

    python benchmarks/bench_metrics.py [--n 145462] [--k 6] [--loop-n 3000]

Synthetic all-way-stop-like trajectories (stops included). The loop baseline
(``tests/metrics/loop_reference.py``, the test oracle) runs on the first ``loop_n`` keyframes and is scaled per keyframe
to N for the ratio, since the full loop takes minutes; both results are checked equal on that subset.
Peak memory is the process's peak RSS increase during the vectorised call (inputs excluded).
"""

from __future__ import annotations

import argparse
import resource
import sys
import time
from pathlib import Path

import numpy as np

from admemo.metrics import compute_metrics

# The loop baseline is the test oracle in tests/ (not part of the package): a benchmark is a script, so put the
# repository root on sys.path to import it.
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from tests.metrics.loop_reference import reference_metrics  # noqa: E402


def rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def make_data(n: int, k: int, seed: int = 0, block: int = 8192):
    """pred (n, k, 64, 2) float32, gt (n, 64, 2) float32 with stops, logp (n, k); built in blocks."""
    rng = np.random.default_rng(seed)
    m = 64
    pred = np.empty((n, k, m, 2), np.float32)
    gt = np.empty((n, m, 2), np.float32)
    for s in range(0, n, block):
        b = min(block, n - s)
        v = np.repeat(rng.uniform(2, 12, (b, k + 1, 1)), m, -1)
        t0 = rng.integers(0, 50, (b, k + 1, 1))
        dur = rng.integers(0, 40, (b, k + 1, 1))
        j = np.arange(m)
        v = np.where((j >= t0) & (j < t0 + dur), rng.uniform(0, 0.6, (b, k + 1, 1)), v)
        v = np.where(j >= t0 + dur, 4.0, v)
        yaw = np.cumsum(rng.normal(0, 0.02, (b, k + 1, m)), -1)
        xy = np.cumsum(np.stack([v * np.cos(yaw), v * np.sin(yaw)], -1) * 0.1, -2)
        gt[s : s + b], pred[s : s + b] = xy[:, 0], xy[:, 1:]
    return pred, gt, rng.normal(size=(n, k))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=145_462)
    ap.add_argument("--k", type=int, default=6)
    ap.add_argument("--loop-n", type=int, default=3000)
    a = ap.parse_args()
    pred, gt, logp = make_data(a.n, a.k)
    base = rss_mb()
    t = time.perf_counter()
    res = compute_metrics(pred, gt, logp)
    t_vec = time.perf_counter() - t
    peak = rss_mb() - base
    sub = slice(0, a.loop_n)
    t = time.perf_counter()
    ref = reference_metrics(pred[sub].astype(np.float64), gt[sub].astype(np.float64), logp[sub])
    t_loop = (time.perf_counter() - t) * a.n / a.loop_n
    fast_sub = compute_metrics(pred[sub], gt[sub], logp[sub])
    worst = max(abs(fast_sub[k] - ref[k]) for k in ref if np.isfinite(ref[k]))
    print(f"N={a.n} K={a.k} M=64; inputs {pred.nbytes / 2**20:.0f} MiB (float32)")
    print(f"vectorised: {t_vec:.2f} s, peak RSS increase {peak:.0f} MiB")
    print(f"python loop: {t_loop:.1f} s (measured on {a.loop_n} keyframes, scaled to N)")
    print(f"speed-up: {t_loop / t_vec:.0f}x; max |vectorised - loop| on the subset: {worst:.2e}")
    print({k: round(v, 4) for k, v in res.items()})


if __name__ == "__main__":
    main()
