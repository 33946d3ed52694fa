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
