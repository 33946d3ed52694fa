"""Checking that N ranks make one process's Da Capo update: a stand-in reward and a record of the advantages.

Used by ``tests/distributed`` and ``benchmarks/parallel_equality.py``; nothing in training imports this module.

A tiny policy trained for minutes on CPU (let alone an untrained one) decodes no trajectory: every real reward is
the floor, every advantage 0, and the policy-gradient term of the loss is never exercised. Two hooks, each a
context manager that restores what it replaced:

- :func:`token_reward_hook`: the rewards the advantages are computed from (``RolloutResult.rewards``) become
  :func:`token_rewards`, a deterministic function of each response's generated token ids, so the same rollouts
  give the same rewards on any rank and the update runs with non-zero advantages through the unchanged
  ``train_rl``. The logged ``reward`` column stays the real one (computed from the records' own rewards).
- :func:`record_advantages`: every rank appends, after each RL step's rows are built, one JSON line per step to
  ``RUN/advantages.rank{R}.jsonl``: ``{"step": s, "rows": [[clip_id, rollout, driving step (-1: VQA), global
  position, token ids, per-token advantages], ...]}`` (the advantages the update uses, in its row order).
  :func:`read_advantages` merges the ranks' files of a run, so a 2-rank run is compared with a 1-process run row
  by row (:func:`compare_advantages`).
"""

from __future__ import annotations

import contextlib
import json
import zlib
from pathlib import Path

import numpy as np

ADV_FILE = "advantages.rank{rank}.jsonl"


def token_rewards(res, c: int) -> tuple[np.ndarray, np.ndarray]:
    """``(r_drive (K, n), r_vqa (K,))`` of clip ``c`` of a ``RolloutResult`` from its responses' token ids (CRC-32):
    driving rewards in [-1, 0), VQA rewards 0 / 1. The signature of ``RolloutResult.rewards``."""
    n = len(res.clips[c].keyframes)
    rd, rv = np.zeros((res.k, n)), np.zeros(res.k)
    for r in res.records:
        if r.clip == c:
            h = zlib.crc32(np.asarray(r.ids, np.int64).tobytes())
            if r.step >= 0:
                rd[r.rollout, r.step] = -(h % 1000) / 1000
            else:
                rv[r.rollout] = float(h % 2)
    return rd, rv


@contextlib.contextmanager
def token_reward_hook():
    """Advantages from :func:`token_rewards` inside the block (module docstring)."""
    from admemo.rollout.engine import RolloutResult
    old = RolloutResult.rewards
    RolloutResult.rewards = token_rewards
    try:
        yield
    finally:
        RolloutResult.rewards = old


def _lines(path: Path) -> int:
    return sum(1 for _ in open(path)) if path.exists() else 0


@contextlib.contextmanager
def record_advantages():
    """Write each RL step's rows and advantages to ``RUN/advantages.rank{R}.jsonl`` inside the block (module
    docstring). The step of a line is the most lines any rank's file had before it (a collective, at the point where
    every rank builds its rows), so a run resumed on another world size goes on counting from the checkpoint's step."""
    from admemo.distributed.env import all_max
    from admemo.training.rl import trainer
    inner = trainer._step_rows

    def step_rows(res, cfg, env, clip_pos):
        rows, pos, total = inner(res, cfg, env, clip_pos)
        path = Path(cfg.io.out) / ADV_FILE.format(rank=env.rank)
        step = all_max(env, _lines(path))
        line = [[res.clips[r.clip].clip_id, r.rollout, r.step, p, list(r.ids), adv.tolist()]
                for (r, adv), p in zip(rows, pos)]
        with open(path, "a") as f:
            f.write(json.dumps({"step": step, "rows": line}) + "\n")
        return rows, pos, total

    trainer._step_rows = step_rows
    try:
        yield
    finally:
        trainer._step_rows = inner


def read_advantages(run: Path) -> dict[tuple, tuple]:
    """``{(RL step, clip_id, rollout, driving step): (global position, token ids, advantages)}`` over every rank's
    file of ``run``."""
    out: dict[tuple, tuple] = {}
    files = sorted(Path(run).glob(ADV_FILE.format(rank="*")))
    if not files:
        raise FileNotFoundError(f"{run}: no {ADV_FILE.format(rank='*')} (run it inside record_advantages())")
    for f in files:
        for line in open(f):
            d = json.loads(line)
            for clip_id, rollout, step, pos, ids, adv in d["rows"]:
                key = (d["step"], clip_id, rollout, step)
                if key in out:
                    raise ValueError(f"{f}: row {key} recorded twice")
                out[key] = (pos, tuple(ids), np.asarray(adv))
    return out


def compare_advantages(a: dict, b: dict) -> float:
    """The largest absolute difference of the advantages of two :func:`read_advantages` records; raises
    ``AssertionError`` when their rows, token ids or global positions differ (other rollouts, or another order)."""
    if sorted(a) != sorted(b):
        raise AssertionError(f"other rows: {sorted(set(a) ^ set(b))[:5]}")
    worst = 0.0
    for k, (pos, ids, adv) in a.items():
        pos_b, ids_b, adv_b = b[k]
        if ids != ids_b:
            raise AssertionError(f"row {k}: other token ids {ids} vs {ids_b}")
        if pos != pos_b:
            raise AssertionError(f"row {k}: global position {pos} vs {pos_b}")
        worst = max(worst, float(np.abs(adv - adv_b).max(initial=0.0)))
    return worst
