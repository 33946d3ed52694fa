"""Rollout engines: the hf engine and the vllm engine against a test double of vLLM's documented offline API.

``VLLMDouble`` is a test double, not vLLM: a fake ``vllm`` module whose ``LLM`` / ``SamplingParams`` take exactly the
documented arguments the engine uses (``vllm.LLM(model, *, tensor_parallel_size, dtype, gpu_memory_utilization,
max_model_len, enable_sleep_mode, distributed_executor_backend, seed, logprobs_mode, limit_mm_per_prompt)``,
``LLM.generate(prompts, sampling_params=[...], use_tqdm=False) -> [RequestOutput]`` with
``outputs[0].token_ids`` / ``outputs[0].logprobs`` (one ``{token_id: Logprob}`` per generated token),
``SamplingParams(n, temperature, top_p, max_tokens, seed, stop_token_ids, logprobs, skip_special_tokens)``,
``llm.llm_engine.model_executor.driver_worker.model_runner.model.load_weights([(name, tensor)])``,
``llm.reset_prefix_cache()``, ``llm.sleep(level)``, ``llm.wake_up()``). Behind the API it "generates" with its own
copy of the model loaded from the directory (the hf backend with the request's seed), so the engine's mapping
of prompts, images, sampling parameters, stop tokens, log-probs and weights is what is tested.
"""

import gc
import os
import subprocess
import sys
import types
from dataclasses import dataclass

import numpy as np
import pytest
import torch

from tests.models.test_hf import tiny_qwen2vl

SAMPLING_KEYS = {"n", "temperature", "top_p", "max_tokens", "seed", "stop_token_ids", "logprobs", "skip_special_tokens"}
LLM_KEYS = {"tensor_parallel_size", "dtype", "gpu_memory_utilization", "max_model_len", "enable_sleep_mode",
            "distributed_executor_backend", "seed", "logprobs_mode", "limit_mm_per_prompt"}



@pytest.fixture(autouse=True)
def _no_launcher_environment(monkeypatch):
    """Each test starts as a process no launcher started, and must leave no launcher variable behind: the engine
    removes the ones it adds when closed or collected (a leak once made a later 1-process ``train sft`` start a
    process group on a used port)."""
    from admemo.rollout.vllm_engine import LAUNCHER_VARS
    for k in LAUNCHER_VARS:
        monkeypatch.delenv(k, raising=False)
    yield
    gc.collect()
    leaked = {k: os.environ.pop(k) for k in LAUNCHER_VARS if k in os.environ}
    assert not leaked, f"launcher variables outlived the engine: {leaked}"


@dataclass
class Logprob:
    logprob: float
    rank: int = 1


class SamplingParamsDouble:
    def __init__(self, **kw):
        unknown = set(kw) - SAMPLING_KEYS
        if unknown:
            raise TypeError(f"SamplingParams double: unexpected {unknown}")
        self.__dict__.update(kw)


class VLLMDouble:
    """The fake ``LLM``: see the module docstring."""

    instances: list = []

    def __init__(self, model, **kw):
        unknown = set(kw) - LLM_KEYS
        if unknown:
            raise TypeError(f"LLM double: unexpected {unknown}")
        from admemo.models.loading import load_policy
        self.kw, self.policy = kw, load_policy(model)
        self.pushed, self.resets, self.sleeps, self.wakes = [], 0, 0, 0
        runner = types.SimpleNamespace(model=types.SimpleNamespace(load_weights=self._load_weights))
        self.llm_engine = types.SimpleNamespace(model_executor=types.SimpleNamespace(
            driver_worker=types.SimpleNamespace(model_runner=runner)))
        VLLMDouble.instances.append(self)

    def _load_weights(self, weights):
        own = self.policy.model.state_dict()
        for name, t in weights:
            own[name].copy_(t)  # a KeyError here: a name vLLM's HF-name loader would not know
            self.pushed.append(name)

    def generate(self, prompts, sampling_params=None, use_tqdm=True):
        from admemo.agent.grammar import IMAGE
        from admemo.models.base import PromptInput
        c = self.policy.config
        outs = []
        for req, sp in zip(prompts, sampling_params):
            imgs = req.get("multi_modal_data", {}).get("image", [])
            placeholder = c.vision_start + c.image_token + c.vision_end
            assert req["prompt"].count(placeholder) == len(imgs)
            frames = np.stack([np.asarray(i) for i in imgs]) if imgs else None
            p = PromptInput(req["prompt"].replace(placeholder, IMAGE), frames)
            stop = [self.policy.tokenizer.convert_ids_to_tokens(i) for i in sp.stop_token_ids]
            s = self.policy.generate([p], sp.temperature, sp.top_p, sp.max_tokens, tuple(stop), seeds=[sp.seed])[0]
            comp = types.SimpleNamespace(token_ids=list(s.ids), logprobs=[{t: Logprob(lp)} for t, lp in zip(s.ids, s.logps)])
            outs.append(types.SimpleNamespace(outputs=[comp]))
        return outs

    def reset_prefix_cache(self):
        self.resets += 1

    def sleep(self, level=1):
        self.sleeps += 1

    def wake_up(self, tags=None):
        self.wakes += 1


