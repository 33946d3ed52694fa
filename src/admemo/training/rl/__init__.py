"""Da Capo semi-closed-loop RL: the math (``core``), separate from any trainer."""

from admemo.training.rl.core import (BLOCK_MEM, BLOCK_NONE, BLOCK_TRAJ, BLOCK_VQA, VARIANTS, dacapo_advantages,
                                     dacapo_returns, group_normalize, kl_k3, masked_seq_mean, ppo_loss,
                                     token_advantages)

__all__ = ["BLOCK_MEM", "BLOCK_NONE", "BLOCK_TRAJ", "BLOCK_VQA", "VARIANTS", "dacapo_advantages", "dacapo_returns",
           "group_normalize", "kl_k3", "masked_seq_mean", "ppo_loss", "token_advantages"]
