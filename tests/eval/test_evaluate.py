"""eval: keyframes 'before the GT stop' under App. B.1's rule, the co-waiting keyframes; MCQ of any width through `evaluate`."""

import dataclasses
import json

import numpy as np
import pytest

from admemo.blocks import build
from admemo.eval.evaluate import WAITING_METRICS, EvalConfig, before_stop_mask, evaluate, waiting_mask
from admemo.geometry import METRICS, first_stop, speeds_from_waypoints
from admemo.schema import MCQ, Keyframe, read_clips, write_clips
from admemo.trajectory import future_xy
from tests.conftest import make_clip


def clip_with_speeds(v_step, kf_indices):
    """A clip whose ego moves along +x with v_step[i] m/s over step (i-1, i] (v_step[0] unused)."""
    c = make_clip(n_t=len(v_step))
    x = np.cumsum(np.r_[0.0, np.asarray(v_step[1:], float) * 0.1])
    ego = dataclasses.replace(c.ego, xyz_m=np.stack([x, np.zeros_like(x), np.zeros_like(x)], 1),
                              yaw_rad=np.zeros_like(x), speed_mps=np.asarray(v_step, float))
    c = dataclasses.replace(c, ego=ego, keyframes=())
    return dataclasses.replace(c, keyframes=tuple(Keyframe(i, "m", "c", future_xy(c, i)) for i in kf_indices))


def test_before_stop_uses_the_metrics_rule():
    # 5 m/s; full stop over samples 50..59 (both rules); 0.4 m/s over 80..99 (a stop for App. B.1 only); 5 m/s after
    v = np.full(170, 5.0)
    v[50:60], v[80:100] = 0.0, 0.4
    kf = [47, 50, 75, 78, 79, 80, 85]
    clip = clip_with_speeds(v, kf)
    # the last App. B.1 stop starts with sample 80, i.e. at t_79: keyframes up to index 78 are before it
    assert before_stop_mask(clip).tolist() == [True, True, True, True, False, False, False]
    # the same boundary as the metrics' eligibility (first stop of the GT future starts at sample >= 1)
    for i, want in ((78, True), (79, False)):
        s = first_stop(speeds_from_waypoints(future_xy(clip, i))[None], METRICS)
        assert bool(s.found[0] and s.start[0] >= 1) == want
    # no stop at all under App. B.1: nothing is selected
    assert not before_stop_mask(clip_with_speeds(np.full(170, 0.6), kf)).any()


def test_evaluate_with_3_and_7_options(tiny_model_factory, tiny_data, tmp_path):
    clips = list(read_clips(tiny_data / "test.parquet"))[:2]
    q3 = MCQ("Which car arrived first?", ("a", "b", "c"), (2,), "r. Thus, the answer is C.")
    q7 = MCQ("Which order?", tuple("abcdefg"), (1, 6), "r. Thus, the answer is B.")
    clips = [dataclasses.replace(clips[0], mcq=q3), dataclasses.replace(clips[1], mcq=q7)]
    (tmp_path / "data").mkdir()
    write_clips(tmp_path / "data" / "test.parquet", clips)
    out, policy = tmp_path / "eval", tiny_model_factory()
    policy.save_pretrained(tmp_path / "model")
    cfg = build(EvalConfig, model=tmp_path / "model", data=tmp_path / "data", out=out, memory_mode="ours", rollouts=2,
                     horizon=8, max_new_tokens=6, bootstrap=0)
    evaluate(cfg, policy)
    with np.load(out / "predictions.npz") as z:
        mask, chosen, ids = z["mcq_correct"], z["mcq_chosen"], z["mcq_clip_index"]
    assert mask.dtype == bool and mask.tolist() == [[False, False, True, False, False, False, False],
                                                    [False, True, False, False, False, False, True]]
    assert chosen.shape == (2, 2) and np.issubdtype(chosen.dtype, np.integer) and ids.tolist() == [0, 1]
    lines = [json.loads(s) for s in (out / "written_memory.jsonl").read_text().splitlines()]
    assert [r["clip_id"] for r in lines] == [c.clip_id for c in clips]
    for r, c in zip(lines, clips):
        assert r["reference"] == [kf.memory for kf in c.keyframes]
        assert len(r["rollouts"]) == 2 and all(len(ro) == len(c.keyframes) for ro in r["rollouts"])
        assert all(e is None or isinstance(e, str) for ro in r["rollouts"] for e in ro)


