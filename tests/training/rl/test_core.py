"""Da Capo math against hand computations, eq. 1, and Claim 1 (exact enumeration)."""

import itertools

import numpy as np
import pytest
import torch

from admemo.rl import (BLOCK_MEM, BLOCK_NONE, BLOCK_TRAJ, BLOCK_VQA, dacapo_advantages, kl_k3, ppo_loss,
                       token_advantages)

R_DRIVE = torch.tensor([[-0.2, -0.4, -0.1], [-0.6, -0.2, -0.3]], dtype=torch.float64)  # K=2, n=3
R_VQA = torch.tensor([1.0, 0.0], dtype=torch.float64)


def _pair(x0, x1):
    """K = 2 by hand: centred +-(x0 - x1)/2 over the unbiased std |x0 - x1|/sqrt(2), plus 1e-6."""
    d = x0 - x1
    return [d / 2 / (abs(d) / np.sqrt(2) + 1e-6), -d / 2 / (abs(d) / np.sqrt(2) + 1e-6)]


def test_hand_computed_dacapo():
    a_d, a_m, a_v = dacapo_advantages(R_DRIVE, R_VQA, lam=0.5)
    gd = R_DRIVE.numpy() / 3
    np.testing.assert_allclose(a_d.numpy().T, [_pair(*gd[:, j]) for j in range(3)], rtol=1e-12)
    g_mem = [(-0.7 / 3 + 0.5, -1.1 / 3), (-0.5 / 3 + 0.5, -0.5 / 3), (-0.1 / 3 + 0.5, -0.1)]
    np.testing.assert_allclose(a_m.numpy().T, [_pair(*g) for g in g_mem], rtol=1e-12)
    np.testing.assert_allclose(a_v.numpy(), _pair(0.5, 0.0), rtol=1e-12)
    assert abs(float(a_v[0]) - 1 / np.sqrt(2)) < 1e-5


def test_capo_and_const_values():
    a_d, a_m, a_v = dacapo_advantages(R_DRIVE, R_VQA, lam=0.5, variant="capo")
    np.testing.assert_allclose(a_d[:, 0].numpy(), [0.4 / 3 / 2, -0.4 / 3 / 2])  # r: -0.2 vs -0.6
    g1 = torch.tensor([-0.7 / 3 + 0.5, -1.1 / 3])
    np.testing.assert_allclose(a_m[:, 0].numpy(), (g1 - g1.mean()).numpy(), atol=1e-12)
    np.testing.assert_allclose(a_v.numpy(), [0.25, -0.25])
    c_d, c_m, c_v = dacapo_advantages(R_DRIVE, R_VQA, lam=0.5, variant="capo_const")
    np.testing.assert_allclose(c_v.numpy(), [0.25 / 0.4, -0.25 / 0.4])
    torch.testing.assert_close(c_m, a_m / 0.4)


def test_grpo_traj_is_one_return_for_all_tokens():
    a_d, a_m, a_v = dacapo_advantages(R_DRIVE, R_VQA, lam=0.5, variant="grpo_traj")
    R = R_DRIVE.mean(1) + 0.5 * R_VQA
    expect = (R - R.mean()) / (R.std() + 1e-6)
    torch.testing.assert_close(a_v, expect)
    torch.testing.assert_close(a_d, expect[:, None].expand(2, 3))
    torch.testing.assert_close(a_m, expect[:, None].expand(2, 3))


@pytest.mark.parametrize("variant", ["dacapo", "capo", "capo_const", "grpo_traj"])
def test_all_equal_groups_give_zero(variant):
    r = torch.full((4, 5), -0.3, dtype=torch.float64)
    for a in dacapo_advantages(r, torch.ones(4), variant=variant):
        assert torch.count_nonzero(a) == 0
    # equal at one step only: that step's driving advantage is 0, others are not
    r2 = torch.tensor([[-0.1, -0.5], [-0.1, -0.2]], dtype=torch.float64)
    a_d, _, _ = dacapo_advantages(r2, torch.zeros(2), variant="dacapo")
    assert a_d[:, 0].abs().sum() == 0 and a_d[:, 1].abs().sum() > 0


