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


def _split_tensors(obj, prefix: str, tensors: dict):
    """Replace tensors in a nested structure by {"__tensor__": key}, collecting them in ``tensors``."""
    if torch.is_tensor(obj):
        tensors[prefix] = obj.detach().cpu().contiguous()
        return {"__tensor__": prefix}
    if isinstance(obj, np.ndarray):
        tensors[prefix] = torch.from_numpy(obj.copy())
        return {"__ndarray__": prefix}
    if isinstance(obj, dict):
        return {"__dict__": [[_split_tensors(k, f"{prefix}.k{i}", tensors), _split_tensors(v, f"{prefix}.{i}", tensors)]
                             for i, (k, v) in enumerate(obj.items())]}
    if isinstance(obj, (list, tuple)):
        return {"__list__" if isinstance(obj, list) else "__tuple__":
                [_split_tensors(v, f"{prefix}.{i}", tensors) for i, v in enumerate(obj)]}
    return obj


def _join_tensors(obj, tensors: dict):
    if isinstance(obj, dict):
        if "__tensor__" in obj:
            return tensors[obj["__tensor__"]]
        if "__ndarray__" in obj:
            return tensors[obj["__ndarray__"]].numpy()
        if "__dict__" in obj:
            return {_join_tensors(k, tensors): _join_tensors(v, tensors) for k, v in obj["__dict__"]}
        if "__list__" in obj:
            return [_join_tensors(v, tensors) for v in obj["__list__"]]
        if "__tuple__" in obj:
            return tuple(_join_tensors(v, tensors) for v in obj["__tuple__"])
    return obj


def save_trainer_state(path: Path, state: dict) -> None:
    """Optimizer / scheduler / RNG / step as ``trainer_state.safetensors`` (tensors) + ``trainer_state.json``."""
    from safetensors.torch import save_file
    tensors: dict = {}
    skeleton = _split_tensors(state, "s", tensors)
    save_file(tensors, str(path / "trainer_state.safetensors"))
    (path / "trainer_state.json").write_text(json.dumps(skeleton))


def load_trainer_state(ckpt: Path) -> dict:
    from safetensors.torch import load_file
    tensors = load_file(str(ckpt / "trainer_state.safetensors"))
    return _join_tensors(json.loads((ckpt / "trainer_state.json").read_text()), tensors)


def save_checkpoint(run_dir: Path, model, optimizer, scheduler, step: int, extra: dict) -> Path:
    """``run_dir/checkpoint``: model (save_pretrained, safetensors) + trainer state, replaced atomically."""
    tmp = run_dir / "checkpoint.tmp"
    shutil.rmtree(tmp, ignore_errors=True)
    model.save_pretrained(tmp)
    save_trainer_state(tmp, {"optimizer": optimizer.state_dict(),
                             "scheduler": scheduler.state_dict() if scheduler else None,
                             "step": step, "rng": rng_state(), "extra": extra})
    final = run_dir / "checkpoint"
    old = run_dir / "checkpoint.old"
    shutil.rmtree(old, ignore_errors=True)
    if final.exists():
        os.replace(final, old)
    os.replace(tmp, final)
    shutil.rmtree(old, ignore_errors=True)
    return final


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