def test_waiting_mask_is_the_metrics_waiting_eligibility():
    # 5 m/s; stopped over samples 50..69 (the crossing stop, App. B.1); 5 m/s after
    v = np.full(170, 5.0)
    v[50:70] = 0.0
    kf = [45, 48, 49, 50, 60, 66, 67, 68, 75]
    clip = clip_with_speeds(v, kf)
    # the run [50, 70) starts at t_49; at least 2 slow samples (0.2 s) must remain after t0: index <= 67
    assert waiting_mask(clip).tolist() == [False, False, True, True, True, True, True, False, False]
    assert not (waiting_mask(clip) & before_stop_mask(clip)).any()
    for i in kf:  # the same keyframes as MetricsConfig(stop_phase="waiting")'s eligibility on the GT future
        s = first_stop(speeds_from_waypoints(future_xy(clip, i))[None], WAITING_METRICS.stop_rule)
        assert bool(s.found[0] and s.start[0] == 0) == bool(waiting_mask(clip)[kf.index(i)]), i
    assert not waiting_mask(clip_with_speeds(np.full(170, 5.0), kf)).any()


def test_memory_from_other_swaps_only_the_memory_text(tiny_model_factory, tiny_data, tmp_path):
    from admemo.errors import AdmemoError
    from admemo.eval.memory_use import other_clip_memory
    clips = list(read_clips(tiny_data / "test.parquet"))
    n = len(clips)
    assert n >= 2
    swapped = other_clip_memory(clips)
    for i, (c, s) in enumerate(zip(clips, swapped)):
        donor = clips[(i + n // 2) % n].keyframes
        assert [kf.memory for kf in s.keyframes] == [donor[min(j, len(donor) - 1)].memory for j in range(len(c.keyframes))]
        assert [kf.index for kf in s.keyframes] == [kf.index for kf in c.keyframes] and s.mcq == c.mcq
        np.testing.assert_array_equal(s.keyframes[0].future_xy_m, c.keyframes[0].future_xy_m)
    with pytest.raises(AdmemoError, match="at least 2 clips"):
        other_clip_memory(clips[:1])
    policy = tiny_model_factory()
    policy.save_pretrained(tmp_path / "model")
    cfg = build(EvalConfig, model=tmp_path / "model", data=tiny_data, out=tmp_path / "e", memory_mode="ours", rollouts=1,
                     horizon=8, max_new_tokens=6, bootstrap=0, memory_from="other")
    with pytest.raises(AdmemoError, match="needs --memory-mode reference"):
        evaluate(cfg, policy)
    evaluate(dataclasses.replace(cfg, memory_mode="reference"), policy)
    lines = [json.loads(s) for s in (tmp_path / "e" / "written_memory.jsonl").read_text().splitlines()]
    assert [r["reference"] for r in lines] == [[kf.memory for kf in c.keyframes] for c in clips]  # the clips' own


def test_ego_phases_follow_the_predictions_order(tiny_data):
    from admemo.curation.memory import parse_memory_entry
    from admemo.eval.claims import ego_phases
    clips = list(read_clips(tiny_data / "test.parquet"))
    got = ego_phases(clips)
    assert len(got) == sum(int(before_stop_mask(c).sum()) for c in clips)
    c0 = clips[0]
    first = [kf for kf, keep in zip(c0.keyframes, before_stop_mask(c0)) if keep]
    assert got[:len(first)] == [parse_memory_entry(kf.memory).get("ego", "") for kf in first]
    from admemo.curation.memory import STATES
    assert got and set(got) <= {"", *STATES}
