import csv

import numpy as np
import pytest
import torch

from admemo.rl import BLOCK_MEM, BLOCK_TRAJ, dacapo_advantages, ppo_loss, token_advantages
from admemo.training.rl.trainer import RLConfig, train_rl


def test_dacapo_updates_raise_reward_on_a_tiny_task():
    """K rollouts of n steps: a memory token at step 0 (VQA reward = it equals 1) and a trajectory token per step
    (driving reward = -|a - target_j| / 3). Da Capo advantages + the PPO loss must raise the mean reward."""
    torch.manual_seed(0)
    K, n, target = 8, 3, torch.tensor([2, 0, 3])
    th_traj = torch.zeros(n, 4, requires_grad=True)
    th_mem = torch.zeros(2, requires_grad=True)
    opt = torch.optim.Adam([th_traj, th_mem], lr=0.3)
    means = []
    for it in range(40):
        with torch.no_grad():
            a = torch.distributions.Categorical(logits=th_traj).sample((K,))  # (K, n)
            m = torch.distributions.Categorical(logits=th_mem).sample((K,))  # (K,)
            r_drive = -(a - target).abs().double() / 3
            r_vqa = (m == 1).double()
        means.append(float(r_drive.mean() + 0.5 * r_vqa.mean()))
        a_d, a_m, a_v = dacapo_advantages(r_drive, r_vqa, 0.5, "dacapo")
        # rows (rollout i, step j): tokens [memory (only at step 0), trajectory]
        rollout = torch.arange(K).repeat_interleave(n)
        step = torch.arange(n).repeat(K)
        blocks = torch.tensor([[BLOCK_MEM if j == 0 else 0, BLOCK_TRAJ] for j in step.tolist()])
        adv = token_advantages(blocks, a_d, a_m, a_v, step, rollout).float()
        lp_t = torch.log_softmax(th_traj, -1)[step, a[rollout, step]]
        lp_m = torch.log_softmax(th_mem, -1)[m[rollout]]
        logp = torch.stack([lp_m, lp_t], 1)
        loss, _ = ppo_loss(logp, logp.detach(), adv, blocks > 0, kl_coef=0.0)
        opt.zero_grad()
        loss.backward()
        opt.step()
    assert np.mean(means[-5:]) > np.mean(means[:5]) + 0.2


def _rows(run):
    with open(run / "metrics.csv") as f:
        return list(csv.DictReader(f))


@pytest.mark.slow
def test_rl_trainer_logs_and_resumes(tiny_model_factory, tiny_data, tmp_path):
    m = tiny_model_factory()
    m.save_pretrained(tmp_path / "sft")
    kw = dict(init=tmp_path / "sft", data=tiny_data, clips_per_step=2, k=3, max_new_tokens=10, accum_rows=64,
              micro_batch=32, window=8)
    train_rl(RLConfig.tiny_preset(out=tmp_path / "a", steps=2, **kw))
    rows = _rows(tmp_path / "a")
    assert len(rows) == 2
    for key in ("reward", "l2", "vqa_acc", "decode_rate", "loss", "kl", "clip_frac", "grad_norm"):
        assert key in rows[0]
    train_rl(RLConfig.tiny_preset(out=tmp_path / "b", steps=1, **kw))
    train_rl(RLConfig.tiny_preset(out=tmp_path / "b", steps=2, resume=True, **kw))
    again = _rows(tmp_path / "b")
    for x, y in zip(rows, again):
        for key in ("reward", "loss", "kl"):
            assert float(x[key]) == pytest.approx(float(y[key]), rel=1e-6, abs=1e-9, nan_ok=True), key


def test_rl_keeps_the_response_order_the_model_was_trained_in(tiny_model_factory, tiny_data, tmp_path):
    from admemo.models.loading import load_policy
    from admemo.training.sft import spec_for
    m = tiny_model_factory()
    m.agent_spec = spec_for(m, "ours", 8).replace(response_order="cot-traj-mem")
    m.save_pretrained(tmp_path / "sft")
    run = train_rl(RLConfig.tiny_preset(init=tmp_path / "sft", data=tiny_data, out=tmp_path / "rl", steps=1,
                                        clips_per_step=1, k=2, max_new_tokens=8, accum_rows=64, micro_batch=32, window=8))
    assert load_policy(run).agent_spec.response_order == "cot-traj-mem"
