"""The question asked while the vehicles wait, and with blank frames (admemo.eval.question_time, admemo eval)."""

import json

import numpy as np

from admemo.blocks import build
from admemo.agent.grammar import render_answer
from admemo.agent.prompts import AgentSpec
from admemo.curation.allway import curate_allway, waiting_question
from admemo.eval.question_time import ask
from admemo.models.base import Sample
from admemo.rollout.engine import RolloutResult, StepRecord
from tests.curation.test_allway import LEFT, make


class Recorder:
    """A policy that answers B to every prompt and keeps the prompts."""

    def __init__(self):
        self.prompts = []

    def generate(self, prompts, *a, **kw):
        self.prompts += prompts
        return [Sample([], [], render_answer("r.", "B")) for _ in prompts]


def _result(clips, k=2):
    """A rollout result whose rollout i wrote entry 'w<i>-<j>' at keyframe j (rollout 1: keyframe 2 did not decode)."""
    res = RolloutResult(clips, k)
    for c, clip in enumerate(clips):
        for i in range(k):
            for j in range(len(clip.keyframes)):
                res.records.append(StepRecord(c, i, j, None, [], [], [], {},
                                              entry=None if (i, j) == (1, 2) else f"w{i}-{j}"))
    return res


def _frames(clip):
    import dataclasses

    from admemo.sim.camera import default_rig
    from admemo.sim.geometry import Intersection
    from admemo.sim.render import render_rig
    cams, fpc = render_rig(clip, Intersection(), default_rig(32, 16, ("camera_front_wide_120fov",), 1))
    return dataclasses.replace(clip, cameras=cams, meta=dict(clip.meta, frames_per_camera=fpc))


def test_ask_uses_the_memory_up_to_the_question_and_blank_frames():
    clips = [_frames(curate_allway(make({"a": (3.2, 5.0, *LEFT)}, clip_id="tie"))),
             _frames(curate_allway(make({"a": (1.8, 2.6, *LEFT)}, clip_id="gone")))]
    spec = AgentSpec.for_bins(32, 8, 2, "ours", 3)
    w = waiting_question(clips[0])
    pol = Recorder()
    got = ask(pol, spec, _result(clips), "wait", 0.6, 0.98, None, 32)
    assert [a.clip for a in got] == [0] and got[0].chosen.tolist() == [1, 1]  # the other clip has no such moment
    p0, p1 = pol.prompts
    ks = range(w.k - 3, w.k)  # the last T = 3 entries before the question's keyframe, newest first in the prompt
    assert all(f"w0-{j}" in p0.text for j in ks) and f"w0-{w.k}" not in p0.text and f"w0-{w.k - 4}" not in p0.text
    assert p0.image_key == ("tie", w.frame_index, "frames") and p0.images.any()
    pol = Recorder()
    got = ask(pol, spec, _result(clips), "blank", 0.6, 0.98, None, 32)  # the end question with black frames
    assert [a.clip for a in got] == [0, 1] and not any(p.images.any() for p in pol.prompts)
    assert pol.prompts[0].image_key == ("tie", clips[0].vqa_index, "blank")
    pol = Recorder()
    ask(pol, AgentSpec.for_bins(32, 8, 2, "reference", 50), _result(clips), "wait", 0.6, 0.98, None, 32)
    assert clips[0].keyframes[w.k - 1].memory in pol.prompts[0].text and "w0-" not in pol.prompts[0].text


def test_the_extra_questions_leave_the_rest_of_the_evaluation_unchanged(tiny_model_factory, tiny_data, tmp_path):
    from admemo.eval.evaluate import EvalConfig, evaluate
    policy = tiny_model_factory()
    policy.save_pretrained(tmp_path / "model")
    kw = dict(model=tmp_path / "model", data=tiny_data, memory_mode="ours", rollouts=2, horizon=8, max_new_tokens=12,
              bootstrap=0)
    plain = evaluate(build(EvalConfig, out=tmp_path / "a", wait_question=False, **kw), policy)
    both = evaluate(build(EvalConfig, out=tmp_path / "b", blank_question_frames=True, **kw), policy)
    same = {k: v for k, v in both["metrics"].items() if not k.startswith("mcq_acc_")}
    assert json.dumps(same, sort_keys=True) == json.dumps(plain["metrics"], sort_keys=True)  # NaN-safe
    assert {"mcq_acc_wait", "mcq_acc_blank", "mcq_acc_wait_blank"} <= set(both["metrics"])
    with np.load(tmp_path / "a" / "predictions.npz") as a, np.load(tmp_path / "b" / "predictions.npz") as b:
        assert set(b) - set(a) == {f"mcq_{k}_{v}" for k in ("chosen", "correct", "clip_index")
                                   for v in ("wait", "blank", "wait_blank")}
        assert all(np.array_equal(a[k], b[k]) for k in a)
        n_wait = len(b["mcq_clip_index_wait"])
        assert b["mcq_chosen_wait"].shape == (n_wait, 2) and b["mcq_chosen_blank"].shape == a["mcq_chosen"].shape
    m = json.loads((tmp_path / "b" / "metrics.json").read_text())
    assert m["questions_by_variant"]["wait"] == n_wait and m["questions_by_variant"]["blank"] == 2
