import random

import numpy as np
import torch

from admemo.training.common import load_trainer_state, rng_state, save_trainer_state, set_rng_state


def test_trainer_state_roundtrip_in_safetensors(tmp_path):
    p = torch.nn.Parameter(torch.randn(3, 2))
    opt = torch.optim.AdamW([p], lr=1e-3)
    p.grad = torch.ones_like(p)
    opt.step()
    sched = torch.optim.lr_scheduler.LambdaLR(opt, lambda s: 0.5)
    sched.step()
    state = {"optimizer": opt.state_dict(), "scheduler": sched.state_dict(), "step": 7, "rng": rng_state(), "extra": {"a": "b"}}
    save_trainer_state(tmp_path, state)
    back = load_trainer_state(tmp_path)
    assert back["step"] == 7 and back["extra"] == {"a": "b"}
    opt2 = torch.optim.AdamW([torch.nn.Parameter(p.detach().clone())], lr=1e-3)
    opt2.load_state_dict(back["optimizer"])
    torch.testing.assert_close(opt2.state_dict()["state"][0]["exp_avg"], opt.state_dict()["state"][0]["exp_avg"])
    a = (random.random(), np.random.rand(), torch.rand(1))
    set_rng_state(back["rng"])
    b = (random.random(), np.random.rand(), torch.rand(1))
    assert a[0] == b[0] and a[1] == b[1] and torch.equal(a[2], b[2])


# --- crash-safe checkpoints and honest metrics.csv -------------------------------------------------

import csv  # noqa: E402
import os  # noqa: E402
import shutil  # noqa: E402

import pytest  # noqa: E402

from admemo.training import common  # noqa: E402
from admemo.training.common import MetricLogger, checkpoint_step, find_checkpoint, save_checkpoint  # noqa: E402


class Killed(BaseException):
    """Stands for SIGKILL: nothing after it runs (not an Exception, so no handler swallows it)."""


class TinyModel:
    """A stand-in with ``save_pretrained`` writing a weights file, like a transformers model."""

    def __init__(self, step):
        self.step = step

    def save_pretrained(self, d):
        from safetensors.torch import save_file
        d.mkdir(parents=True, exist_ok=True)
        save_file({"w": torch.full((4,), float(self.step))}, str(d / "model.safetensors"))


def _opt():
    return torch.optim.SGD([torch.nn.Parameter(torch.zeros(2))], lr=0.1)


def _save(run, step):
    return save_checkpoint(run, TinyModel(step), _opt(), None, step, {"x": 1})


def _assert_whole(ckpt, step):
    from safetensors.torch import load_file
    assert checkpoint_step(ckpt) == step
    assert load_trainer_state(ckpt)["step"] == step
    assert float(load_file(str(ckpt / "model.safetensors"))["w"][0]) == step


def _kill_at(monkeypatch, n):
    """Make the n-th file operation (os.replace / os.unlink / os.rmdir / a state write) raise Killed."""
    count = [0]

    def wrap(fn):
        def inner(*a, **k):
            count[0] += 1
            if count[0] == n:
                raise Killed(f"killed at file operation {n} ({fn.__name__})")
            return fn(*a, **k)
        return inner
    for name in ("replace", "unlink", "rmdir"):
        monkeypatch.setattr(os, name, wrap(getattr(os, name)))
    monkeypatch.setattr(common, "save_trainer_state", wrap(common.save_trainer_state))
    monkeypatch.setattr(common, "write_json", wrap(common.write_json))
    return count


def test_save_leaves_one_clean_checkpoint(tmp_path):
    assert find_checkpoint(tmp_path) is None
    _save(tmp_path, 1)
    _save(tmp_path, 2)
    assert find_checkpoint(tmp_path) == tmp_path / "checkpoint"
    _assert_whole(tmp_path / "checkpoint", 2)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["checkpoint"]


