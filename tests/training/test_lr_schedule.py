"""The SFT learning-rate schedule (transformers' cosine with minimum lr): values by hand and exact resume."""

from __future__ import annotations

import math

import torch
from transformers import get_cosine_with_min_lr_schedule_with_warmup

from admemo.training.common import load_trainer_state, save_trainer_state


def _opt():
    p = [torch.nn.Parameter(torch.zeros(2)), torch.nn.Parameter(torch.zeros(2))]
    return torch.optim.AdamW([{"params": [p[0]], "lr": 1e-3}, {"params": [p[1]], "lr": 2e-2}])


def _factor(s, total, warmup, min_f):
    if s < warmup:
        return s / warmup
    p = (s - warmup) / (total - warmup)
    return min_f + (1 - min_f) * 0.5 * (1 + math.cos(math.pi * p))


def test_linear_warmup_then_cosine_to_min_factor():
    opt = _opt()
    total, warmup, min_f = 30, 5, 0.01
    sched = get_cosine_with_min_lr_schedule_with_warmup(opt, warmup, total, min_lr_rate=min_f)
    for s in range(total + 1):
        for g, base in zip(opt.param_groups, (1e-3, 2e-2)):
            assert math.isclose(g["lr"], base * _factor(s, total, warmup, min_f), rel_tol=1e-12, abs_tol=1e-15), s
        opt.step()
        sched.step()


def test_resume_through_the_saved_trainer_state_is_exact(tmp_path):
    total, warmup = 20, 4
    opt = _opt()
    sched = get_cosine_with_min_lr_schedule_with_warmup(opt, warmup, total, min_lr_rate=0.01)
    ref = []
    for s in range(total):
        ref.append([g["lr"] for g in opt.param_groups])
        opt.step()
        sched.step()
        if s == 6:
            save_trainer_state(tmp_path, {"optimizer": opt.state_dict(), "scheduler": sched.state_dict()})
    opt2 = _opt()
    sched2 = get_cosine_with_min_lr_schedule_with_warmup(opt2, warmup, total, min_lr_rate=0.01)
    st = load_trainer_state(tmp_path)
    opt2.load_state_dict(st["optimizer"])
    sched2.load_state_dict(st["scheduler"])
    for s in range(7, total):
        assert [g["lr"] for g in opt2.param_groups] == ref[s], s  # bit-exact
        opt2.step()
        sched2.step()
