"""The memory grammar: writer <-> parser, the MCQ answer and rationale derived from the prompt's memory."""

import re

import numpy as np
import pytest

from admemo.agent.grammar import render_memory_block
from admemo.curation.allway import CurationSkip, curate_allway, keyframe_intervals, mcq_correct, question_vehicles
from admemo.curation.memory import (STATES, arrival_ages, format_entry, name_order, parse_memory_entry,
                                    parse_statement, vehicle_name)
from admemo.sim.world import scenario_to_clip, simulate
from tests.curation.test_allway import AHEAD, LEFT, RIGHT, make


def test_parser_round_trips_the_writer():
    names = ["ego", "ahead car", "left car", "right car", "ego-lane car", vehicle_name("left car", 2),
             vehicle_name("right car", 1)]
    rng = np.random.default_rng(0)
    for _ in range(200):
        chosen = [n for n in names if rng.random() < 0.6] or ["ego"]
        states = {n: int(rng.integers(len(STATES))) for n in chosen}
        text = format_entry(states)
        assert parse_memory_entry(text) == {n: STATES[s] for n, s in states.items()}
        assert list(parse_memory_entry(text)) == sorted(chosen, key=name_order)  # canonical order: ego first
    assert format_entry({"left car": 2, "ego": 3, "ahead car": 0}) == "ego waits; ahead car approaches; left car arrives"
    assert parse_statement("second left car starts moving") == ("second left car", "starts moving")


def test_parser_refuses_text_outside_the_grammar():
    for bad in ("ego flies", "the left car arrives", "left car arrives; left car waits", "purple car arrives"):
        with pytest.raises(ValueError):
            parse_memory_entry(bad)
    assert parse_memory_entry("ego waits; purple car arrives; left car arrives", strict=False) == {
        "ego": "waits", "left car": "arrives"}
    assert parse_memory_entry(None) == {} and parse_memory_entry("") == {}


def test_arrival_ages_read_the_window_like_the_prompt():
    entries = ["ego approaches; left car arrives", "ego arrives; left car waits", "ego waits; left car starts moving"]
    assert arrival_ages(entries) == {"left car": pytest.approx(1.2), "ego": pytest.approx(0.8)}
    assert arrival_ages(entries, window=2) == {"ego": pytest.approx(0.8)}  # the oldest entry is out of the window
    block = render_memory_block(entries, window=50)
    assert "[-1.2s] ego approaches; left car arrives" in block


@pytest.mark.parametrize("agents", [{"a": (1.8, 2.6, *LEFT)}, {"a": (3.3, 5.0, *LEFT), "b": (5.0, 6.5, *RIGHT)},
                                    {"a": (2.0, 4.0, *AHEAD), "b": (4.6, 7.0, *RIGHT), "c": (3.6, 6.0, *LEFT)}])
def test_rationale_cites_only_ages_in_the_memory_block(agents):
    clip = curate_allway(make(agents))
    block = render_memory_block([k.memory for k in clip.keyframes], window=50)
    cited = re.findall(r"(\[-\d+\.\ds\]) ([a-z -]+?) arrives", clip.mcq.rationale)
    assert len(cited) == len(question_vehicles(clip.mcq.question)) >= 2
    for stamp, name in cited:
        line = next(ln for ln in block.splitlines() if ln.startswith(stamp + " "))
        assert parse_memory_entry(line.split("] ", 1)[1])[name] == "arrives", (stamp, name, line)
    # the right answer is what the memory says: reader == curation
    ages = arrival_ages([k.memory for k in clip.keyframes])
    assert mcq_correct(clip.mcq.question, clip.mcq.options, {n: -a for n, a in ages.items()}) == clip.mcq.correct


def test_simulated_clips_ask_only_about_arrivals_in_memory():
    n = 0
    for seed in range(40):
        try:
            clip = curate_allway(scenario_to_clip(simulate(seed), f"s{seed}"))
        except CurationSkip:
            continue
        n += 1
        ages = arrival_ages([k.memory for k in clip.keyframes])
        q = clip.mcq
        assert all(v in ages for v in question_vehicles(q.question))
        arrives = [v for k in clip.keyframes for v, st in parse_memory_entry(k.memory).items() if st == "arrives"]
        assert len(arrives) == len(set(arrives)), (seed, arrives)  # each arrival in exactly one entry
        assert mcq_correct(q.question, q.options, {k: -a for k, a in ages.items()}) == q.correct
        words = {w for k in clip.keyframes for w in re.split(r"[; ]+", k.memory) if w}
        assert words <= {"ego", "ahead", "left", "right", "ego-lane", "car", "first", "second", "third", "fourth",
                         "fifth", "approaches", "almost", "arrives", "waits", "starts", "moving", "passes"}
    assert n >= 30


def test_ties_are_decided_on_the_memory_grid():
    """Ego arrives at 3.0 s (entry of t=3.1), the left car at 2.4 s (entry of t=2.7): 0.6 s apart in
    truth but adjacent entries (0.4 s) in memory, so the answer is 'within 0.5 seconds'."""
    clip = curate_allway(make({"a": (2.4, 4.0, *LEFT)}))
    q = clip.mcq
    assert [q.options[i] for i in q.correct] == ["ego and left car arrive within 0.5 seconds"]
    assert "so ego = left car" in q.rationale
    far = curate_allway(make({"a": (2.0, 3.0, *LEFT)})).mcq  # entries of 2.3 and 3.1: 0.8 s apart
    assert [far.options[i] for i in far.correct] == ["left car arrives earlier"]


def test_every_timeline_time_is_in_exactly_one_entry_interval():
    t = np.arange(300) * 0.1  # 3.9000000000000004 = t[39] > t[43] - 0.4 = 3.8999999999999995
    kf = list(range(15, 290, 4))
    iv = keyframe_intervals(t, kf)
    for x in t[12:kf[-1] + 1]:
        assert sum(a < x <= b for a, b in iv) == 1, x