def test_kill_at_every_file_operation_of_a_save_keeps_a_complete_checkpoint(tmp_path, monkeypatch):
    n, ops_seen = 0, []
    while True:
        n += 1
        run = tmp_path / f"run{n}"
        _save(run, 1)
        _save(run, 2)
        with monkeypatch.context() as m:
            count = _kill_at(m, n)
            try:
                _save(run, 3)
                finished = True
            except Killed:
                finished = False
        ops_seen.append(count[0])
        ckpt = find_checkpoint(run)
        assert ckpt is not None, f"kill at op {n}: no checkpoint left"
        step = checkpoint_step(ckpt)
        assert step in (2, 3) and (finished is False or step == 3)
        _assert_whole(ckpt, step)
        # the resumed run saves again, and may be killed again at every point as well
        for m2 in range(1, 25):
            run2 = tmp_path / f"run{n}-{m2}"
            shutil.copytree(run, run2)
            with monkeypatch.context() as m:
                _kill_at(m, m2)
                try:
                    _save(run2, step + 1)
                except Killed:
                    pass
            c2 = find_checkpoint(run2)
            assert c2 is not None and checkpoint_step(c2) in (step, step + 1), (n, m2)
            _assert_whole(c2, checkpoint_step(c2))
            shutil.rmtree(run2)
        _save(run, 4)  # a clean save afterwards settles everything
        assert sorted(p.name for p in run.iterdir()) == ["checkpoint"]
        _assert_whole(run / "checkpoint", 4)
        if finished:
            break
    assert n >= 8  # the save has that many file operations, and each was a kill point


def test_checkpoint_without_marker_is_not_complete(tmp_path):
    _save(tmp_path, 1)
    shutil.copytree(tmp_path / "checkpoint", tmp_path / "checkpoint.tmp")
    (tmp_path / "checkpoint.tmp" / common.CHECKPOINT_MARKER).unlink()  # a half-written new checkpoint
    assert find_checkpoint(tmp_path) == tmp_path / "checkpoint"
    (tmp_path / "checkpoint" / common.CHECKPOINT_MARKER).write_text('{"st')  # marker cut short
    (tmp_path / "checkpoint" / "trainer_state.json").unlink()
    assert find_checkpoint(tmp_path) is None


def _rows(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def test_resume_truncates_metrics_to_the_checkpoint_step(tmp_path):
    log = MetricLogger(tmp_path)
    for s in range(1, 6):
        log.log(s, {"loss": 1.0 / s})
    log.close()
    with open(tmp_path / "metrics.csv", "a") as f:
        f.write("6,0.1")  # a row cut short by the kill (no newline)
    log = MetricLogger(tmp_path, resume=True, resume_step=3)  # the checkpoint was at step 3
    for s in range(4, 8):
        log.log(s, {"loss": 1.0 / s})
    log.close()
    rows = _rows(tmp_path / "metrics.csv")
    assert [int(r["step"]) for r in rows] == list(range(1, 8))
    assert float(rows[4]["loss"]) == pytest.approx(1 / 5)
    MetricLogger(tmp_path).close()  # a fresh run starts a new log
    assert not (tmp_path / "metrics.csv").exists()


def test_resume_from_interrupted_swap_finds_step_and_keeps_log(tmp_path, monkeypatch):
    """End to end: log steps 1..4, save at 2 and at 4 (killed mid-swap), resume, finish at 6."""
    log = MetricLogger(tmp_path)
    for s in range(1, 5):
        log.log(s, {"loss": float(s)})
        if s == 2:
            _save(tmp_path, 2)
    with monkeypatch.context() as m:
        real = os.replace
        calls = []

        def replace(a, b):  # kill between "checkpoint -> checkpoint.old" and "checkpoint.tmp -> checkpoint"
            calls.append(str(b))
            if str(b).endswith("checkpoint") and str(a).endswith("checkpoint.tmp"):
                raise Killed()
            return real(a, b)
        m.setattr(os, "replace", replace)
        with pytest.raises(Killed):
            _save(tmp_path, 4)
    assert not (tmp_path / "checkpoint").exists()  # the old code resumed from step 0 here and wiped the log
    ckpt = find_checkpoint(tmp_path)
    step = checkpoint_step(ckpt)
    assert step == 4
    log = MetricLogger(tmp_path, resume=True, resume_step=step)
    for s in range(step + 1, 7):
        log.log(s, {"loss": float(s)})
        _save(tmp_path, s)
    log.close()
    assert [int(r["step"]) for r in _rows(tmp_path / "metrics.csv")] == [1, 2, 3, 4, 5, 6]
    assert sorted(p.name for p in tmp_path.iterdir() if p.name.startswith("checkpoint")) == ["checkpoint"]
