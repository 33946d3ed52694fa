"""The general-driving reproduction, reduced: data (graph + no graph + hard split) -> 5 SFT rows -> 2 Da Capo runs ->
9 evals on hard questions -> tables; then resume (every stage skipped), and `admemo eval` on general data
(every keyframe, FDE / corner with CIs, memory metrics n/a, hard questions)."""

import json

import numpy as np
import pytest

from admemo.blocks import build
from admemo.reproduce import ReproduceConfig, reproduce
from admemo.reproduce.general_report import TABLE3_KEYS
from admemo.reproduce.presets import GENERAL_PRESETS
from admemo.reproduce.rows import GENERAL_ROWS, TABLE3_ROWS

ROWS = [r.name for r in GENERAL_ROWS]

SMALL = dict(hidden_size=32, num_layers=1, num_heads=2, intermediate_size=64)
OV = dict(clips=10, shard_size=14, window=8,
          sft=dict(epochs=1.0, max_steps=1, tiny=SMALL, batch_size=8, c1=1.0),
          rl=dict(steps=1, clips_per_step=1, k=2, max_new_tokens=8, accum_rows=64, micro_batch=32),
          eval=dict(rollouts=2, clips_per_batch=4, max_new_tokens=8, bootstrap=20),
          portability=dict(max_new_tokens=4, memory_max_new_tokens=4, n_boot=20, no_memory="empty_block"),
          pretrain=dict(steps=2, batch_size=2, corpus_episodes=10, eval_questions=2, memory_writing=0.5),
          perception=dict(max_steps=1, batch_size=4), perception_check=dict(clips=1, max_new_tokens=4),
          learnability=dict(steps=1, batch_size=2, eval_clips=2, max_new_tokens=4, n_boot=20))


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    out = tmp_path_factory.mktemp("rg") / "r"
    cfg = ReproduceConfig(out=out, world="general", general_overrides=OV, workers=1)
    return out, cfg, reproduce(cfg)


def test_tables_and_results(run):
    out, _, res = run
    g = out / "general"
    tables = (g / "tables.md").read_text()
    for section in ("Table 3 analogue", "Paired differences vs no memory", "Per scene", "Easy vs hard questions",
                    "Decision-graph ablation", "minFDE", "Corner"):
        assert section in tables, section
    saved = json.loads((g / "results.json").read_text())
    assert set(saved["results"]) == set(ROWS) and set(saved["ci95"]) == set(ROWS)
    for row in (r.name for r in TABLE3_ROWS):
        assert set(TABLE3_KEYS) <= set(saved["results"][row]) and set(TABLE3_KEYS) <= set(saved["ci95"][row])
    assert set(saved["paired_vs_no_memory"]) == {"CoT mem. (SFT only) - No mem. (SFT only)",
                                                 "AD-Memo (SFT only) - No mem. (SFT only)",
                                                 "AD-Memo (SFT+ref. mem) - No mem. (SFT only)",
                                                 "AD-Memo (Ours) - No mem. (SFT+Da Capo)"}
    shares = [v["share"] for v in saved["per_scene"].values()]
    assert abs(sum(shares) - 1) < 1e-9 and sum(v["clips"] for v in saved["per_scene"].values()) == saved["test_clips"]
    assert saved["rows"]["AD-Memo (SFT only), test easy"]["question"] == "easy"
    assert saved["rows"]["AD-Memo (SFT only)"]["question"] == "hard"
    # the no-graph curation of the same scenarios, and the hard-question SFT split
    nog = json.loads((g / "data_nograph" / "manifest.json").read_text())
    assert nog["use_graph"] is False and json.loads((g / "data" / "manifest.json").read_text())["use_graph"] is True
    from admemo.schema.io import read_clips
    assert all(c.meta["use_graph"] is False for c in read_clips(g / "data_nograph" / "sft.parquet"))
    hard = list(read_clips(g / "data_hard" / "sft.parquet"))
    assert hard and all(c.meta["question_type"] == "hard" for c in hard)
    assert json.dumps(res["results"], sort_keys=True) == json.dumps(saved["results"], sort_keys=True)
    # portability: AD-Memo trained on the same curation's unmerged memory, both models' own memory
    unm = {c.clip_id: c for c in read_clips(g / "data_unmerged" / "sft.parquet")}
    for c in read_clips(g / "data" / "sft.parquet"):
        assert [k.memory for k in unm[c.clip_id].keyframes] == c.meta["memory_unmerged"]
    assert "## Portability" in tables and "| text | AD-Memo trained unmerged (own) |" in tables
    port = saved["portability"]
    assert port["sources"] == ["AD-Memo (own)", "AD-Memo trained unmerged (own)", "reference", "reference, unmerged"]
    assert port["question"] == "hard" and port["text_training"] is None and set(port["rows"]) == {"rule", "text"}
    # the capability checks: each a table with a plain verdict
    for section in ("## Capability checks", "### Perception", "### Reading", "### Writing", "### Driving without memory",
                    "constant velocity", "IDM along the lane", "Verdict:"):
        assert section in tables, section
    checks = saved["capability_checks"]
    assert set(checks) == {"perception", "reading", "writing", "driving"}
    assert checks["reading"]["question"] == "hard" and checks["perception"]["clips"] == 1
    fams = {c.meta["family"] for c in read_clips(g / "data" / "test.parquet")}
    assert set(checks["driving"]["groups"]) == {"all"} | fams and set(checks["writing"]["AD-Memo (SFT only)"]) == {"all"} | fams
    assert "AD-Memo, train hard -> test easy" in tables
    # every SFT row starts from the perception warm-up, which starts from the text pretraining
    cfgs = {t: json.loads((g / t / "sft_config.json").read_text())["config"] for t in ("sft_none", "sft_ours", "perception")}
    assert cfgs["sft_none"]["init"].endswith("perception/model") and cfgs["perception"]["init"].endswith("text/model")


