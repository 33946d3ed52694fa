"""A reduced `admemo reproduce` end to end (data -> SFT -> RL -> eval -> tables), then resume and `eval`."""

import dataclasses
import json

import pytest

from admemo.eval.evaluate import EvalConfig, evaluate
from admemo.eval.reproduce import ReproduceConfig, reproduce

SMALL = dict(hidden_size=32, num_layers=2, num_heads=2, intermediate_size=64)


@pytest.mark.slow
def test_reduced_reproduce(tmp_path):
    ov = dict(clips=10, window=8, horizons=(2,), horizon_clips=1,
              sft=dict(epochs=1.0, max_steps=3, tiny=SMALL, batch_size=8),
              rl=dict(steps=1, clips_per_step=2, k=2, max_new_tokens=10, accum_rows=64, micro_batch=32),
              eval=dict(rollouts=2, clips_per_batch=4, max_new_tokens=10, bootstrap=20),
              pretrain=dict(steps=3, batch_size=2, corpus_episodes=20, eval_questions=4, warmup_steps=1),
              perception=dict(epochs=1.0, max_steps=2, batch_size=8),
              learnability=dict(steps=2, batch_size=2, eval_clips=2, max_new_tokens=8, n_boot=20),
              closed_loop=dict(max_clips=1, bootstrap=10, max_new_tokens=10),
              portability=dict(train_steps=2, max_clips=2, n_boot=20, max_new_tokens=8), memory_use=True,
              modes=("none", "cot", "ours"))  # quick's rows and the CoT ones
    out = tmp_path / "r"
    res = reproduce(ReproduceConfig(out=out, overrides=ov, workers=1, rl_seeds=(1,), vqa_lams=(1.0, 0.5), sft_seeds=(0, 2)))
    for f in ("tables.md", "results.json", "rl_curves.png", "memory_horizon.png", "qualitative.png"):
        assert (out / f).exists(), f
    assert len(res) == 8  # 5 SFT rows, 3 RL rows; the quick preset leaves the Table 2 ablations out
    tables = (out / "tables.md").read_text()
    assert "AD-Memo (Ours)" in tables and "GRPO (traj-level reward)" not in tables and "Decode" in tables
    assert "Not run in this preset" in tables and not (out / "rl_ours_capo").exists()
    for section in ("VQA learnability check", "Text-only pretraining", "Perception warm-up", "Closed loop", "Portability",
                    "Claims: paired differences", "Memory itself", "RL over seeds", "Table 1b", "Memory-use check", "lambda_VQA ablation", "Stops by the ego's phase",
                    "SFT over seeds"):
        assert section in tables, section
    assert (out / "sft_ours" / "model" / "admemo_model.json").exists() and (out / "text" / "model").exists()
    seeds = tables[tables.index("## RL over seeds"):]
    assert (out / "eval" / "rl_ours_dacapo_s1" / "predictions.npz").exists() and not (out / "rl_ours_grpo_traj_s1").exists()
    assert "| AD-Memo (Ours) | 0 |" in seeds and "| AD-Memo (Ours) | 1 |" in seeds and "AD-Memo (Ours) − AD-Memo (SFT only)" in seeds
    assert (out / "eval" / "sft_ours_reference_other" / "predictions_waiting.npz").exists()
    sft_seeds = tables[tables.index("## SFT over seeds"):]
    assert "| AD-Memo (SFT only) | 2 |" in sft_seeds and "| No mem. (SFT only) | 0 |" in sft_seeds
    assert "AD-Memo (SFT only) − No mem. (SFT only)" in sft_seeds and not (out / "sft_ours_seed0").exists()
    assert json.loads((out / "sft_none_seed2" / "sft_config.json").read_text())["config"]["seed"] == 2
    lam = tables[tables.index("## lambda_VQA ablation"):]
    assert "| lambda_VQA = 1 |" in lam and "lambda_VQA = 1 − lambda_VQA = 0.5 (AD-Memo (Ours))" in lam
    assert json.loads((out / "rl_ours_dacapo_lam1" / "rl_config.json").read_text())["config"]["lam"] == 1.0
    assert not (out / "rl_ours_dacapo_lam0p5").exists()  # the default is the table's own row
    results_json = json.loads((out / "results.json").read_text())
    assert results_json["waiting_keyframes"]["keyframes"] > 0
    assert results_json["environment"]["packages"]["admemo"] and results_json["environment"]["python"]
    check = json.loads((out / "perception" / "perception_check.json").read_text())
    assert check["clips"] == 2 and 0 <= check["state_acc"] <= 1 and "frames_gain" in check
    history = json.loads((out / "sft_ours" / "model" / "admemo_model.json").read_text())["train_history"]
    assert [h["stage"] for h in history] == ["text", "perception", "sft"]  # every SFT row starts from the warm-up
    # resume: every stage is skipped and the results are the same
    again = reproduce(ReproduceConfig(out=out, overrides=ov, workers=1, rl_seeds=(1,), vqa_lams=(1.0, 0.5), sft_seeds=(0, 2)))
    assert json.dumps(again, sort_keys=True) == json.dumps(res, sort_keys=True)
    # the Table 2 ablations added to the finished run: only the new RL runs train, the rest is kept
    done = {n: (out / "stages" / f"{n}.done").read_text() for n in ("sft_ours", "rl_ours_dacapo", "eval_rl_ours_dacapo_s1")}
    more = reproduce(ReproduceConfig(out=out, overrides=ov, workers=1, rl_seeds=(1,), vqa_lams=(1.0, 0.5), sft_seeds=(0, 2),
                                     rl_ablations=True))
    assert {n: (out / "stages" / f"{n}.done").read_text() for n in done} == done
    assert len(more) == 11 and all(json.dumps(more[k], sort_keys=True) == json.dumps(res[k], sort_keys=True) for k in res)
    tables = (out / "tables.md").read_text()
    assert "GRPO (traj-level reward)" in tables and "Not run in this preset" not in tables
    assert (out / "eval" / "rl_ours_grpo_traj_s1" / "predictions.npz").exists()
    assert "| GRPO (traj-level reward) | 1 |" in tables[tables.index("## RL over seeds"):]
    # RL continued to 2 steps: every RL run resumes from its 1-step checkpoint, the stages after RL run again
    from admemo.errors import AdmemoError
    from admemo.training.common import checkpoint_step, find_checkpoint
    kw = dict(overrides=ov, workers=1, rl_seeds=(1,), vqa_lams=(1.0, 0.5), sft_seeds=(0, 2), rl_ablations=True)
    kept = {n: (out / "stages" / f"{n}.done").read_text() for n in ("sft_ours", "eval_sft_ours_reference", "learnability")}
    redone = {n: (out / "stages" / f"{n}.done").read_text() for n in ("eval_rl_ours_dacapo", "closed_loop", "portability")}
    longer = reproduce(ReproduceConfig(out=out, rl_steps=2, **kw))
    assert {n: (out / "stages" / f"{n}.done").read_text() for n in kept} == kept
    assert all((out / "stages" / f"{n}.done").read_text() != v for n, v in redone.items())
    for run in ("rl_none_dacapo", "rl_ours_dacapo", "rl_ours_dacapo_s1", "rl_ours_grpo_traj", "rl_ours_dacapo_lam1"):
        assert checkpoint_step(find_checkpoint(out / run)) == 2, run
    assert [int(r.split(",")[0]) for r in (out / "rl_ours_dacapo" / "metrics.csv").read_text().splitlines()[1:]] == [1, 2]
    assert longer["AD-Memo (SFT only)"] == more["AD-Memo (SFT only)"]
    assert "RL rows: 2 steps" in (out / "tables.md").read_text()
    with pytest.raises(AdmemoError, match="has 2 RL steps, more than the 1 asked for"):
        reproduce(ReproduceConfig(out=out, rl_steps=1, **kw))
    # `admemo eval` on a checkpoint of the run reproduces its numbers
    first = json.loads((out / "eval" / "rl_ours_dacapo" / "metrics.json").read_text())["metrics"]
    r = evaluate(EvalConfig(model=out / "rl_ours_dacapo" / "model", data=out / "data", out=tmp_path / "e", horizon=8,
                            rollouts=2, clips_per_batch=4, max_new_tokens=10, bootstrap=20, name="rl_ours_dacapo"))
    assert json.dumps(r["metrics"], sort_keys=True) == json.dumps(first, sort_keys=True)


