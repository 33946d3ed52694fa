"""``vllm`` rollout engine: vLLM's offline ``LLM`` colocated with the trainer (TRL's ``vllm_mode="colocate"``).

Every trainer rank builds its own engine on its own GPU from the policy's saved model directory (an ``hf``
backbone: config, weights, tokenizer with admemo's tokens, image processor), with
``distributed_executor_backend="external_launcher"`` (vLLM joins the launcher's process group instead of
spawning workers), ``logprobs_mode="processed_logprobs"`` and ``gpu_memory_utilization`` small enough to leave
the training memory. Mapping of one request (one admemo prompt), one to one:

============================  =====================================================================
admemo                        vLLM
============================  =====================================================================
prompt text, ``<|image|>``    ``{"prompt": text with <|vision_start|><|image_pad|><|vision_end|> per frame,
                              "multi_modal_data": {"image": [PIL images]}}`` (vLLM's Qwen-VL processor expands
                              each image pad to the frame's grid, as ``HFVLA`` does)
temperature (0 = greedy)      ``SamplingParams.temperature`` (top-p 1 when greedy)
top-p                         ``top_p``
max new tokens                ``max_tokens``
seed of the request           ``seed`` (per-request seeds; from the batch generator when none are given)
stop strings                  ``stop_token_ids`` (admemo's stops are single special tokens) + EOS
sampled tokens' log-probs     ``logprobs=0``: the sampled token's log-prob after temperature and top-p
============================  =====================================================================

The returned ``Sample`` has the generated ids (the stop token included, as the hf engine) and their log-probs
(vLLM's processed ones: tempered and renormalised over the nucleus, the sampler's own probabilities, so the
truncated importance weight of the PPO loss corrects for them exactly), and the text decoded with the policy's
own tokenizer, so parsing is the hf engine's.

Weights after each optimiser update (:meth:`VLLMEngine.sync_weights`): each tensor is pushed by its Hugging Face
name with ``llm.llm_engine.model_executor.driver_worker.model_runner.model.load_weights([(name, tensor)])`` (TRL's
colocate path; vLLM's model maps HF names itself), then ``llm.reset_prefix_cache()``. With ``sleep=True`` the
engine sleeps between generations (``llm.sleep(level=1)``: weights to CPU, KV cache freed) and wakes up
(``llm.wake_up()``) before a push or a generation. ``vllm`` is imported when an engine is built, never before.

Launcher variables: a process that no launcher started has no ``RANK`` / ``LOCAL_RANK`` / ``WORLD_SIZE`` /
``MASTER_ADDR`` / ``MASTER_PORT``, which vLLM's external launcher reads. The engine sets the missing ones (one
process, a free port) for its own lifetime only: :meth:`VLLMEngine.close` (also the end of a ``with`` block, or the
engine being garbage-collected) removes the ones it added, so later code in the process (a 1-process ``train sft``
started afterwards, a subprocess inheriting the environment) does not take itself for a launched rank. Variables
that were already set (``torchrun``) are never touched.
"""

from __future__ import annotations

import os
import socket
import weakref
from pathlib import Path

import numpy as np
import torch

from admemo.agent.grammar import IMAGE
from admemo.errors import AdmemoError
from admemo.models.base import Sample


def import_vllm():
    try:
        import vllm
    except ImportError as e:
        raise AdmemoError("--engine vllm needs vLLM on a CUDA machine: pip install 'admemo[vllm]' (docs/scale.md)") from e
    return vllm


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


LAUNCHER_VARS = ("RANK", "LOCAL_RANK", "WORLD_SIZE", "MASTER_ADDR", "MASTER_PORT")


def launcher_env() -> dict[str, str]:
    """Set the torch.distributed variables vLLM's external launcher reads that are missing (one process, as TRL does).

    Returns the variables it added with their values (those already set are left as they are), for
    :func:`restore_launcher_env`."""
    defaults = {"RANK": "0", "LOCAL_RANK": "0", "WORLD_SIZE": "1", "MASTER_ADDR": "127.0.0.1"}
    added = {}
    for k in LAUNCHER_VARS:
        if k not in os.environ:
            added[k] = os.environ[k] = defaults[k] if k in defaults else str(_free_port())
    return added


def restore_launcher_env(added: dict[str, str]) -> None:
    """Remove the variables :func:`launcher_env` added (those someone has since changed are kept: not ours any more)."""
    for k, v in added.items():
        if os.environ.get(k) == v:
            del os.environ[k]
    added.clear()


def hf_name(name: str) -> str | None:
    """A policy ``state_dict`` name as the Hugging Face checkpoint names it (None: not a weight vLLM has).

    ``HFVLA`` keeps the transformers model as ``model``; peft wrappers add ``base_model.model.`` and
    ``.base_layer`` (adapters are merged before the push and their own tensors skipped)."""
    if not name.startswith("model."):
        return None
    name = name[len("model."):]
    if "lora_" in name or "trainable_tokens" in name or "original_module" in name:
        return None
    name = name.removeprefix("base_model.model.").replace(".base_layer", "").replace("_checkpoint_wrapped_module.", "")
    return name.replace("modules_to_save.default.", "")


