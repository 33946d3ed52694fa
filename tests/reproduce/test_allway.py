"""A reduced `admemo reproduce` end to end (data -> SFT -> RL -> eval -> tables), then resume and `eval`."""

import dataclasses
import json

import numpy as np
import pytest

from admemo.blocks import build
from admemo.eval.evaluate import EvalConfig, evaluate
from admemo.reproduce import ReproduceConfig, reproduce

SMALL = dict(hidden_size=32, num_layers=2, num_heads=2, intermediate_size=64)


@pytest.mark.slow
def test_reduced_reproduce(tmp_path):
    ov = dict(clips=10, window=8, horizons=(2,), horizon_clips=1,
              sft=dict(epochs=1.0, max_steps=3, tiny=SMALL, batch_size=8, c1=1.0),
              rl=dict(steps=1, clips_per_step=2, k=2, max_new_tokens=10, accum_rows=64, micro_batch=32),
              eval=dict(rollouts=2, clips_per_batch=4, max_new_tokens=10, bootstrap=20),
              pretrain=dict(steps=3, batch_size=2, corpus_episodes=20, eval_questions=4, warmup_steps=1),
              perception=dict(epochs=1.0, max_steps=2, batch_size=8),
              learnability=dict(steps=2, batch_size=2, eval_clips=2, max_new_tokens=8, n_boot=20),
              closed_loop=dict(max_clips=1, bootstrap=10, max_new_tokens=10),
              portability=dict(train_steps=2, max_clips=2, n_boot=20, max_new_tokens=8), memory_use=True,
              modes=("none", "ours"), compute_matched=True, test_seed=77)
    out = tmp_path / "r"
    kw = dict(out=out, overrides=ov, workers=1, vqa_lams=(1.0, 0.5), sft_seeds=(0, 2))  # RL seeds: the stage-graph test
    res = reproduce(ReproduceConfig(**kw))
    for f in ("tables.md", "results.json", "rl_curves.png", "memory_horizon.png", "qualitative.png"):
        assert (out / f).exists(), f
    assert len(res) == 8  # 3 SFT rows, 2 RL rows, the three compute-matched rows; no Table 2 ablations
    assert json.loads((out / "data" / "manifest.json").read_text())["test_seed"] == 77
    tables = (out / "tables.md").read_text()
    assert "AD-Memo (Ours)" in tables and "GRPO (traj-level reward)" not in tables and "Decode" in tables
    assert "Not run in this preset" in tables and not (out / "rl_ours_capo").exists() and "**test world**" in tables
    for section in ("VQA learnability check", "Text-only pretraining", "Perception warm-up", "Closed loop", "Portability",
                    "Claims: paired differences", "Memory itself", "Rows over seeds", "Table 1b", "Memory-use check",
                    "lambda_VQA ablation", "Stops by the ego's phase", "Compute-matched rows", "frames-only baselines",
                    "### Memory (C1, C3", "### Driving (C2", "Holm-corrected CI"):
        assert section in tables, section
    # the compute-matched rows: No mem. for AD-Memo's steps (c1 = 1 adds memory-writing samples), AD-Memo at c1 = 0
    from admemo.training.common import checkpoint_step, find_checkpoint
    steps = {d: checkpoint_step(find_checkpoint(out / d)) for d in ("sft_none", "sft_ours", "sft_none_steps", "sft_ours_c1_0")}
    assert steps["sft_none_steps"] == steps["sft_ours"] and steps["sft_ours_c1_0"] == steps["sft_none"] == 3
    assert json.loads((out / "sft_ours_c1_0" / "sft_config.json").read_text())["config"]["c1"] == 0.0
    assert "| AD-Memo (SFT only) − No mem. (SFT only, steps matched) | avg_ade |" in tables
    assert (out / "eval" / "rl_none_steps_dacapo" / "predictions.npz").exists()
    # seeds: SFT seeds 0 and 2, each with its Da Capo run of the main rows; the seed-level test in the claims
    for run in ("rl_ours_dacapo_sft2_s0", "rl_none_dacapo_sft2_s0"):
        assert (out / "eval" / run / "predictions.npz").exists(), run
    assert json.loads((out / "rl_ours_dacapo_sft2_s0" / "rl_config.json").read_text())["config"]["io"]["seed"] == 0
    assert json.loads((out / "sft_none_seed2" / "sft_config.json").read_text())["config"]["io"]["seed"] == 2
    assert (out / "eval" / "sft_ours_seed2_reference" / "predictions.npz").exists() and not (out / "sft_ours_seed0").exists()
    seeds = tables[tables.index("## Rows over seeds"):]
    assert "| AD-Memo (Ours) | SFT 2, RL 0 |" in seeds and "| No mem. (SFT only) | SFT 2 |" in seeds
    driving = tables[tables.index("### Driving (C2"):].splitlines()
    c1 = next(l for l in driving if l.startswith("| AD-Memo (Ours) − No mem. (SFT+Da Capo) | avg_ade |"))
    assert "seeds (2 SFT x 1 RL vs 2 SFT x 1 RL) and 2 clips" in c1
    # the question that needs memory, and the frames-only baselines
    m = json.loads((out / "eval" / "sft_none_none" / "metrics.json").read_text())
    assert "mcq_acc_blank" in m["metrics"] and set(m["questions_by_variant"]) == {"end", "wait", "blank", "wait_blank"}
    with np.load(out / "eval" / "sft_ours_ours" / "predictions.npz") as z:
        assert "mcq_chosen_wait" in z and "mcq_chosen_blank" not in z
    lam = tables[tables.index("## lambda_VQA ablation"):]
    assert "| lambda_VQA = 1 |" in lam and "lambda_VQA = 1 − lambda_VQA = 0.5 (AD-Memo (Ours))" in lam
    assert json.loads((out / "rl_ours_dacapo_lam1" / "rl_config.json").read_text())["config"]["lam"] == 1.0
    assert not (out / "rl_ours_dacapo_lam0p5").exists()  # the default is the table's own row
    results_json = json.loads((out / "results.json").read_text())
    assert results_json["waiting_keyframes"]["keyframes"] > 0 and results_json["eval_split"] == "test"
    mem = next(v for k, v in results_json["claims"].items() if k.startswith("Memory (C1"))
    assert {"a", "b", "metric", "ci_holm", "p_holm", "significant"} <= set(mem[0]) and results_json["claims"]["questions"]["clips"] == 2
    assert results_json["environment"]["packages"]["admemo"] and results_json["environment"]["python"]
    check = json.loads((out / "perception" / "perception_check.json").read_text())
    assert check["clips"] == 2 and 0 <= check["state_acc"] <= 1 and "frames_gain" in check
    history = json.loads((out / "sft_ours" / "model" / "admemo_model.json").read_text())["train_history"]
    assert [h["stage"] for h in history] == ["text", "perception", "sft"]  # every SFT row starts from the warm-up
    # resume: every stage is skipped and the results are the same
    again = reproduce(ReproduceConfig(**kw))
    assert json.dumps(again, sort_keys=True) == json.dumps(res, sort_keys=True)
    from admemo.errors import AdmemoError
    with pytest.raises(AdmemoError, match="evaluates the 'test' split"):
        reproduce(ReproduceConfig(**kw, eval_split="val"))
    # the Table 2 ablations added to the finished run, with RL continued to 2 steps: the RL runs resume from their
    # 1-step checkpoints, the new ones train 2 steps, the stages after RL run again, SFT and its evals are kept
    kept = {n: (out / "stages" / f"{n}.done").read_text() for n in ("sft_ours", "eval_sft_ours_reference", "learnability")}
    redone = {n: (out / "stages" / f"{n}.done").read_text() for n in ("eval_rl_ours_dacapo", "closed_loop", "portability")}
    more = reproduce(ReproduceConfig(**kw, rl_ablations=True, rl_steps=2))
    assert {n: (out / "stages" / f"{n}.done").read_text() for n in kept} == kept
    assert all((out / "stages" / f"{n}.done").read_text() != v for n, v in redone.items())
    assert len(more) == 11 and more["AD-Memo (SFT only)"] == res["AD-Memo (SFT only)"]
    for run in ("rl_none_dacapo", "rl_ours_dacapo", "rl_ours_grpo_traj", "rl_ours_capo", "rl_ours_dacapo_lam1",
                "rl_none_dacapo_sft2_s0", "rl_none_steps_dacapo"):
        assert checkpoint_step(find_checkpoint(out / run)) == 2, run
    assert [int(r.split(",")[0]) for r in (out / "rl_ours_dacapo" / "metrics.csv").read_text().splitlines()[1:]] == [1, 2]
    tables = (out / "tables.md").read_text()
    assert "GRPO (traj-level reward)" in tables and "Not run in this preset" not in tables and "RL rows: 2 steps" in tables
    assert "| Da Capo (Ours) − GRPO (traj-level reward) | stop_sr | " in tables[tables.index("### Da Capo (Table 2"):]
    with pytest.raises(AdmemoError, match="has 2 RL steps, more than the 1 asked for"):
        reproduce(ReproduceConfig(**kw, rl_ablations=True, rl_steps=1))
    # `admemo eval` on a checkpoint of the run reproduces its numbers
    first = json.loads((out / "eval" / "rl_ours_dacapo" / "metrics.json").read_text())["metrics"]
    r = evaluate(build(EvalConfig, model=out / "rl_ours_dacapo" / "model", data=out / "data", out=tmp_path / "e", horizon=8,
                            rollouts=2, clips_per_batch=4, max_new_tokens=10, bootstrap=20, name="rl_ours_dacapo"))
    assert json.dumps(r["metrics"], sort_keys=True) == json.dumps(first, sort_keys=True)


