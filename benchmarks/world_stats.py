"""Statistics of the embedded all-way-stop world without rendering (issue 10 item 1), one core.

    python benchmarks/world_stats.py [--clips 300] [--seed 0] [--no-visibility]

Simulates and curates scenarios in the builder's seed order (``scenario_seed``) until ``--clips``
are accepted and prints `admemo data stats`' table (here vs the paper vs issue 10's target), the
skip reasons and the wall time. The same numbers come from `admemo data stats DIR` on a build
with the same seed (the builder renders frames on top, which does not change any label).
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from admemo.curation.allway import mcq_correct, question_vehicles
from admemo.curation.memory import arrival_ages
from admemo.data.stats import clip_stats, paper_table, simulated_clips
from admemo.sim.camera import default_rig


def reader_ceiling(clips, window: int | None) -> dict:
    """Rule-based reader of the reference memory (the parser + the curation's answer rule): the share
    of questions whose vehicles all have an 'arrives' entry in the last ``window`` entries, and the
    accuracy when unanswerable questions get the expected score of a uniform guess."""
    answerable, acc = 0, 0.0
    for c in clips:
        ages = arrival_ages([k.memory for k in c.keyframes], window=window)
        q = c.mcq
        if all(v in ages for v in question_vehicles(q.question)):
            answerable += 1
            got = mcq_correct(q.question, q.options, {n: -a for n, a in ages.items()})
            acc += bool(got) and got[0] in q.correct
        else:
            acc += len(q.correct) / len(q.options)
    return {"answerable": answerable / len(clips), "accuracy": acc / len(clips)}


def memory_tokens(clips) -> float:
    """Mean tiny-tokenizer tokens per memory entry (tokenizer trained on these clips' text)."""
    from admemo.models.tiny.tokenizer import TextCodec, build_tokenizer

    text = [k.memory for c in clips for k in c.keyframes] + [c.mcq.question + " " + " ".join(c.mcq.options)
                                                            + " " + c.mcq.rationale for c in clips]
    codec = TextCodec(build_tokenizer(text, n_bins=128), 128)
    return float(np.mean([len(codec.encode(" " + k.memory)) for c in clips for k in c.keyframes]))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--clips", type=int, default=300)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--no-visibility", action="store_true")
    a = ap.parse_args()
    t = time.perf_counter()
    clips, skipped, tried = simulated_clips(a.clips, a.seed, rig=None if a.no_visibility else default_rig())
    dt = time.perf_counter() - t
    s = clip_stats(clips)
    print(paper_table(s))
    print(json.dumps({k: v for k, v in s.items() if not k.startswith("_")}))
    for w in (20, 30, 50, None):
        print(f"rule-based reader on reference memory, window T={w or 'all'}: {reader_ceiling(clips, w)}")
    try:
        print(f"memory entry: {s['memory_words_mean']:.2f} words, {memory_tokens(clips):.2f} tiny-tokenizer tokens")
    except ImportError as e:
        print(f"tiny tokenizer unavailable: {e}")
    print(f"{len(clips)} clips from {tried} scenarios in {dt:.1f} s ({dt / tried * 1e3:.0f} ms/scenario); "
          f"skipped {dict(skipped)}")


if __name__ == "__main__":
    main()
