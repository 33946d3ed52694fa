"""eval: keyframes 'before the GT stop' under App. B.1's rule; MCQ of any width through `evaluate`."""

import dataclasses
import json

import numpy as np

from admemo.eval.evaluate import EvalConfig, before_stop_mask, evaluate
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
    cfg = EvalConfig(model=tmp_path / "model", data=tmp_path / "data", out=out, memory_mode="ours", rollouts=2,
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