def test_response_order_reaches_every_sft_row_and_nothing_else(tmp_path):
    from admemo.reproduce.command import preset_of
    from admemo.reproduce.presets import PRESETS
    p = preset_of(ReproduceConfig(out=tmp_path, preset="quick", response_order="cot-traj-mem"))
    assert p.sft == {**PRESETS["quick"].sft, "response_order": "cot-traj-mem"} and p.rl == PRESETS["quick"].rl
    assert preset_of(ReproduceConfig(out=tmp_path, preset="quick")) == PRESETS["quick"]  # quick: the paper's order
    assert "response_order" not in PRESETS["quick"].sft
    # standard: the entry after the trajectory (docs/design.md 8g); the option sets the paper's order back
    assert PRESETS["standard"].sft["response_order"] == "cot-traj-mem"
    back = preset_of(ReproduceConfig(out=tmp_path, preset="standard", response_order="cot-mem-traj"))
    assert back.sft == {**PRESETS["standard"].sft, "response_order": "cot-mem-traj"}


def _stage_graph(tmp_path, monkeypatch, **cfg):
    """The stage graph a reproduction would run (the stages before it are marked done, nothing trains)."""
    import admemo.reproduce.allway as A
    import admemo.reproduce.command as R
    (tmp_path / "stages").mkdir(parents=True)
    for n in ("data", "text", "perception"):
        (tmp_path / "stages" / f"{n}.done").write_text('{"seconds": 0}')
    got = {}

    class Captured(Exception):
        pass

    def capture(out, stages, workers, **kw):
        got.update(stages)
        raise Captured()
    monkeypatch.setattr(A, "run_stages", capture)
    with pytest.raises(Captured):
        R.reproduce(R.ReproduceConfig(out=tmp_path, **cfg))
    return got


