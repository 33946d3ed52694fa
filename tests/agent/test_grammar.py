from hypothesis import given, settings, strategies as st

import pytest

from admemo.agent.grammar import (ANS_END, COT_START, MEM_END, MEM_START, RESPONSE_ORDERS, SPECIAL_TOKENS, TRAJ_END,
                                  TRAJ_START, driving_end, parse_answer, parse_driving, render_answer, render_driving,
                                  render_memory_block)


def test_driving_roundtrip():
    text = render_driving("Stay stopped and wait.", "The left car stays still.", [1, 2, 3, 4])
    p = parse_driving(text, 4, 10)
    assert p.cot == "Stay stopped and wait." and p.memory == "The left car stays still." and p.traj_ids == [1, 2, 3, 4]
    assert all(p.ok(k) for k in ("cot", "memory", "traj"))


def test_both_response_orders_render_their_blocks_in_order_and_parse_alike():
    papers = render_driving("c", "m", [1, 2, 3, 4])
    after = render_driving("c", "m", [1, 2, 3, 4], "cot-traj-mem")
    assert papers.index(MEM_START) < papers.index(TRAJ_START) and papers.endswith(TRAJ_END)
    assert after.index(TRAJ_END) < after.index(MEM_START) and after.endswith(MEM_END)
    assert sorted(papers) == sorted(after)  # the same blocks, moved
    for text in (papers, after):
        p = parse_driving(text, 4, 10)
        assert (p.cot, p.memory, p.traj_ids) == ("c", "m", [1, 2, 3, 4])
    assert [driving_end(o) for o in RESPONSE_ORDERS] == [TRAJ_END, MEM_END]
    # stopped at the trajectory's end (max tokens) before the entry: the trajectory is kept, the entry is missing
    p = parse_driving(after[: after.index(MEM_START)], 4, 10)
    assert p.traj_ids == [1, 2, 3, 4] and p.status["memory"] == "missing"
    for bad in (lambda: render_driving("c", "m", [1], "traj-first"), lambda: driving_end("traj-first")):
        with pytest.raises(ValueError, match="traj-first"):
            bad()


def test_truncated_and_bad_outputs():
    text = render_driving("c", "m", [1, 2, 3, 4])
    p = parse_driving(text[: text.index(TRAJ_END)], 4, 10)
    assert p.status["traj"] == "truncated" and p.traj_ids is None and p.ok("memory")
    p = parse_driving(text[: text.index(MEM_END)], 4, 10)
    assert p.status["memory"] == "truncated" and p.memory is None and p.status["traj"] == "missing"
    assert parse_driving(render_driving("c", "m", [1, 2, 3]), 4, 10).status["traj"] == "bad"  # too few
    assert parse_driving(render_driving("c", "m", [1, 2, 3, 11]), 4, 10).status["traj"] == "bad"  # out of range
    assert parse_driving(render_driving("c", "m <|cot_start|>", [1, 2, 3, 4]), 4, 10).status["memory"] == "bad"
    assert parse_driving(render_driving("c <|image|>", "m", [1, 2, 3, 4]), 4, 10).status["cot"] == "bad"  # never re-enters a prompt
    assert parse_driving("garbage", 4, 10).status == {"cot": "missing", "memory": "missing", "traj": "missing"}


def test_answer():
    assert parse_answer(render_answer("Because.", "B"), 3).answer == "B"
    assert parse_answer(render_answer("Because.", "D"), 3).status["answer"] == "bad"
    assert parse_answer("<|answer_start|> no letter", 3).status["answer"] == "truncated"
    assert parse_answer("nothing", 3).answer is None


def test_memory_block_window_and_empty_slots():
    entries = ["m1", "m2", None, "m4"]
    assert render_memory_block(entries) == "[-0.4s] m4\n[-1.2s] m2\n[-1.6s] m1"
    assert render_memory_block(entries, window=2) == "[-0.4s] m4"
    assert render_memory_block([], window=5) == "" and render_memory_block(entries, window=0) == ""


pieces = st.sampled_from(list(SPECIAL_TOKENS) + ["<i3>", "<i99>", "Answer: A", " ", "\n", "x", "<i", ">"])


@settings(max_examples=300, deadline=None)
@given(st.lists(st.one_of(pieces, st.text(max_size=5)), max_size=30))
def test_parser_never_raises(parts):
    text = "".join(parts)
    p = parse_driving(text, 2, 10)
    assert set(p.status) >= {"cot", "memory", "traj"} and "error" not in p.status
    assert "error" not in parse_answer(text, 4).status