def test_response_order_reaches_every_sft_row_and_nothing_else(tmp_path):
    from admemo.eval.reproduce import PRESETS, preset_of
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
    import admemo.eval.reproduce as R
    (tmp_path / "stages").mkdir(parents=True)
    for n in ("data", "text", "perception"):
        (tmp_path / "stages" / f"{n}.done").write_text('{"seconds": 0}')
    got = {}

    class Captured(Exception):
        pass

    def capture(out, stages, workers):
        got.update(stages)
        raise Captured()
    monkeypatch.setattr(R, "run_stages", capture)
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
    from admemo.eval.reproduce import preset_of
    with pytest.raises(AdmemoError, match="need 'none' and 'ours'"):
        preset_of(ReproduceConfig(out=tmp_path, preset="quick", overrides={"modes": ("none", "cot")}))
    with pytest.raises(AdmemoError, match="each once"):
        preset_of(ReproduceConfig(out=tmp_path, preset="quick", overrides={"modes": ("none", "ours", "ours")}))


def test_rl_ablations_option_overrides_the_preset(tmp_path):
    from admemo.eval.reproduce import PRESETS, ReproduceConfig, preset_of
    assert not PRESETS["standard"].rl_ablations and not PRESETS["quick"].rl_ablations and PRESETS["full"].rl_ablations
    assert preset_of(ReproduceConfig(out=tmp_path, preset="standard", rl_ablations=True)).rl_ablations
    assert not preset_of(ReproduceConfig(out=tmp_path, preset="full", rl_ablations=False)).rl_ablations
    kept = preset_of(ReproduceConfig(out=tmp_path, preset="standard", rl_ablations=True))
    assert dataclasses.replace(kept, rl_ablations=False) == PRESETS["standard"]