def test_unknown_variant():
    with pytest.raises(ValueError, match="variant"):
        dacapo_advantages(R_DRIVE, R_VQA, variant="ppo")


def test_token_block_assignment():
    a_d, a_m, a_v = dacapo_advantages(R_DRIVE, R_VQA, variant="capo")
    blocks = torch.tensor([[BLOCK_NONE, BLOCK_MEM, BLOCK_MEM, BLOCK_TRAJ, BLOCK_TRAJ],
                           [BLOCK_MEM, BLOCK_TRAJ, BLOCK_NONE, BLOCK_NONE, BLOCK_NONE],
                           [BLOCK_VQA, BLOCK_VQA, BLOCK_NONE, BLOCK_NONE, BLOCK_NONE]])
    rollout, step = torch.tensor([0, 1, 1]), torch.tensor([2, 0, -1])
    t = token_advantages(blocks, a_d, a_m, a_v, step, rollout)
    assert t[0, 0] == 0 and t[0, 1] == a_m[0, 2] and t[0, 3] == a_d[0, 2]
    assert t[1, 0] == a_m[1, 0] and t[1, 1] == a_d[1, 0] and t[1, 2] == 0
    assert t[2, 0] == a_v[1] and t[2, 1] == a_v[1] and t[2, 3] == 0


def test_loss_matches_direct_transcription_of_eq1():
    g = torch.Generator().manual_seed(0)
    B, L = 5, 7
    logp = torch.randn(B, L, generator=g, dtype=torch.float64) * 0.3 - 1
    old = logp + torch.randn(B, L, generator=g, dtype=torch.float64) * 0.3
    ref = logp + torch.randn(B, L, generator=g, dtype=torch.float64) * 0.2
    adv = torch.randn(B, L, generator=g, dtype=torch.float64)
    mask = torch.rand(B, L, generator=g) > 0.3
    mask[:, 0] = True
    loss, stats = ppo_loss(logp, old, adv, mask, ref_logp=ref, kl_coef=0.001)
    total = 0.0
    for i in range(B):  # -(1/n) sum_i 1/|y_i| sum_j min(rho A, clip(rho) A) + beta KL
        idx = [j for j in range(L) if mask[i, j]]
        s = 0.0
        for j in idx:
            rho = float(torch.exp(logp[i, j] - old[i, j]))
            a = float(adv[i, j])
            s += min(rho * a, min(max(rho, 0.8), 1.28) * a)
        kl = sum(float(torch.exp(ref[i, j] - logp[i, j]) - (ref[i, j] - logp[i, j]) - 1) for j in idx)
        total += (-s + 0.001 * kl) / len(idx)
    assert float(loss) == pytest.approx(total / B, rel=1e-10)
    assert 0 <= stats["clip_frac"] <= 1


def test_truncated_importance_weight_is_detached_and_capped():
    logp = torch.zeros(1, 2, requires_grad=True, dtype=torch.float64)
    old = torch.zeros(1, 2, dtype=torch.float64)
    roll = torch.tensor([[-2.0, 0.0]], dtype=torch.float64)  # pi_old / pi_rollout = e^2 -> capped at 2
    adv = torch.ones(1, 2, dtype=torch.float64)
    loss, _ = ppo_loss(logp, old, adv, torch.ones(1, 2, dtype=torch.bool), rollout_logp=roll, kl_coef=0)
    assert float(loss.detach()) == pytest.approx(-(2.0 + 1.0) / 2)
    loss.backward()
    np.testing.assert_allclose(logp.grad.numpy(), [[-1.0, -0.5]])  # d/dlogp of -w*rho*A/2 at rho=1


