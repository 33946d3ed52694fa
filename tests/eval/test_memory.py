import dataclasses
from types import SimpleNamespace

import numpy as np
import pytest

from admemo.blocks import build
from admemo.agent.spec import AgentSpec
from admemo.curation.allway import arrival_mcq, question_vehicles
from admemo.eval.memory import (arrival_hits, clip_memory_sums, entry_fidelity, first_arrival_ages, memory_report,
                                own_entries, read_answer)
from admemo.schema.clip import MCQ, Keyframe
from tests.conftest import make_clip

SPEC = AgentSpec.for_bins(16, memory_mode="ours", window=50)


def _mcq(names, ages, seed=0):
    return arrival_mcq(names, ages, np.random.default_rng(seed))


def _opt(mcq: MCQ, text: str) -> int:
    return mcq.options.index(text)


def _clip(entries, mcq):
    c = make_clip()
    kfs = tuple(Keyframe(kf.index, e, kf.cot, kf.future_xy_m) for kf, e in zip(c.keyframes, entries))
    assert len(kfs) == len(entries)
    return dataclasses.replace(c, keyframes=kfs, mcq=mcq)


# 7 entries (oldest first): ages 2.8, 2.4, ..., 0.4 s in the VQA prompt
TWO = ["ego approaches; left car approaches", "ego arrives; left car approaches", "ego waits; left car approaches",
       "ego waits; left car almost arrives", "ego waits; left car arrives", "ego waits; left car waits",
       "ego starts moving; left car waits"]


def test_first_arrival_ages_by_position_and_empty_slots():
    assert first_arrival_ages(TWO) == {"ego": 2.4, "left car": 1.2}
    assert first_arrival_ages([None, "ego arrives", "", "left car arrives; ego waits", "left car arrives"]) == \
        {"ego": 1.6, "left car": 0.8}  # the first 'arrives' counts, None / '' keep their slot


def test_reader_two_cars_each_answer_class():
    m = _mcq(["ego", "left car"], {"ego": 2.4, "left car": 1.2})
    assert read_answer(TWO, m) == _opt(m, "ego arrives earlier") and read_answer(TWO, m) in m.correct
    later = TWO[:1] + ["ego approaches; left car arrives"] + TWO[2:4] + ["ego arrives; left car waits"] + TWO[5:]
    m2 = _mcq(["ego", "left car"], {"ego": 1.2, "left car": 2.4})
    assert read_answer(later, m2) == _opt(m2, "left car arrives earlier")
    base = ["ego approaches; left car approaches"] * 3 + ["ego waits; left car waits"] * 4
    tie = base[:3] + ["ego arrives; left car arrives"] + base[4:]  # same entry: within 0.5 s
    m3 = _mcq(["ego", "left car"], {"ego": 1.6, "left car": 1.6})
    assert read_answer(tie, m3) == _opt(m3, "ego and left car arrive within 0.5 seconds")
    near = base[:3] + ["ego arrives; left car almost arrives", "ego waits; left car arrives"] + base[5:]  # 0.4 s apart
    assert read_answer(near, m3) == _opt(m3, "ego and left car arrive within 0.5 seconds")
    again = near[:5] + ["ego waits; left car arrives"] + near[6:]  # a repeated 'arrives' later: the first counts
    assert read_answer(again, m3) == _opt(m3, "ego and left car arrive within 0.5 seconds")


def test_reader_three_cars_and_ties():
    mem = ["ego approaches; left car arrives; right car approaches", "ego almost arrives; left car waits; right car approaches",
           "ego arrives; left car waits; right car approaches", "ego waits; left car passes; right car arrives",
           "ego waits; right car waits"]  # ages: left 2.0, ego 1.2, right 0.8 (ego and right within 0.5 s)
    m = _mcq(["ego", "left car", "right car"], {"ego": 1.2, "left car": 2.0, "right car": 0.8}, seed=3)
    a = read_answer(mem, m)
    names = question_vehicles(m.question)  # event k of the question is names[k - 1]
    order = [names[int(x) - 1] for x in m.options[a].split(" >= ")]
    # by hand: left first; ego and right within 0.5 s, so both of their orders hold
    assert order in (["left car", "ego", "right car"], ["left car", "right car", "ego"])
    assert a in m.correct and len(m.correct) == 2 and len(m.options) == 6
    late_right = mem[:3] + ["ego waits; left car passes; right car approaches", "ego waits; right car arrives"]
    m2 = _mcq(["ego", "left car", "right car"], {"ego": 1.2, "left car": 2.0, "right car": 0.4}, seed=3)
    a2 = read_answer(late_right, m2)  # right 0.8 s after the ego: one order only
    assert [question_vehicles(m2.question)[int(x) - 1] for x in m2.options[a2].split(" >= ")] == \
        ["left car", "ego", "right car"]


def test_reader_abstains_when_a_vehicle_is_missing_or_out_of_window():
    m = _mcq(["ego", "left car"], {"ego": 2.4, "left car": 1.2})
    no_left = [e.replace("left car arrives", "left car waits") for e in TWO]
    assert read_answer(no_left, m) == -1
    assert read_answer(TWO[-3:], m) == -1  # T = 3: the ego's arrival is older than the window
    wrong = [e.replace("left car", "right car") for e in TWO]  # invented vehicle instead of the asked one
    assert read_answer(wrong, m) == -1
    assert read_answer(["ego arrives; lft car arrives !!"] + TWO[1:], m) in m.correct  # bad statements skipped


