"""The perception check: state accuracy of perception writes with real vs blank frames (issue 10)."""

import numpy as np
import pytest

from admemo.agent.grammar import MEM_END, MEM_START
from admemo.eval.perception import BLANK, perception_check, written_states
from admemo.models.base import Sample
from admemo.schema.io import read_clips
from admemo.training.sft import data_cameras, spec_for


class SeeingPolicy:
    """Writes the curated entry when its frames are not blank, else a fixed wrong guess."""

    def __init__(self, clips, guess="ego waits"):
        self.memory = {(c.clip_id, kf.index): kf.memory for c in clips for kf in c.keyframes}
        self.guess, self.calls = guess, []

    def generate(self, prompts, temperature, top_p, max_new_tokens, stop_text=(), generator=None):
        self.calls.append((temperature, stop_text))
        out = []
        for p in prompts:
            blank = bool((p.images == BLANK).all())
            text = self.guess if blank else self.memory[p.image_key]
            out.append(Sample([], [], f"{MEM_START} {text} {MEM_END}"))
        return out


@pytest.fixture(scope="module")
def setup(tiny_data, tiny_model_factory):
    clips = list(read_clips(tiny_data / "test.parquet"))
    model = tiny_model_factory()
    cams, fpc = data_cameras(clips[0])
    return clips, model, spec_for(model, "ours", 8).replace(cameras=list(cams), frames_per_camera=list(fpc))


def test_a_model_that_sees_gains_from_its_frames(setup):
    clips, _, spec = setup
    pol = SeeingPolicy(clips)
    r = perception_check(pol, spec, clips, n_boot=200)
    assert r["state_acc"] == 1.0 and r["exact"] == 1.0 and r["keyframes"] == sum(len(c.keyframes) for c in clips)
    states = sum(len(kf.memory.split(";")) for c in clips for kf in c.keyframes)
    waits = sum(s.strip() == "ego waits" for c in clips for kf in c.keyframes for s in kf.memory.split(";"))
    assert r["state_acc_blank"] == pytest.approx(waits / states)  # the guess is right where the ego does wait
    assert r["frames_gain"]["diff"] == pytest.approx(1 - waits / states) and r["frames_gain"]["significant"]
    assert all(t == 0.0 for t, _ in pol.calls)  # greedy


def test_a_model_that_ignores_its_frames_gains_nothing(setup):
    clips, _, spec = setup

    class Blind(SeeingPolicy):
        def generate(self, prompts, *a, **kw):
            return [Sample([], [], f"{MEM_START} {self.guess} {MEM_END}") for _ in prompts]

    r = perception_check(Blind(clips), spec, clips, n_boot=200)
    assert r["state_acc"] == r["state_acc_blank"] and r["frames_gain"]["diff"] == 0
    assert not r["frames_gain"]["significant"]


def test_runs_on_a_tiny_model(setup):
    clips, model, spec = setup
    r = perception_check(model, spec, clips[:1], max_new_tokens=6, n_boot=0)
    assert 0 <= r["state_acc"] <= 1 and 0 <= r["state_acc_blank"] <= 1 and r["ci95"] == {}


def test_written_states():
    assert written_states(f"{MEM_START} ego waits; left car arrives {MEM_END} junk") == "ego waits; left car arrives"
    assert written_states("ego waits") == "ego waits"