def test_quick_leaves_the_cot_rows_out_and_standard_runs_them(tmp_path, monkeypatch):
    quick = _stage_graph(tmp_path / "q", monkeypatch, preset="quick")
    assert not [n for n in quick if "cot" in n]
    assert {"sft_none", "sft_ours", "eval_sft_ours_reference", "eval_sft_none_none", "rl_ours_dacapo",
            "rl_none_dacapo", "eval_horizon_ours_T20", "learnability", "closed_loop"} <= set(quick)
    assert quick["closed_loop"][0] == ["rl_none_dacapo", "rl_ours_dacapo"]
    standard = _stage_graph(tmp_path / "s", monkeypatch, preset="standard")
    assert {"sft_cot", "eval_sft_cot_cot", "eval_sft_cot_reference", "rl_cot_dacapo", "eval_horizon_cot_T30"} <= set(standard)
    assert standard["closed_loop"][0] == ["rl_none_dacapo", "rl_cot_dacapo", "rl_ours_dacapo"]


def test_modes_need_no_memory_and_ad_memo(tmp_path):
    from admemo.errors import AdmemoError
    from admemo.reproduce.command import preset_of
    with pytest.raises(AdmemoError, match="need 'none' and 'ours'"):
        preset_of(ReproduceConfig(out=tmp_path, preset="quick", overrides={"modes": ("none", "cot")}))
    with pytest.raises(AdmemoError, match="each once"):
        preset_of(ReproduceConfig(out=tmp_path, preset="quick", overrides={"modes": ("none", "ours", "ours")}))


