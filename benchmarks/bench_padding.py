"""SFT forward/backward passes: today's micro-batching and scoring vs the earlier path and one padded pass, side by
side in one run (issue 10 item 8).

    python benchmarks/bench_padding.py [--data DIR] [--steps 12] [--repeats 3] [--micro-batches 4]

The samples of ``--steps`` SFT steps are drawn as ``train_sft`` draws them (AD-Memo, c1 = 1, window 30, batch 32 +
8 rehearsal samples, the standard preset's tiny model) and each step's forward and backward passes are timed
(no optimiser step: it is the same in every path) for

- ``one pass``: the whole step in one padded pass;
- ``before``: the path until 2026-12-21: the batch sorted by a character key (memory + target characters) into
  k micro-batches, the rehearsal samples one more pass, each pass left-padded with an attention mask (the former
  ``TinyVLA.score``, kept here as the reference);
- ``now``: ``train_sft``'s path: batch and rehearsal sorted together by their exact length
  (``Policy.sequence_length``) into k micro-batches (:func:`admemo.training.sft.step_parts`), each pass
  right-padded without a mask (``TinyVLA.score``).

The paths alternate within each repeat so that machine noise hits them alike; the ratio of median step times
is the claim, not the absolute times. It also prints processed (padded) / real positions, and checks that
``before`` and ``now`` give the same loss.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from admemo.data.allway import BuildConfig, build
from admemo.models.tiny.configuration_tiny import TINY_MODEL
from admemo.schema.io import read_clips
from admemo.training.samples import clip_samples, count_samples
from admemo.training.sft import SFTConfig, build_model, micro_split, rehearsal, spec_for, step_parts


def score_left_padded(m, prompts, responses):
    """The former ``TinyVLA.score``: left padding, attention mask, logits of the last Lr + 1 positions."""
    seqs = [m._prompt_ids(p.text) + list(r) for p, r in zip(prompts, responses)]
    ids, mask = m._left_pad(seqs)
    L = ids.shape[1]
    emb = m._embed(ids, m._images(prompts), [L - len(r) for r in responses])  # pads before a prompt are no images
    pos = (mask.cumsum(1) - 1).clamp(min=0)
    Lr = max(len(r) for r in responses)
    logits = m.lm(inputs_embeds=emb, attention_mask=mask, position_ids=pos, logits_to_keep=Lr + 1).logits[:, :-1]
    logp = torch.log_softmax(logits.float(), -1).gather(2, ids[:, -Lr:, None])[..., 0]
    rmask = torch.zeros((len(seqs), Lr), dtype=torch.bool)
    for i, r in enumerate(responses):
        rmask[i, Lr - len(r):] = True
    return logp, rmask


def parts_before(m, batch, extra, k):
    key = [len(s.prompt.text) + len(s.target) for s in batch]  # stands in for the former character key
    parts = micro_split(batch, key, k) + ([extra] if extra else [])
    return parts, [[m.encode_response(s.target) for s in p] for p in parts]


def run_step(m, parts, targets, score) -> tuple[float, int, int, float]:
    """Forward + backward of one step's parts; (seconds, real positions, processed positions, summed NLL)."""
    m.zero_grad(set_to_none=True)
    t, real, padded, nll = time.perf_counter(), 0, 0, 0.0
    for part, tp in zip(parts, targets):
        lens = [m.sequence_length(s.prompt, r) for s, r in zip(part, tp)]
        real, padded = real + sum(lens), padded + len(lens) * max(lens)
        logp, mask = score([s.prompt for s in part], tp)
        loss = -(logp * mask).sum()
        loss.backward()
        nll += float(loss.detach())
    return time.perf_counter() - t, real, padded, nll


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--data", type=Path)
    ap.add_argument("--steps", type=int, default=12)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--micro-batches", type=int, default=4)
    a = ap.parse_args()
    torch.manual_seed(0)
    with tempfile.TemporaryDirectory() as d:
        data = a.data or (build(BuildConfig(out=Path(d) / "data", clips=40, seed=2)) and Path(d) / "data")
        cfg = SFTConfig.tiny_preset(data=data, out=Path(d) / "x", memory_mode="ours", c1=1.0, window=30,
                                    text_vqa=8, tiny=TINY_MODEL, micro_batches=a.micro_batches)
        clips = list(read_clips(data / "sft.parquet"))
        m = build_model(cfg, clips[:4])
        spec = spec_for(m, "ours", cfg.window)
        index = [(ci, si) for ci, c in enumerate(clips) for si in range(count_samples(spec, c, c1=cfg.c1, c2=cfg.c2))]
        samples = {}
        steps = []
        order = np.random.default_rng([cfg.seed, 0]).permutation(len(index))
        for step in range(a.steps):
            chosen = [index[i] for i in order[step * cfg.batch_size:(step + 1) * cfg.batch_size]]
            for ci, _ in chosen:
                if ci not in samples:
                    samples[ci] = clip_samples(spec, clips[ci], c1=cfg.c1, c2=cfg.c2)
            steps.append(([samples[ci][si] for ci, si in chosen], rehearsal(m, cfg, step)))
        k = a.micro_batches
        paths = {"one pass": lambda b, e: step_parts(m, b + e, 1),
                 "before": lambda b, e: parts_before(m, b, e, k),
                 "now": lambda b, e: step_parts(m, b + e, k)}
        scores = {"one pass": m.score, "before": lambda p, r: score_left_padded(m, p, r), "now": m.score}
        secs = {n: [] for n in paths}
        pad = {n: [0, 0] for n in paths}
        nll = {n: 0.0 for n in paths}
        for rep in range(a.repeats):
            for batch, extra in steps:
                for name in (paths if rep % 2 == 0 else list(paths)[::-1]):
                    parts, targets = paths[name](batch, extra)
                    s, real, padded, loss = run_step(m, parts, targets, scores[name])
                    secs[name].append(s)
                    if rep == 0:
                        pad[name][0] += real
                        pad[name][1] += padded
                        nll[name] += loss
        med = {n: float(np.median(v)) for n, v in secs.items()}
        print(f"{a.steps} steps (batch 32 + 8 rehearsal, AD-Memo c1 = 1, window 30) x {a.repeats} alternated repeats, "
              f"{k} micro-batches, torch threads {torch.get_num_threads()}")
        for n in paths:
            print(f"  {n:9s} median {med[n]:.3f} s/step, padded/real positions {pad[n][1] / pad[n][0]:.2f}, "
                  f"summed NLL {nll[n]:.2f}")
        print(f"speed-up now vs before {med['before'] / med['now']:.2f}x, now vs one pass {med['one pass'] / med['now']:.2f}x")
        if not np.isclose(nll["before"], nll["now"], rtol=1e-4):
            raise SystemExit(f"before and now disagree on the loss: {nll['before']} vs {nll['now']}")


if __name__ == "__main__":
    main()