@pytest.fixture
def vllm_double(monkeypatch):
    mod = types.ModuleType("vllm")
    mod.LLM, mod.SamplingParams = VLLMDouble, SamplingParamsDouble
    monkeypatch.setitem(sys.modules, "vllm", mod)
    VLLMDouble.instances.clear()
    return mod


@pytest.fixture
def hf_dir(tmp_path):
    m = tiny_qwen2vl()
    m.save_pretrained(tmp_path / "hf")
    return tmp_path / "hf"


def test_vllm_engine_maps_requests_and_sampling_one_to_one(vllm_double, hf_dir):
    from admemo.models.base import PromptInput
    from admemo.models.loading import load_policy
    from admemo.rollout.engines import make_engine
    policy = load_policy(hf_dir)
    eng = make_engine("vllm", policy, model_dir=hf_dir, gpu_memory_utilization=0.25, seed=3)
    llm = VLLMDouble.instances[0]
    assert llm.kw["distributed_executor_backend"] == "external_launcher" and llm.kw["logprobs_mode"] == "processed_logprobs"
    assert llm.kw["gpu_memory_utilization"] == 0.25 and llm.kw["seed"] == 3
    req = eng.request(PromptInput("<|image|><|image|> Drive.", np.full((2, 64, 128, 3), 90, np.uint8)))
    assert req["prompt"] == "<|vision_start|><|image_pad|><|vision_end|>" * 2 + " Drive."
    assert [i.size for i in req["multi_modal_data"]["image"]] == [(128, 64)] * 2
    sp = eng.sampling_params(0.6, 0.98, 48, ("<|mem_end|>",), 11)
    tok = policy.tokenizer
    assert (sp.temperature, sp.top_p, sp.max_tokens, sp.seed, sp.logprobs, sp.n) == (0.6, 0.98, 48, 11, 0, 1)
    assert sp.stop_token_ids == [tok.convert_tokens_to_ids("<|mem_end|>"), tok.eos_token_id]
    greedy = eng.sampling_params(0.0, 0.98, 8, (), 1)
    assert (greedy.temperature, greedy.top_p) == (0.0, 1.0)


def test_vllm_engine_gives_the_hf_engines_rollouts_and_advantages(vllm_double, hf_dir, tiny_data):
    from admemo.models.loading import load_policy
    from admemo.rollout.engine import run_rollouts
    from admemo.rollout.engines import make_engine
    from admemo.schema import read_clips
    from admemo.training.rl.trainer import _rows
    from admemo.training.sft import spec_for
    policy = load_policy(hf_dir)
    spec = spec_for(policy, "ours", 4)
    clips = list(read_clips(tiny_data / "test.parquet"))[:1]
    kw = dict(temperature=1.0, top_p=0.9, max_new_tokens=3, seed=5)
    hf = run_rollouts(policy, spec, clips, 2, engine=make_engine("hf", policy), **kw)
    vl = run_rollouts(policy, spec, clips, 2, engine=make_engine("vllm", policy, model_dir=hf_dir), **kw)
    assert [(r.clip, r.rollout, r.step, r.ids, r.status, r.reward) for r in hf.records] == \
        [(r.clip, r.rollout, r.step, r.ids, r.status, r.reward) for r in vl.records]
    for (a, x), (b, y) in zip(_rows(hf, "dacapo", 0.5), _rows(vl, "dacapo", 0.5)):
        torch.testing.assert_close(x, y)
        np.testing.assert_allclose(a.logps, b.logps, atol=1e-5)


