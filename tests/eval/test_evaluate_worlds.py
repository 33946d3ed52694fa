"""`admemo eval` in both worlds: which keyframes, FDE / corner with CIs, memory metrics, question selection."""


import numpy as np
import pytest

from admemo import blocks
from admemo.blocks import build
from admemo.atomic import strict_json
from admemo.errors import AdmemoError
from admemo.eval.evaluate import (WAITING_METRICS, EvalConfig, before_stop_mask, evaluate, select_questions,
                                  waiting_mask, world_of)
from admemo.metrics.predictions import load_predictions, metrics_from_predictions
from admemo.schema.io import read_clips, write_clips


@pytest.fixture(scope="module")
def general_clips(tmp_path_factory):
    """Three curated general-driving clips (simulate, render, decision-graph curation with the rule annotator)."""
    from admemo.curation.graph import CurationSkip, curate_clip, make_annotator
    from admemo.data.general import GeneralBuildConfig, make_clip
    from admemo.sim.general.world import SceneSkip
    cfg = GeneralBuildConfig(out=tmp_path_factory.mktemp("gen"), curate=False)
    ann, out, i = make_annotator("rule"), [], 0
    while len(out) < 3:
        try:
            out.append(curate_clip(make_clip(0, i, cfg), ann))
        except (SceneSkip, CurationSkip):
            pass
        i += 1
    return out


def test_world_of(general_clips, tiny_data):
    assert all(world_of(c) == "general" for c in general_clips)
    assert all(world_of(c) == "allway" for c in read_clips(tiny_data / "test.parquet"))


def test_select_questions_keeps_clips_without_one(general_clips):
    hard, missing = select_questions(general_clips, "hard")
    assert len(hard) == len(general_clips)
    have = [any(k in c.meta["questions"] for k in ("past_anchor", "multi_hop")) for c in general_clips]
    assert missing == have.count(False)
    for c, h, ok in zip(general_clips, hard, have):
        assert (h.mcq is not None) == ok and (not ok or h.meta["question_type"] == "hard")
        assert h.keyframes == c.keyframes
    easy, _ = select_questions(general_clips, "easy")
    assert all(c.meta["question_kind"] == "object" for c in easy if c.mcq is not None)


def test_select_questions_refuses_allway_clips(tiny_data):
    with pytest.raises(AdmemoError, match="meta\\['questions'\\]"):
        select_questions(list(read_clips(tiny_data / "test.parquet")), "hard")


def _model(general_clips, tmp_path):
    import torch

    from admemo.training.sft import SFTConfig, build_model
    torch.manual_seed(0)
    policy = build_model(SFTConfig.tiny_preset(tiny=dict(hidden_size=32, num_layers=1, num_heads=2, intermediate_size=64)),
                         general_clips)
    policy.save_pretrained(tmp_path / "model")
    return policy


def test_general_eval_uses_every_keyframe_and_reports_table3(general_clips, tmp_path, caplog):
    (tmp_path / "data").mkdir()
    write_clips(tmp_path / "data" / "test.parquet", general_clips)
    policy = _model(general_clips, tmp_path)
    cfg = build(EvalConfig, model=tmp_path / "model", data=tmp_path / "data", out=tmp_path / "e", memory_mode="ours", rollouts=2,
                     horizon=8, max_new_tokens=6, bootstrap=20)
    with caplog.at_level("WARNING"):
        r = evaluate(cfg, policy)
    assert "longer than --max-new-tokens 6" in caplog.text  # general responses are long: said, not silent
    assert r["world"] == "general" and r["keyframe_rule"] == "all"
    assert r["keyframes_evaluated"] == sum(len(c.keyframes) for c in general_clips)
    assert "keyframes_before_stop" not in r
    for k in ("min_fde", "avg_fde", "ml_fde", "corner"):
        assert k in r["metrics"] and len(r["ci95"][k]) == 2
    assert r["memory_metrics"].startswith("n/a for this world")
    md = (tmp_path / "e" / "metrics.md").read_text()
    assert "minFDE" in md and "Corner" in md and "Stop SR" not in md and "n/a for this world" in md
    # decision-graph questions: the scored answer (the restated option, else the letter) and the letter alone
    assert all(c.mcq is not None for c in general_clips) and "mcq_acc" in r["metrics"] and "mcq_acc_letter" in r["metrics"]
    assert "MCQ by letter" in md and len(r["ci95"]["mcq_acc_letter"]) == 2
    # forced all-way rule on general clips: fewer (or equal) keyframes, never more
    r2 = evaluate(blocks.replace(cfg, out=tmp_path / "e2", keyframes="before_stop"), policy)
    assert r2["keyframes_evaluated"] == int(sum(before_stop_mask(c).sum() for c in general_clips))


def test_allway_eval_keeps_its_rule_and_gains_fde_corner(tiny_model_factory, tiny_data, tmp_path):
    policy = tiny_model_factory()
    policy.save_pretrained(tmp_path / "model")
    cfg = build(EvalConfig, model=tmp_path / "model", data=tiny_data, out=tmp_path / "e", memory_mode="ours", rollouts=2,
                     horizon=8, max_new_tokens=6, bootstrap=20, max_clips=2)
    r = evaluate(cfg, policy)
    clips = list(read_clips(tiny_data / "test.parquet"))[:2]
    assert r["world"] == "allway" and r["keyframe_rule"] == "before_stop"
    assert "mcq_acc" in r["metrics"] and "mcq_acc_letter" not in r["metrics"]  # the all-way world: the letter only
    assert r["keyframes_before_stop"] == r["keyframes_evaluated"] == int(sum(before_stop_mask(c).sum() for c in clips))
    # the co-waiting keyframes: their own predictions file (the all-keyframe rows under waiting_mask) and metrics
    want = np.concatenate([waiting_mask(c) for c in clips])
    assert want.any(), "the tiny data should have co-waiting keyframes"
    w = load_predictions(tmp_path / "e" / "predictions_waiting.npz")
    allkf = load_predictions(tmp_path / "e" / "predictions_all_keyframes.npz")
    np.testing.assert_array_equal(w["pred_xy"], allkf["pred_xy"][want])
    np.testing.assert_array_equal(w["clip_index"], allkf["clip_index"][want])
    assert r["waiting_keyframes"]["keyframes"] == int(want.sum())
    direct, _ = metrics_from_predictions(w, WAITING_METRICS)
    # random weights may not decode: a metric with no value is None in what evaluate returns, as in metrics.json
    assert r["waiting_keyframes"]["metrics"] == pytest.approx(strict_json(direct))
    assert "go_sr" in r["waiting_keyframes"]["ci95"]
    for k in ("min_fde", "avg_fde", "ml_fde", "corner", "reader_acc_reference"):
        assert k in r["metrics"] and k in r["ci95"]
    assert "memory_metrics" not in r
    md = (tmp_path / "e" / "metrics.md").read_text()
    assert "minFDE" in md and "Corner" in md and "Stop SR" in md


def test_mixed_worlds_are_refused(general_clips, tiny_data, tmp_path):
    (tmp_path / "data").mkdir()
    write_clips(tmp_path / "data" / "test.parquet", general_clips[:1] + list(read_clips(tiny_data / "test.parquet"))[:1])
    policy = _model(general_clips, tmp_path)
    with pytest.raises(AdmemoError, match="mixes all-way-stop and general-driving"):
        evaluate(build(EvalConfig, model=tmp_path / "model", data=tmp_path / "data", out=tmp_path / "e", memory_mode="ours",
                            rollouts=1, horizon=4, max_new_tokens=4, bootstrap=0), policy)
