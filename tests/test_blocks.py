"""Config blocks (admemo.blocks): per-config defaults, range checks, flat routing, CLI flags, old flat config files."""

import dataclasses
import json
from pathlib import Path

import pytest
import tyro

from admemo import blocks
from admemo.blocks import Endpoint, Optim, RunIO, Sampling, Schedule, build, leaf_names, leaves
from admemo.checks import ConfigValueError
from admemo.closedloop.evaluate import ClosedLoopConfig
from admemo.configfile import config_from_dict, config_to_dict, load_config
from admemo.errors import AdmemoError
from admemo.eval.evaluate import EvalConfig
from admemo.portability.bench import BenchCmd
from admemo.portability.experiment import PortabilityConfig
from admemo.portability.openai_answerer import OpenAIConfig
from admemo.portability.writer import MemoryWriteCmd
from admemo.training.learnability import LearnabilityConfig
from admemo.training.pretrain import PretrainConfig
from admemo.training.rl.trainer import RLConfig
from admemo.training.sft import SFTConfig
from admemo.vlm.client import VLMConfig

M = Path("m")
# the values each config had when it held these fields itself (written down from the code before the blocks)
OLD_DEFAULTS = [
    (SFTConfig(), dict(lr=1e-4, weight_decay=0.1, grad_clip=1.0, warmup_steps=100, min_lr_factor=0.01,
                      data=Path("data/allway"), out=Path("runs/sft"), seed=0, max_clips=None, skip_invalid=False)),
    (SFTConfig.tiny_preset(), dict(lr=2e-3, weight_decay=0.01, grad_clip=1.0, warmup_steps=20, min_lr_factor=0.01)),
    (RLConfig(init=M), dict(lr=3e-6, weight_decay=0.01, grad_clip=1.0, temperature=0.6, top_p=0.98, max_new_tokens=64,
                           data=Path("data/allway"), out=Path("runs/rl"), seed=0, max_clips=None, skip_invalid=False)),
    (RLConfig.tiny_preset(init=M), dict(lr=2e-4, max_new_tokens=48)),
    (PretrainConfig(), dict(lr=3e-3, weight_decay=0.01, grad_clip=1.0, warmup_steps=30, min_lr_factor=0.1, data=None,
                           out=Path("runs/text"), seed=0)),
    (LearnabilityConfig(), dict(lr=2e-3, weight_decay=0.01, grad_clip=1.0, warmup_steps=20, min_lr_factor=0.1,
                               temperature=0.0, top_p=1.0, max_new_tokens=128, data=Path("data/allway"), out=None, seed=0,
                               max_clips=None, skip_invalid=False)),
    (EvalConfig(model=M), dict(temperature=0.6, top_p=0.98, max_new_tokens=64, data=Path("data/allway"), out=None,
                              seed=0, max_clips=None, skip_invalid=False)),
    (ClosedLoopConfig(model=M), dict(temperature=0.6, top_p=0.98, max_new_tokens=64, data=Path("data/allway"), out=None,
                                    seed=0, max_clips=None, skip_invalid=False)),
    (PortabilityConfig(), dict(lr=2e-3, weight_decay=0.01, grad_clip=1.0, max_new_tokens=128, data=Path("data/allway"),
                              out=None, seed=0, max_clips=None, skip_invalid=False)),
    (MemoryWriteCmd(model=M, input="x", out=Path("o")), dict(temperature=0.6, top_p=0.98, max_new_tokens=64, seed=0)),
    (BenchCmd("waymoqa", Path("d"), Path("o"), answerer="hf", hf_model=M, frames_root=M),
     dict(base_url=None, api_key_env="OPENAI_API_KEY", concurrency=4, timeout_s=60.0)),
    (build(OpenAIConfig, base_url="http://x/v1", model="m"),
     dict(api_key_env="OPENAI_API_KEY", concurrency=4, timeout_s=60.0, temperature=0.0, max_retries=3, backoff_s=1.0,
          max_backoff_s=30.0)),
    (build(VLMConfig, base_url="http://x/v1", model="m"),
     dict(api_key_env="OPENAI_API_KEY", concurrency=4, timeout_s=60.0, temperature=0.0, top_p=None, seed=None,
          max_retries=3, backoff_s=1.0, max_backoff_s=30.0)),
]
# (weight decay and clip of the portability answerer's training: LearnabilityConfig's, which it used before; the
# reading check's top-p 1 and strict invalid clips: what it passed before without a field)


