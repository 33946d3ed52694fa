"""``ReproduceConfig``: the worlds it runs, the checks of its options, configs saved before the package moved."""

import json

import pytest

from admemo.configfile import load_config, save_config
from admemo.errors import AdmemoError
from admemo.reproduce import ReproduceConfig
from admemo.reproduce.command import WORLDS, allway_run, general_preset_of, general_run


def test_a_config_saved_under_the_former_class_name_loads(tmp_path):
    f = save_config(tmp_path / "reproduce_config.json", ReproduceConfig(out=tmp_path, preset="standard"),
                    command="reproduce")
    d = json.loads(f.read_text())
    assert d["config_class"] == "admemo.reproduce.command:ReproduceConfig"
    d["config_class"] = "admemo.eval.reproduce:ReproduceConfig"  # OUT/reproduce_config.json of an older run
    f.write_text(json.dumps(d))
    assert load_config(ReproduceConfig, f).preset == "standard"
    d["config_class"] = "admemo.eval.evaluate:EvalConfig"
    f.write_text(json.dumps(d))
    with pytest.raises(AdmemoError, match="this command takes admemo.reproduce.command:ReproduceConfig"):
        load_config(ReproduceConfig, f)


def test_each_world_is_a_run_of_the_same_config(tmp_path):
    cfg = ReproduceConfig(out=tmp_path, preset="quick", world="both", seed=3, sft_seeds=(5,), rl_seeds=(7,),
                          general_overrides={"clips": 12, "perception_check": {"clips": 2, "max_new_tokens": 8}})
    assert set(WORLDS) == {"allway", "general"}
    a = allway_run(cfg)
    assert a.out == tmp_path and a.seed == 3 and a.plan.sft == (3, 5) and a.plan.rl == (3, 7) and a.split == "test"
    g = general_run(cfg)
    assert g.out == tmp_path / "general" and g.p.clips == 12 and g.p.perception_check.clips == 2
    assert general_preset_of(cfg).sft == g.p.sft


def test_unknown_overrides_are_refused(tmp_path):
    with pytest.raises(AdmemoError, match="--overrides: unknown preset fields"):
        ReproduceConfig(out=tmp_path, overrides={"clipz": 3})
    with pytest.raises(AdmemoError, match="not fields of SFTConfig"):
        allway_run(ReproduceConfig(out=tmp_path, overrides={"sft": {"epochz": 1.0}}))
