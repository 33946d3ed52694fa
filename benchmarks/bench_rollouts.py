"""Batched semi-closed-loop engine vs. a naive loop that generates each rollout alone.

    python benchmarks/bench_rollouts.py [--model DIR] [--data DIR] [--clips 4] [--k 6]

Both run the same tiny model on the same clips (K rollouts each, temperature 0.6, top-p 0.98). The
batched engine makes one generate call per step for all (clip, rollout) pairs and encodes the frames
once per clip and step; the naive loop calls the engine with one clip and one rollout at a time.
With greedy decoding both give the same outputs (checked, up to float rounding from padding).
"""

from __future__ import annotations

import argparse
import itertools
import tempfile
import time
from pathlib import Path

import torch

from admemo.data.allway import BuildConfig, build
from admemo.models.loading import load_policy
from admemo.rollout.engine import naive_rollouts, run_rollouts
from admemo.schema.io import read_clips
from admemo.training.sft import SFTConfig, build_model, spec_for


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--model", type=Path)
    ap.add_argument("--data", type=Path)
    ap.add_argument("--clips", type=int, default=4)
    ap.add_argument("--k", type=int, default=6)
    ap.add_argument("--max-new-tokens", type=int, default=40)
    a = ap.parse_args()
    tmp = tempfile.TemporaryDirectory()
    data = a.data or build(BuildConfig(out=Path(tmp.name), clips=10, seed=1)) and Path(tmp.name)
    clips = list(itertools.islice(read_clips(data / "test.parquet"), a.clips))
    model = load_policy(a.model) if a.model else build_model(SFTConfig.tiny_preset(tiny=dict(hidden_size=96, num_layers=3, intermediate_size=256)),
                                                             list(read_clips(data / "sft.parquet")))
    spec = spec_for(model, "ours", 30)
    kw = dict(max_new_tokens=a.max_new_tokens)
    times = {}
    for name, fn in (("batched", run_rollouts), ("naive", naive_rollouts)):
        t = time.perf_counter()
        res = fn(model, spec, clips, a.k, generator=torch.Generator().manual_seed(0), **kw)
        times[name] = time.perf_counter() - t
        print(f"{name}: {times[name]:.1f} s for {len(res.records)} responses")
    print(f"speed-up batched / naive: {times['naive'] / times['batched']:.1f}x")
    g = [f(model, spec, clips[:2], 2, temperature=0.0, **kw) for f in (run_rollouts, naive_rollouts)]
    key = lambda r: (r.clip, r.rollout, r.step)  # noqa: E731
    same = sum(x.ids == y.ids for x, y in zip(sorted(g[0].records, key=key), sorted(g[1].records, key=key)))
    print(f"greedy outputs identical: {same}/{len(g[0].records)}")
    n_tok = [len(model._prompt_ids(r.prompt.text)) + len(r.ids) for r in res.records if r.step >= 0]
    print(f"tokens per driving sample (prompt + response): {sum(n_tok) / len(n_tok):.0f}; "
          f"parameters: {sum(p.numel() for p in model.parameters()):,}")


if __name__ == "__main__":
    main()