@pytest.mark.parametrize("cfg, old", OLD_DEFAULTS, ids=[type(c).__name__ for c, _ in OLD_DEFAULTS])
def test_defaults_are_the_configs_own_as_before(cfg, old):
    got = leaves(cfg)
    assert {k: got[k] for k in old} == old


def test_each_block_is_one_class_shared_by_the_configs():
    assert type(SFTConfig().optim) is type(RLConfig(init=M).optim) is Optim
    assert type(EvalConfig(model=M).sampling) is type(RLConfig(init=M).sampling) is Sampling
    assert type(SFTConfig().io) is type(EvalConfig(model=M).io) is RunIO
    assert type(PretrainConfig().schedule) is Schedule and leaf_names(BenchCmd)["base_url"] == "endpoint"
    a, b = SFTConfig(), SFTConfig()
    a.optim.lr = 5.0
    assert b.optim.lr == 1e-4  # each config gets its own block


@pytest.mark.parametrize("make, message", [
    (lambda: Optim(lr=0), "Optim.lr must be > 0, got 0"),
    (lambda: Optim(lr=1e-3, weight_decay=-1), "Optim.weight_decay must be >= 0, got -1"),
    (lambda: Optim(lr=float("inf")), "Optim.lr must be a finite number, got inf"),
    (lambda: Schedule(warmup_steps=-1, min_lr_factor=0.1), "Schedule.warmup_steps must be >= 0, got -1"),
    (lambda: Schedule(warmup_steps=1, min_lr_factor=2.0), r"Schedule.min_lr_factor must be in \[0, 1\], got 2.0"),
    (lambda: Sampling(top_p=0.0), r"Sampling.top_p must be in \(0, 1\], got 0.0"),
    (lambda: Sampling(temperature=-0.1), "Sampling.temperature must be >= 0, got -0.1"),
    (lambda: Sampling(max_new_tokens=0), "Sampling.max_new_tokens must be >= 1, got 0"),
    (lambda: Endpoint(timeout_s=0), "Endpoint.timeout_s must be > 0, got 0"),
    (lambda: Endpoint(concurrency=0), "Endpoint.concurrency must be >= 1, got 0"),
    (lambda: Endpoint(max_retries=-1), "Endpoint.max_retries must be >= 0, got -1"),
    (lambda: RunIO(seed=-1), r"RunIO.seed must be an integer in \[0, "),
    (lambda: RunIO(max_clips=0), "RunIO.max_clips must be >= 1, got 0"),
    (lambda: build(SFTConfig, lr=0.0), "Optim.lr must be > 0, got 0.0"),
    (lambda: build(VLMConfig, base_url="localhost:8000", model="m"), "VLMConfig.base_url must be an http"),
])
def test_range_checks_name_the_block_field(make, message):
    with pytest.raises(ConfigValueError, match=message):
        make()


def test_out_must_not_be_a_file(tmp_path):
    (tmp_path / "f").write_text("x")
    with pytest.raises(ConfigValueError, match="RunIO.out must be a directory"):
        build(EvalConfig, model=M, out=tmp_path / "f")


def test_build_and_replace_route_flat_names_into_blocks():
    c = build(SFTConfig, lr=1e-3, seed=3, epochs=1.0, warmup_steps=5)
    assert (c.optim.lr, c.optim.weight_decay, c.io.seed, c.io.out, c.epochs, c.schedule.warmup_steps) == \
        (1e-3, 0.1, 3, Path("runs/sft"), 1.0, 5)  # the other block fields keep SFTConfig's defaults
    r = blocks.replace(c, grad_clip=0.5, out=Path("x"))
    assert (r.optim.lr, r.optim.grad_clip, r.io.out, r.io.seed) == (1e-3, 0.5, Path("x"), 3)
    assert c.optim.grad_clip == 1.0  # a copy
    assert build(SFTConfig, optim=Optim(lr=7.0)).optim == Optim(lr=7.0)
    v = build(VLMConfig, base_url="http://x/v1", model="m", concurrency=2)  # a block without a default
    assert v.endpoint == Endpoint("http://x/v1", concurrency=2)


def test_unknown_and_ambiguous_names_are_refused():
    with pytest.raises(AdmemoError, match=r"\['lrr'\] are not fields of SFTConfig"):
        build(SFTConfig, lrr=1e-3)
    with pytest.raises(AdmemoError, match=r"\['temperature'\] are not fields of SFTConfig"):
        build(SFTConfig, temperature=0.5)  # SFT samples nothing
    with pytest.raises(AdmemoError, match="'lr' is given twice: on its own and inside 'optim'"):
        build(SFTConfig, optim=Optim(lr=1.0), lr=2.0)