def test_resume_skips_finished_stages(run):
    out, cfg, res = run
    stamps = {p.name: p.stat().st_mtime_ns for p in (out / "general" / "stages").glob("*.done")}
    assert {"data", "data_nograph", "data_hard", "data_unmerged", "sft_ours_nograph", "rl_none_dacapo",
            "eval_sft_ours_hard_ours", "sft_ours_unmerged", "portability", "text", "perception",
            "learnability", "check_perception"} <= {n[:-5] for n in stamps}
    again = reproduce(cfg)
    assert {p.name: p.stat().st_mtime_ns for p in (out / "general" / "stages").glob("*.done")} == stamps
    assert json.dumps(again["per_scene"], sort_keys=True) == json.dumps(res["per_scene"], sort_keys=True)


def test_eval_on_general_data(run, tmp_path):
    """`admemo eval` on a general dataset: every keyframe, Table 3 columns with CIs, memory metrics n/a."""
    from admemo.eval.evaluate import EvalConfig, evaluate
    from admemo.schema.io import read_clips
    out, _, _ = run
    data = out / "general" / "data"
    r = evaluate(build(EvalConfig, model=out / "general" / "sft_ours" / "model", data=data, out=tmp_path / "e", rollouts=2,
                            max_new_tokens=8, bootstrap=20, question="hard"))
    clips = list(read_clips(data / "test.parquet"))
    assert r["world"] == "general" and r["keyframe_rule"] == "all"
    assert r["keyframes_evaluated"] == sum(len(c.keyframes) for c in clips)
    for k in ("min_fde", "avg_fde", "ml_fde", "corner", "min_ade"):
        assert k in r["metrics"] and k in r["ci95"]
    assert "n/a for this world" in r["memory_metrics"] and "memory_fidelity" not in r["metrics"]
    assert "n/a for this world" in (tmp_path / "e" / "metrics.md").read_text()
    d = np.load(tmp_path / "e" / "predictions.npz")
    assert d["mcq_correct"].shape[1] == 6  # six options per question
    n_hard = sum(any(k in c.meta["questions"] for k in ("past_anchor", "multi_hop")) for c in clips)
    assert len(d["mcq_chosen"]) == n_hard and r["questions_missing"] == len(clips) - n_hard


def test_presets_budget_fields():
    for name in ("quick", "standard", "full"):
        p = GENERAL_PRESETS[name]
        assert p.sft["c1"] == 1.0 and p.eval["max_new_tokens"] >= 96  # general responses are long (see docstring)


def test_unknown_general_override_is_refused(tmp_path):
    from admemo.errors import AdmemoError
    with pytest.raises(AdmemoError, match="general-overrides"):
        ReproduceConfig(out=tmp_path, world="general", general_overrides={"clipz": 3})