class VLLMEngine:
    """See the module docstring. The launcher variables it adds last until :meth:`close` (or ``with`` exit, or
    garbage collection); call ``close`` when done so they do not outlive the engine."""

    name = "vllm"

    def __init__(self, policy, model_dir, *, gpu_memory_utilization: float = 0.3, max_model_len: int | None = None,
                 seed: int = 0, sleep: bool = False, dtype: str = "auto", max_images: int = 16, **llm_kwargs):
        if getattr(policy, "backend", None) != "hf":
            raise AdmemoError(f"the vllm engine runs hf backbones only (this policy is {getattr(policy, 'backend', '?')!r}); "
                              "use --engine hf")
        vllm = import_vllm()
        self.policy, self.vllm, self.sleep = policy, vllm, sleep
        self.stop_cache: dict = {}
        self._added_env = launcher_env()
        # restores the environment when the engine is collected without close(); the callback holds no reference to self
        self._finalizer = weakref.finalize(self, restore_launcher_env, self._added_env)
        try:
            self.llm = vllm.LLM(model=str(Path(model_dir)), tensor_parallel_size=1, dtype=dtype,
                                gpu_memory_utilization=gpu_memory_utilization, max_model_len=max_model_len,
                                enable_sleep_mode=sleep, distributed_executor_backend="external_launcher", seed=seed,
                                logprobs_mode="processed_logprobs", limit_mm_per_prompt={"image": max_images},
                                **llm_kwargs)
        except BaseException:
            self._finalizer()
            raise
        self._awake = True
        if sleep:
            self._sleep()

    # -- lifetime -----------------------------------------------------------------------------
    def close(self) -> None:
        """End the engine's hold on the process: the launcher variables it added are removed (idempotent)."""
        self._finalizer()

    def __enter__(self) -> VLLMEngine:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # -- requests -----------------------------------------------------------------------------
    def request(self, prompt) -> dict:
        """One admemo prompt as a vLLM prompt dict (text with the backbone's image placeholders, PIL frames)."""
        from PIL import Image
        c = self.policy.config
        parts = prompt.text.split(IMAGE)
        frames = [] if prompt.images is None else list(np.asarray(prompt.images))
        if len(parts) - 1 != len(frames):
            raise ValueError(f"prompt has {len(parts) - 1} image placeholders for {len(frames)} frames")
        text = parts[0] + "".join(c.vision_start + c.image_token + c.vision_end + p for p in parts[1:])
        req = {"prompt": text}
        if frames:
            req["multi_modal_data"] = {"image": [Image.fromarray(np.ascontiguousarray(f)) for f in frames]}
        return req

    def stop_ids(self, stop_text) -> list[int]:
        key = tuple(stop_text)
        if key not in self.stop_cache:
            tok = self.policy.tokenizer
            ids = [tok.convert_tokens_to_ids(t) for t in stop_text] + [tok.eos_token_id]
            self.stop_cache[key] = [i for i in dict.fromkeys(ids) if i is not None and i != tok.unk_token_id]
        return self.stop_cache[key]

    def sampling_params(self, temperature: float, top_p: float, max_new_tokens: int, stop_text, seed: int):
        greedy = temperature <= 0
        return self.vllm.SamplingParams(n=1, temperature=0.0 if greedy else float(temperature),
                                        top_p=1.0 if greedy else float(top_p), max_tokens=int(max_new_tokens),
                                        seed=int(seed), stop_token_ids=self.stop_ids(stop_text), logprobs=0,
                                        skip_special_tokens=False)

    def generate(self, prompts, temperature, top_p, max_new_tokens, stop_text=(), generator=None, seeds=None):
        if seeds is None:  # one stream for the batch: draw each request's seed from it
            seeds = torch.randint(0, 2**62, (len(prompts),), generator=generator).tolist()
        self._wake()
        params = [self.sampling_params(temperature, top_p, max_new_tokens, stop_text, s) for s in seeds]
        outs = self.llm.generate([self.request(p) for p in prompts], sampling_params=params, use_tqdm=False)
        if self.sleep:
            self._sleep()
        samples = []
        for o in outs:
            c = o.outputs[0]
            ids = list(c.token_ids)
            lps = [float(step[t].logprob) for step, t in zip(c.logprobs, ids)] if c.logprobs is not None else None
            if lps is None or len(lps) != len(ids):
                raise AdmemoError("vllm engine: the engine returned no log-prob per sampled token (logprobs=0 ignored?)")
            samples.append(Sample(ids, lps, self.policy.decode(ids)))
        return samples

    # -- weights ------------------------------------------------------------------------------
    def sync_weights(self, weights) -> int:
        """Push the trainer's weights (policy ``state_dict`` names, adapters already merged); returns how many."""
        self._wake()
        model = self.llm.llm_engine.model_executor.driver_worker.model_runner.model
        n = 0
        for name, t in weights:
            name = hf_name(name)
            if name is None:
                continue
            model.load_weights([(name, t.detach())])
            n += 1
        self.llm.reset_prefix_cache()
        if self.sleep:
            self._sleep()
        return n

    def _sleep(self) -> None:
        if self._awake:
            self.llm.sleep(level=1)
            self._awake = False

    def _wake(self) -> None:
        if not self._awake:
            self.llm.wake_up()
            self._awake = True