def test_k3_nonnegative_and_zero_at_equality():
    x = torch.randn(100, dtype=torch.float64)
    assert (kl_k3(x, x + torch.randn(100, dtype=torch.float64)) >= 0).all()
    assert kl_k3(x, x).abs().max() == 0


def _traj_centred(r_drive, r_vqa, lam, _variant):
    """Group-centred trajectory-level return, no std (the right-hand side of Claim 1)."""
    R = r_drive.mean(1) + lam * r_vqa
    a = R - R.mean()
    return a[:, None].expand_as(r_drive), a[:, None].expand_as(r_drive), a


def _expected_gradient(variant, K=2, n=2, lam=0.5, seed=0, adv_fn=dacapo_advantages):
    """Exact expected score-function gradient of a tabular memory/trajectory/answer policy.

    Step j: memory m_j ~ pi(. | m_{j-1}), trajectory tau_j ~ pi(. | m_j) (not fed forward), reward
    r_j(m_j, tau_j); at the end an answer a ~ pi(. | m_n), reward r_vqa(a, m_n). Enumerates all
    K-rollout groups (K=2: 1024 groups), so the expectation is exact: no sampling error.
    """
    g = torch.Generator().manual_seed(seed)
    th_m = torch.randn(n, 2, 2, generator=g, dtype=torch.float64, requires_grad=True)  # [j, prev, m]
    th_t = torch.randn(n, 2, 2, generator=g, dtype=torch.float64, requires_grad=True)  # [j, m, tau]
    th_a = torch.randn(2, 2, generator=g, dtype=torch.float64, requires_grad=True)  # [m_n, a]
    r_tab = torch.rand(n, 2, 2, generator=g, dtype=torch.float64) - 1  # r_j(m, tau)
    v_tab = (torch.rand(2, 2, generator=g) > 0.5).double()
    outcomes = list(itertools.product(*[range(2)] * (2 * n + 1)))  # m_1, tau_1, ..., m_n, tau_n, a
    total = 0.0
    for group in itertools.product(range(len(outcomes)), repeat=K):
        logps, rd, rv, lp_blocks = [], [], [], []
        for o in (outcomes[k] for k in group):
            prev, lp, lpm, lpt, rr = 0, 0.0, [], [], []
            for j in range(n):
                m, tau = o[2 * j], o[2 * j + 1]
                a_m = torch.log_softmax(th_m[j, prev], 0)[m]
                a_t = torch.log_softmax(th_t[j, m], 0)[tau]
                lpm.append(a_m), lpt.append(a_t), rr.append(r_tab[j, m, tau])
                lp = lp + a_m + a_t
                prev = m
            a_a = torch.log_softmax(th_a[prev], 0)[o[-1]]
            lp = lp + a_a
            logps.append(lp), rd.append(torch.stack(rr)), rv.append(v_tab[prev, o[-1]])
            lp_blocks.append((torch.stack(lpm), torch.stack(lpt), a_a))
        p = torch.exp(sum(logps)).detach()
        a_d, a_m, a_v = adv_fn(torch.stack(rd), torch.stack(rv), lam, variant)
        sur = sum((a_m[i] * lpm).sum() + (a_d[i] * lpt).sum() + a_v[i] * la for i, (lpm, lpt, la) in enumerate(lp_blocks))
        total = total + p * sur
    return torch.autograd.grad(total, [th_m, th_t, th_a])


@pytest.mark.slow
def test_claim1_causal_returns_equal_trajectory_level_in_expectation():
    capo = _expected_gradient("capo")
    traj = _expected_gradient(None, adv_fn=_traj_centred)
    for a, b in zip(capo, traj):
        torch.testing.assert_close(a, b, atol=1e-10, rtol=1e-8)
    dacapo = _expected_gradient("dacapo")
    assert any((a - b).abs().max() > 1e-6 for a, b in zip(dacapo, capo))  # std breaks the equivalence
