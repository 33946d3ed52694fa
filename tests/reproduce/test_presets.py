"""The presets: typed override objects, the tiny rule, the --help text."""

import dataclasses

import pytest

from admemo.errors import AdmemoError
from admemo.models.tiny.configuration_tiny import TINY_MODEL
from admemo.reproduce.overrides import RL, SFT, Eval, PerceptionCheck
from admemo.reproduce.presets import GENERAL_PRESETS, PRESETS, describe, unknown_fields


def test_every_preset_holds_typed_overrides():
    for p in (*PRESETS.values(), *GENERAL_PRESETS.values()):
        assert type(p.sft) is SFT and type(p.rl) is RL and type(p.eval) is Eval
    assert type(GENERAL_PRESETS["quick"].perception_check) is PerceptionCheck
    assert PRESETS["quick"].sft["tiny"] == TINY_MODEL and GENERAL_PRESETS["standard"].sft["tiny"] == TINY_MODEL


def test_plain_dicts_become_typed_and_bad_names_are_refused():
    p = dataclasses.replace(PRESETS["quick"], sft={"epochs": 1.0}, modes=["none", "ours"])
    assert type(p.sft) is SFT and p.modes == ("none", "ours")
    with pytest.raises(AdmemoError, match="not fields of EvalConfig"):
        dataclasses.replace(PRESETS["quick"], eval={"rollout": 2})


def test_tiny_configs():
    assert PRESETS["quick"].tiny_configs and PRESETS["standard"].tiny_configs and PRESETS["seeds"].tiny_configs
    assert not PRESETS["full"].tiny_configs and not GENERAL_PRESETS["full"].tiny_configs
    assert dataclasses.replace(PRESETS["full"], sft={"tiny": TINY_MODEL}).tiny_configs  # a tiny model: its presets
    assert dataclasses.replace(PRESETS["quick"], sft={"epochs": 1.0}).tiny_configs


def test_describe_and_unknown_fields():
    text = describe(PRESETS["quick"])
    assert text.startswith("clips=100, sft={'epochs': 5.0, 'tiny': {") and "modes=('none', 'ours')" in text
    assert "perception_check={'clips': 30, 'max_new_tokens': 64}" in describe(GENERAL_PRESETS["quick"])
    assert unknown_fields(type(PRESETS["quick"]), {"clips": 1, "clipz": 2}) == ["clipz"]
