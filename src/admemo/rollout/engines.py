"""Rollout engines: who generates the responses of :func:`~admemo.rollout.engine.run_rollouts`.

An engine has ``generate`` with :meth:`Policy.generate <admemo.models.base.Policy.generate>`'s signature
(prompts with frames, temperature, top-p, max new tokens, stop strings, one generator or per-request seeds) and
``sync_weights(weights)``, which takes the trainer's current weights (``(name, tensor)`` pairs, the policy's
``state_dict`` names) after each optimiser update, and ``close()``, which releases what the engine holds on the
process (the vllm engine's launcher variables; nothing for hf). Prompts, parsing, rewards and advantages do not depend on the
engine.

- ``hf`` (:class:`HFEngine`): the policy's own batched ``generate`` (tiny and hf backends). Colocated with the
  trainer's module itself, nothing to sync; with a separate inference copy (the trainer's model is FSDP-sharded)
  the weights are loaded into the copy.
- ``vllm`` (:class:`~admemo.rollout.vllm_engine.VLLMEngine`): vLLM's offline ``LLM`` in the trainer's process on
  the trainer's GPU (TRL's colocate mode), hf backbones only.
"""

from __future__ import annotations

from typing import Iterable, Protocol

import torch

from admemo.errors import AdmemoError

ENGINES = ("hf", "vllm")


class RolloutEngine(Protocol):
    name: str

    def generate(self, prompts, temperature, top_p, max_new_tokens, stop_text=(), generator=None, seeds=None) -> list: ...

    def sync_weights(self, weights: Iterable[tuple[str, torch.Tensor]]) -> None: ...

    def close(self) -> None: ...


class HFEngine:
    """``hf``: ``policy.generate`` (batched, KV cache; the image encoding of a clip step shared by its K prompts)."""

    name = "hf"

    def __init__(self, policy, colocated: bool = True):
        self.policy = policy
        self.colocated = colocated
        """True: ``policy`` is the trainer's own module (weights are always current)."""

    def generate(self, prompts, temperature, top_p, max_new_tokens, stop_text=(), generator=None, seeds=None):
        kw = {} if seeds is None else {"seeds": seeds}
        return self.policy.generate(prompts, temperature, top_p, max_new_tokens, stop_text, generator, **kw)

    def sync_weights(self, weights) -> None:
        if self.colocated:
            return
        state = dict(weights)
        missing, unexpected = self.policy.load_state_dict(state, strict=False)
        missing = [m for m in missing if not m.endswith("inv_freq")]
        if missing or unexpected:
            raise AdmemoError(f"hf engine: weights do not match the inference copy (missing {missing[:5]}, "
                              f"unexpected {unexpected[:5]})")

    def close(self) -> None:
        """Nothing to release: the policy belongs to the caller."""


def make_engine(name: str, policy, model_dir=None, colocated: bool = True, **vllm_kw) -> RolloutEngine:
    """The engine ``name`` for ``policy`` (``vllm``: built from the saved model directory ``model_dir``)."""
    if name == "hf":
        return HFEngine(policy, colocated)
    if name == "vllm":
        from admemo.rollout.vllm_engine import VLLMEngine
        if model_dir is None:
            raise AdmemoError("the vllm engine needs the policy's saved model directory")
        return VLLMEngine(policy, model_dir, **vllm_kw)
    raise AdmemoError(f"unknown rollout engine {name!r} (known: {', '.join(ENGINES)})")