def test_rl_ablations_option_overrides_the_preset(tmp_path):
    from admemo.reproduce.command import ReproduceConfig, preset_of
    from admemo.reproduce.presets import PRESETS
    assert not PRESETS["standard"].rl_ablations and not PRESETS["quick"].rl_ablations and PRESETS["full"].rl_ablations
    assert preset_of(ReproduceConfig(out=tmp_path, preset="standard", rl_ablations=True)).rl_ablations
    assert not preset_of(ReproduceConfig(out=tmp_path, preset="full", rl_ablations=False)).rl_ablations
    kept = preset_of(ReproduceConfig(out=tmp_path, preset="standard", rl_ablations=True))
    assert dataclasses.replace(kept, rl_ablations=False) == PRESETS["standard"]


def test_standard_adds_the_compute_matched_rows_and_seeds_trains_3_sft_x_5_rl_seeds(tmp_path, monkeypatch):
    standard = _stage_graph(tmp_path / "s", monkeypatch, preset="standard")
    assert standard["sft_none_steps"][0] == ["sft_none", "sft_ours"] and standard["rl_none_steps_dacapo"][0] == ["sft_none_steps"]
    assert {"sft_ours_c1_0", "eval_sft_ours_c1_0", "eval_sft_none_steps", "eval_rl_none_steps_dacapo"} <= set(standard)
    quick = _stage_graph(tmp_path / "q", monkeypatch, preset="quick")  # c1 = 0: AD-Memo has No mem.'s steps already
    assert not [n for n in quick if "steps" in n or "c1_0" in n]
    seeds = _stage_graph(tmp_path / "x", monkeypatch, preset="seeds")
    for mode in ("none", "ours"):
        runs = [n for n in seeds if n.startswith(f"rl_{mode}_dacapo") and "lam" not in n]
        assert len(runs) == 15 and f"rl_{mode}_dacapo_sft2_s4" in runs and seeds[f"rl_{mode}_dacapo_sft2_s4"][0] == [f"sft_{mode}_seed2"]
    assert {"sft_ours_seed1", "sft_none_seed2", "eval_sft_ours_seed2_reference"} <= set(seeds)
    abl = _stage_graph(tmp_path / "a", monkeypatch, preset="seeds", rl_ablations=True)
    assert {f"rl_ours_{v}_s4" for v in ("capo", "capo_const", "grpo_traj")} <= set(abl) and "rl_ours_capo_sft1_s0" not in abl
    with pytest.raises(Exception, match="--world allway"):
        ReproduceConfig(out=tmp_path, preset="seeds", world="both")
