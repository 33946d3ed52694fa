"""Shared training plumbing: optimiser groups, schedules, checkpoints (atomic, resumable), logging."""

from __future__ import annotations

import csv
import json
import math
import os
import random
import shutil
from pathlib import Path

import numpy as np
import torch


def cosine_with_warmup(step: int, total: int, warmup: int, min_factor: float) -> float:
    """LR factor: linear warm-up to 1, then cosine decay to ``min_factor``."""
    if warmup > 0 and step < warmup:
        return (step + 1) / warmup
    p = min(1.0, (step - warmup) / max(1, total - warmup))
    return min_factor + (1 - min_factor) * 0.5 * (1 + math.cos(math.pi * p))


def rng_state() -> dict:
    return {"python": random.getstate(), "numpy": np.random.get_state(), "torch": torch.get_rng_state()}


def set_rng_state(s: dict) -> None:
    random.setstate(s["python"])
    np.random.set_state(s["numpy"])
    torch.set_rng_state(s["torch"])


def seed_everything(seed: int) -> None:
    random.seed(seed)
    np.random.seed(seed)
    torch.manual_seed(seed)


def save_checkpoint(run_dir: Path, model, optimizer, scheduler, step: int, extra: dict) -> Path:
    """``run_dir/checkpoint``: model (safetensors via save_pretrained) + trainer state, replaced atomically."""
    tmp = run_dir / "checkpoint.tmp"
    shutil.rmtree(tmp, ignore_errors=True)
    model.save_pretrained(tmp)
    torch.save({"optimizer": optimizer.state_dict(), "scheduler": scheduler.state_dict() if scheduler else None,
                "step": step, "rng": rng_state(), "extra": extra}, tmp / "trainer_state.pt")
    final = run_dir / "checkpoint"
    old = run_dir / "checkpoint.old"
    shutil.rmtree(old, ignore_errors=True)
    if final.exists():
        os.replace(final, old)
    os.replace(tmp, final)
    shutil.rmtree(old, ignore_errors=True)
    return final


def load_trainer_state(ckpt: Path) -> dict:
    return torch.load(ckpt / "trainer_state.pt", weights_only=False)


class MetricLogger:
    """Appends rows to ``run_dir/metrics.csv`` and TensorBoard (``run_dir/tb``)."""

    def __init__(self, run_dir: Path, resume: bool = False):
        self.path = run_dir / "metrics.csv"
        if not resume and self.path.exists():
            self.path.unlink()
        self._tb = None
        try:
            from torch.utils.tensorboard import SummaryWriter
            self._tb = SummaryWriter(str(run_dir / "tb"))
        except ImportError:  # tensorboard is a dependency; without it we still write CSV
            self._tb = None

    def log(self, step: int, row: dict) -> None:
        row = {"step": step, **{k: float(v) for k, v in row.items()}}
        new = not self.path.exists()
        if not new:
            with open(self.path) as f:
                header = next(csv.reader(f))
            if set(header) != set(row):
                row = {k: row.get(k, float("nan")) for k in header}
        with open(self.path, "a", newline="") as f:
            w = csv.DictWriter(f, fieldnames=list(row))
            if new:
                w.writeheader()
            w.writerow(row)
        if self._tb:
            for k, v in row.items():
                if k != "step":
                    self._tb.add_scalar(k, v, step)

    def close(self) -> None:
        if self._tb:
            self._tb.close()


def write_json(path: Path, obj) -> None:
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(json.dumps(obj, indent=2))
    os.replace(tmp, path)
