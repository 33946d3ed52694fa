"""Shared training plumbing: the full-format checkpoint (atomic, resumable; its directory files and RNG state in
:mod:`admemo.checkpoints`), the run environment, metric logging (the LR schedule is transformers'). JSON outputs are
written by :func:`admemo.atomic.write_json`."""

from __future__ import annotations

import csv
import os
from pathlib import Path

import torch

# the checkpoint directory's files and swap, shared with the sharded writer (admemo.distributed.checkpoint)
from admemo.checkpoints import (CHECKPOINT_MARKER, _promote, _remove_dir, checkpoint_step,  # noqa: F401
                                find_checkpoint, load_trainer_state, rng_state, save_trainer_state, seed_everything,
                                set_rng_state)
# the library's one JSON writer (strict JSON, atomic), for the checkpoint marker
from admemo.atomic import write_json

ENV_PACKAGES = ("admemo", "torch", "transformers", "tokenizers", "numpy", "safetensors", "pyarrow", "pillow")


def environment() -> dict:
    """What a run's numbers depend on besides its config: Python, the versions of the packages in
    :data:`ENV_PACKAGES` (None: not installed), torch's thread count and device. Sampled rollouts and float
    reductions change with any of them, so two runs are comparable number for number only when this matches."""
    import platform
    from importlib.metadata import PackageNotFoundError, version

    def ver(name):
        try:
            return version(name)
        except PackageNotFoundError:
            return None

    return {"python": platform.python_version(), "packages": {n: ver(n) for n in ENV_PACKAGES},
            "torch_threads": torch.get_num_threads(), "cuda": torch.cuda.is_available(), "machine": platform.machine()}


def save_checkpoint(run_dir: Path, model, optimizer, scheduler, step: int, extra: dict) -> Path:
    """``run_dir/checkpoint``: model (save_pretrained, safetensors) + trainer state + completion marker.

    Written to ``checkpoint.tmp`` (marker last), then swapped in; a kill between any two file
    operations leaves a complete checkpoint that :func:`find_checkpoint` finds (old or new step).
    """
    run_dir = Path(run_dir)
    _promote(run_dir)  # a previous save killed mid-swap: settle it before touching checkpoint.tmp
    tmp = run_dir / "checkpoint.tmp"
    model.save_pretrained(tmp)
    save_trainer_state(tmp, {"optimizer": optimizer.state_dict(),
                             "scheduler": scheduler.state_dict() if scheduler else None,
                             "step": step, "rng": rng_state(), "extra": extra})
    write_json(tmp / CHECKPOINT_MARKER, {"step": int(step)})
    _promote(run_dir)
    return run_dir / "checkpoint"


class MetricLogger:
    """Appends rows to ``run_dir/metrics.csv`` and TensorBoard (``run_dir/tb``).

    A fresh run (``resume=False``) starts a new CSV. On resume, pass the checkpoint's step as
    ``resume_step``: rows logged after it (by the killed run, for steps the resumed run will redo)
    are dropped, so the CSV holds each step once and loses none up to the checkpoint; TensorBoard
    events after it are purged likewise.
    """

    def __init__(self, run_dir: Path, resume: bool = False, resume_step: int | None = None):
        self.path = run_dir / "metrics.csv"
        if not resume and self.path.exists():
            self.path.unlink()
        if resume and resume_step is not None and self.path.exists():
            self._truncate(resume_step)
        self._tb = None
        try:
            from torch.utils.tensorboard import SummaryWriter
            purge = resume_step + 1 if resume and resume_step is not None else None
            self._tb = SummaryWriter(str(run_dir / "tb"), purge_step=purge)
        except ImportError:  # tensorboard is a dependency; without it we still write CSV
            self._tb = None

    def _truncate(self, step: int) -> None:
        """Keep the header and the rows with step <= ``step`` (atomic rewrite)."""
        with open(self.path, newline="") as f:
            rows = list(csv.reader(f))
        if not rows:
            return
        head, body = rows[0], rows[1:]
        col = head.index("step") if "step" in head else 0
        keep = []
        for r in body:
            try:
                if len(r) == len(head) and float(r[col]) <= step:
                    keep.append(r)
            except ValueError:  # a line cut short by the kill
                continue
        tmp = self.path.with_suffix(".csv.tmp")
        with open(tmp, "w", newline="") as f:
            csv.writer(f).writerows([head] + keep)
        os.replace(tmp, self.path)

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