def test_a_name_held_twice_is_refused():
    @dataclasses.dataclass
    class Twice:
        lr: float = 1.0
        optim: Optim = dataclasses.field(default_factory=lambda: Optim(lr=1.0))
    with pytest.raises(AdmemoError, match="Twice: field 'lr' is held twice"):
        leaf_names(Twice)


def test_tyro_flags_are_unprefixed():
    c = tyro.cli(SFTConfig, args=["--lr", "1e-3", "--seed", "4", "--warmup-steps", "7", "--out", "r"])
    assert (c.optim.lr, c.optim.weight_decay, c.io.seed, c.schedule.warmup_steps, c.io.out) == (1e-3, 0.1, 4, 7, Path("r"))
    e = tyro.cli(EvalConfig, args=["--model", "m", "--temperature", "0", "--top-p", "0.5", "--max-clips", "3"])
    assert (e.sampling.temperature, e.sampling.top_p, e.io.max_clips) == (0.0, 0.5, 3)
    b = tyro.cli(BenchCmd, args=["--benchmark", "waymoqa", "--data", "d", "--out", "o", "--base-url", "http://x/v1",
                                 "--model", "m", "--frames-root", "f", "--concurrency", "2"])
    assert b.endpoint == Endpoint("http://x/v1", concurrency=2)


def test_cli_names_the_flag_of_a_block_field(capsys):
    from admemo.cli.main import main
    assert main(["train", "sft", "--lr", "0"]) == 2
    assert "error: --lr must be > 0, got 0.0" in capsys.readouterr().err
    assert main(["eval", "--model", "m", "--top-p", "2"]) == 2
    assert "error: --top-p must be in (0, 1], got 2.0" in capsys.readouterr().err


def test_preset_help_lists_block_fields_by_flat_name():
    from admemo.cli.main import _preset_description
    text = _preset_description(SFTConfig, SFTConfig.presets())
    assert "lr=0.002" in text and "warmup_steps=20" in text and "optim=" not in text


def test_config_files_are_nested_and_old_flat_ones_still_read(tmp_path):
    cfg = SFTConfig.tiny_preset(seed=2, max_clips=5)
    d = json.loads(json.dumps(config_to_dict(cfg)))
    assert d["optim"]["lr"] == 2e-3 and d["io"]["seed"] == 2 and "lr" not in d
    assert config_from_dict(SFTConfig, d) == cfg
    old = {k: v for k, v in d.items() if k not in ("optim", "schedule", "io")}  # the layout before the blocks
    old.update(lr_lm=2e-3, weight_decay=0.01, grad_clip=1.0, warmup_steps=20, min_lr_factor=0.01, data="data/allway",
               out="runs/sft", seed=2, max_clips=5, skip_invalid=False)
    f = tmp_path / "sft_config.json"
    f.write_text(json.dumps({"config": old, "config_class": "admemo.training.sft:SFTConfig", "command": "train sft"}))
    assert load_config(SFTConfig, f) == cfg
    assert config_from_dict(SFTConfig, {"lr": 5e-3}) == build(SFTConfig, lr=5e-3)  # missing fields: SFT's defaults
    assert config_from_dict(SFTConfig, {"optim": {"lr": 5e-3}}).optim == Optim(lr=5e-3, weight_decay=0.1)
    with pytest.raises(AdmemoError, match="'lr' is given twice: at the top and inside 'optim'"):
        config_from_dict(SFTConfig, {"lr": 5e-3, "optim": {"lr": 1e-3}}, str(f))
    with pytest.raises(AdmemoError, match=r"unknown SFTConfig keys \['lrr'\]"):
        config_from_dict(SFTConfig, {"lrr": 5e-3})


def test_run_identity_keeps_flat_names():
    from admemo.runid import identity_fields
    d = identity_fields(SFTConfig(), ignore=("skip_invalid",))
    assert d["lr"] == 1e-4 and d["seed"] == 0 and "out" not in d and "skip_invalid" not in d and "optim" not in d


def test_reproduction_overrides_take_flat_names():
    from admemo.reproduce.overrides import RL, SFT
    assert SFT(lr=1e-3, seed=1)["lr"] == 1e-3 and RL(temperature=0.0)["temperature"] == 0.0
    with pytest.raises(AdmemoError, match=r"\['lr_lm'\] are not fields of SFTConfig"):
        SFT(lr_lm=1e-3)