def test_entry_fidelity_by_hand():
    f = entry_fidelity("ego waits; left car waits; right car passes", "ego waits; left car arrives")
    assert (f.state_match, f.states, f.exact, f.invented, f.written) == (1, 2, False, 1, 3)
    f = entry_fidelity(" ego waits;  left car arrives", "ego waits; left car arrives")
    assert (f.state_match, f.exact, f.invented) == (2, True, 0)
    f = entry_fidelity(None, "ego waits; left car arrives")
    assert (f.state_match, f.states, f.exact, f.written) == (0, 2, False, 0)
    f = entry_fidelity("The left car stays still.", "ego waits")  # outside the grammar: nothing right
    assert (f.state_match, f.states, f.written) == (0, 1, 0)
    with pytest.raises(ValueError):
        entry_fidelity("ego waits", "The left car stays still.")  # a reference outside the grammar is an error


def test_arrival_hits_within_one_keyframe():
    assert arrival_hits(TWO, TWO) == (2, 2)
    late = TWO[:4] + ["ego waits; left car almost arrives", "ego waits; left car arrives"] + TWO[6:]  # 1 keyframe late
    assert arrival_hits(late, TWO) == (2, 2)
    later = TWO[:4] + ["ego waits; left car almost arrives"] * 2 + ["ego waits; left car arrives"]  # 2 late: a miss
    assert arrival_hits(later, TWO) == (1, 2)
    early = ["ego arrives"] + TWO[1:]  # an extra 'arrives' costs nothing here (recall); the right one still counts
    assert arrival_hits(early, TWO) == (2, 2)
    wrong_car = [e.replace("left car arrives", "right car arrives") for e in TWO]
    assert arrival_hits(wrong_car, TWO) == (1, 2)
    assert arrival_hits([None] * 7, TWO) == (0, 2)
    assert arrival_hits(TWO, ["ego waits"] * 7) == (0, 0)
    with pytest.raises(ValueError):
        arrival_hits(TWO, ["The left car stays still."] * 7)  # a reference outside the grammar is an error


def test_clip_sums_and_report_by_hand():
    m = _mcq(["ego", "left car"], {"ego": 2.4, "left car": 1.2})
    clip = _clip(TWO, m)
    own_good = list(TWO)
    own_bad = [None] * 3 + [e.replace("left car arrives", "left car waits") for e in TWO[3:]]
    s = clip_memory_sums(clip, [own_good, own_bad], SPEC)
    # states: 14 per rollout; rollout 2 gets keyframes 3, 5, 6 fully (6) + ego of keyframe 4 (1)
    assert s["memory_fidelity"] == (14 + 7, 28)
    assert s["memory_exact"] == (7 + 3, 14)
    assert s["memory_invented"] == (0, 14 + 8)
    assert s["memory_arrivals"] == (2 + 0, 4)  # ego at keyframe 1, left car at 4; the bad rollout writes neither
    assert s["reader_acc_own"] == (1, 2) and s["reader_abstain_own"] == (1, 2)
    assert s["reader_acc_reference"] == (1.0, 1.0)
    s3 = clip_memory_sums(clip, None, SPEC.replace(window=3))
    assert s3 == {"reader_acc_reference": (0.0, 1.0)}  # T = 3 hides the ego's arrival
    res, cis = memory_report([clip, clip], [[own_good, own_bad], [own_good, own_good]], SPEC, n_boot=200)
    assert res["memory_fidelity"] == pytest.approx((21 + 28) / 56)
    assert res["reader_acc_own"] == pytest.approx(3 / 4) and res["reader_acc_reference"] == 1.0
    lo, hi = cis["reader_acc_own"]
    assert lo == pytest.approx(0.5) and hi == pytest.approx(1.0)
    with pytest.raises(ValueError, match="clip-0"):
        memory_report([_clip(["The left car stays still."] * 7, m)], None, SPEC, n_boot=0)


def test_own_entries_from_records():
    clip = make_clip()
    recs = [SimpleNamespace(clip=0, rollout=i, step=j, memory=f"ego waits {i}{j}") for i in range(2) for j in range(3)]
    recs.append(SimpleNamespace(clip=0, rollout=0, step=-1, memory=None))  # the VQA answer has no memory
    own = own_entries(SimpleNamespace(clips=[clip], k=2, records=recs))
    assert len(own) == 1 and len(own[0]) == 2 and own[0][1][:4] == ["ego waits 10", "ego waits 11", "ego waits 12", None]
    with pytest.raises(AttributeError, match="memory"):
        own_entries(SimpleNamespace(clips=[clip], k=1, records=[SimpleNamespace(clip=0, rollout=0, step=0)]))


def test_eval_writes_memory_metrics(tiny_model_factory, tiny_data, tmp_path):
    """`admemo eval` puts the memory metrics (with CIs) into metrics.json; the reference reader matches a direct run."""
    import json

    from admemo.eval.evaluate import EvalConfig, evaluate
    from admemo.schema import read_clips

    m = tiny_model_factory()
    cfg = build(EvalConfig, model=tmp_path / "m", data=tiny_data, out=tmp_path / "ev", memory_mode="ours", horizon=30,
                     rollouts=1, max_clips=2, max_new_tokens=8, bootstrap=50)
    evaluate(cfg, policy=m)
    saved = json.loads((tmp_path / "ev" / "metrics.json").read_text())
    for k in ("memory_fidelity", "memory_exact", "reader_acc_own", "reader_acc_reference"):
        assert k in saved["metrics"] and k in saved["ci95"]
    clips = list(read_clips(tiny_data / "test.parquet"))[:2]
    ref = SPEC.replace(memory_mode="reference", window=30)
    from admemo.agent.memory import prompt_memory
    direct = np.mean([read_answer(prompt_memory(ref, c, len(c.keyframes)), c.mcq) in c.mcq.correct for c in clips])
    assert saved["metrics"]["reader_acc_reference"] == pytest.approx(direct)
