"""Stage estimates by what a stage does (the scheduler's order only)."""

from pathlib import Path

from admemo.reproduce import estimates
from admemo.reproduce.allway import stage_graph
from admemo.reproduce.command import allway_run
from admemo.reproduce import ReproduceConfig


def test_estimates_by_kind():
    assert estimates.sft("ours") > estimates.sft("cot") > estimates.sft("none")
    assert estimates.sft("none", "steps") == 620.0 and estimates.sft("ours", "c1_0") == 470.0
    assert estimates.rl("none") < estimates.rl("ours")
    assert estimates.evaluation("none", "sft") < estimates.evaluation("none", "rl") < estimates.evaluation("ours", "sft")


def test_every_stage_of_a_preset_has_its_estimate(tmp_path: Path):
    g = stage_graph(allway_run(ReproduceConfig(out=tmp_path, preset="standard", vqa_lams=(1.0,))))
    secs = {n: s.seconds for n, s in g.items()}
    assert secs["sft_ours"] == 917.0 and secs["sft_none_steps"] == 620.0 and secs["rl_none_steps_dacapo"] == 136.0
    assert secs["eval_horizon_ours_T2"] == 30.0 and secs["eval_sft_none_none"] == 37.0
    assert secs["eval_rl_none_dacapo"] == 40.0 and secs["rl_ours_dacapo_lam1"] == 400.0
    assert secs["learnability"] == 350.0 and secs["closed_loop"] == 75.0 and secs["portability"] == 86.0