def test_vllm_engine_pushes_weights_by_hf_name_after_an_update(vllm_double, hf_dir):
    from admemo.distributed.config import ParallelConfig
    from admemo.distributed.env import init_distributed
    from admemo.distributed.parallel import Parallel
    from admemo.models.base import PromptInput
    from admemo.models.loading import load_policy
    from admemo.rollout.engines import make_engine
    policy = load_policy(hf_dir)
    eng = make_engine("vllm", policy, model_dir=hf_dir, sleep=True)
    llm = VLLMDouble.instances[0]
    prompt = [PromptInput("<|image|> Drive.", np.full((1, 64, 128, 3), 40, np.uint8))]
    with torch.no_grad():
        for p in policy.model.parameters():
            p.add_(0.05 * torch.randn_like(p))
    before = eng.generate(prompt, 0.0, 1.0, 4, (), seeds=[1])[0]
    mine = policy.generate(prompt, 0.0, 1.0, 4, (), seeds=[1])[0]
    par = Parallel(policy, ParallelConfig(), init_distributed())
    n = eng.sync_weights(par.named_weights())
    after = eng.generate(prompt, 0.0, 1.0, 4, (), seeds=[1])[0]
    assert n == len(policy.model.state_dict()) and all(not k.startswith("model.model.") for k in llm.pushed[:1])
    assert set(llm.pushed) == set(policy.model.state_dict())  # the HF checkpoint names
    assert after.ids == mine.ids and np.allclose(after.logps, mine.logps, atol=1e-5)
    assert not np.allclose(before.logps[:1], mine.logps[:1], atol=1e-4) or before.ids != mine.ids
    assert llm.resets == 1 and llm.sleeps >= 3 and llm.wakes >= 3  # asleep between uses, awake for each


def test_vllm_engine_scopes_the_launcher_variables_to_its_lifetime(vllm_double, hf_dir):
    from admemo.models.loading import load_policy
    from admemo.rollout.engines import make_engine
    from admemo.rollout.vllm_engine import LAUNCHER_VARS
    policy = load_policy(hf_dir)
    eng = make_engine("vllm", policy, model_dir=hf_dir)
    assert {k: os.environ[k] for k in ("RANK", "LOCAL_RANK", "WORLD_SIZE")} == {"RANK": "0", "LOCAL_RANK": "0",
                                                                               "WORLD_SIZE": "1"}
    assert int(os.environ["MASTER_PORT"]) > 0
    eng.close()
    assert not set(LAUNCHER_VARS) & set(os.environ)  # absent before: absent again
    eng.close()  # idempotent
    with make_engine("vllm", policy, model_dir=hf_dir):  # a with block: the same
        assert "MASTER_PORT" in os.environ
    assert not set(LAUNCHER_VARS) & set(os.environ)
    make_engine("vllm", policy, model_dir=hf_dir)  # never closed: collected, the variables go with it
    gc.collect()
    assert not set(LAUNCHER_VARS) & set(os.environ)
    # a launcher's own variables (torchrun) are kept as they were, the missing one is added and removed
    launched = {"RANK": "3", "LOCAL_RANK": "1", "WORLD_SIZE": "8", "MASTER_ADDR": "10.0.0.1"}
    with pytest.MonkeyPatch.context() as mp:
        for k, v in launched.items():
            mp.setenv(k, v)
        with make_engine("vllm", policy, model_dir=hf_dir):
            assert {k: os.environ[k] for k in launched} == launched and "MASTER_PORT" in os.environ
        assert {k: os.environ.get(k) for k in LAUNCHER_VARS} == {**launched, "MASTER_PORT": None}


def test_vllm_engine_restores_the_environment_when_vllm_fails_to_start(vllm_double, hf_dir, monkeypatch):
    from admemo.models.loading import load_policy
    from admemo.rollout.engines import make_engine
    from admemo.rollout.vllm_engine import LAUNCHER_VARS

    def broken(*a, **kw):
        raise RuntimeError("no GPU")
    monkeypatch.setattr(vllm_double, "LLM", broken)
    with pytest.raises(RuntimeError, match="no GPU"):
        make_engine("vllm", load_policy(hf_dir), model_dir=hf_dir)
    assert not set(LAUNCHER_VARS) & set(os.environ)


def test_hf_backend_request_seeds_are_batch_independent():
    from admemo.models.base import PromptInput
    m = tiny_qwen2vl()
    img = np.full((1, 64, 128, 3), 90, np.uint8)
    ps = [PromptInput("<|image|> Drive.", img, "k"), PromptInput("<|image|> Memory: Drive.", img, "k")]
    both = m.generate(ps, 1.0, 1.0, 5, (), seeds=[4, 9])
    alone = m.generate(ps[1:], 1.0, 1.0, 5, (), seeds=[9])
    assert both[1].ids == alone[0].ids and np.allclose(both[1].logps, alone[0].logps, atol=1e-5)


def test_nothing_of_ray_or_vllm_is_imported_unless_asked_for():
    code = ("import sys, admemo.training.rl.trainer, admemo.training.sft, admemo.eval.evaluate, admemo.data.allway, "
            "admemo.reproduce, admemo.rollout.engines; print(sorted({'ray', 'vllm'} & set(sys.modules)))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"
