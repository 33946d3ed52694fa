"""Each row's run directory and eval tag follow from what it trains and how it is evaluated."""

import pytest

from admemo.eval.claims import C1_0_ROW, STEPS_RL_ROW, STEPS_ROW
from admemo.reproduce.rows import (ABLATION_ROWS, ALLWAY_ROWS, GENERAL_ROWS, RL_ROWS, ROW_TAGS, SFT_ROWS, TABLE3_ROWS,
                                   Row, by_name, tags)


def test_allway_tags_are_the_eval_directories():
    assert [r.tag for r in SFT_ROWS] == ["sft_none_none", "sft_cot_cot", "sft_ours_ours", "sft_cot_reference",
                                         "sft_ours_reference"]
    assert [r.tag for r in RL_ROWS] == ["rl_none_dacapo", "rl_cot_dacapo", "rl_ours_dacapo"]
    assert [r.tag for r in ABLATION_ROWS] == ["rl_ours_capo", "rl_ours_capo_const", "rl_ours_grpo_traj"]
    assert ROW_TAGS[STEPS_ROW] == "sft_none_steps" and ROW_TAGS[C1_0_ROW] == "sft_ours_c1_0"
    assert ROW_TAGS[STEPS_RL_ROW] == "rl_none_steps_dacapo"
    assert by_name(ALLWAY_ROWS)[STEPS_RL_ROW].run == "rl_none_steps_dacapo"
    assert len(set(ROW_TAGS.values())) == len(ROW_TAGS) == len(ALLWAY_ROWS)


def test_a_row_names_its_run_and_eval_memory():
    ref = Row("AD-Memo (SFT+ref. mem)", "ours", reference="memory")
    assert (ref.run, ref.memory_mode, ref.reference_kind, ref.tag) == ("sft_ours", "reference", "memory",
                                                                      "sft_ours_reference")
    cot = by_name(SFT_ROWS)["CoT mem. (SFT+ref. mem)"]
    assert (cot.run, cot.reference_kind) == ("sft_cot", "cot")
    own = by_name(SFT_ROWS)["AD-Memo (SFT only)"]
    assert (own.memory_mode, own.reference_kind) == ("ours", "memory")


def test_general_rows():
    t = tags(GENERAL_ROWS)
    assert t == {"No mem. (SFT only)": "sft_none_none", "CoT mem. (SFT only)": "sft_cot_cot",
                 "AD-Memo (SFT only)": "sft_ours_ours", "AD-Memo (SFT+ref. mem)": "sft_ours_reference",
                 "No mem. (SFT+Da Capo)": "rl_none_dacapo", "AD-Memo (Ours)": "rl_ours_dacapo",
                 "AD-Memo (SFT only), test easy": "sft_ours_ours_easy",
                 "AD-Memo (SFT only), train hard": "sft_ours_hard_ours",
                 "AD-Memo (SFT only), train hard, test easy": "sft_ours_hard_ours_easy",
                 "AD-Memo (SFT only), no decision graph": "sft_ours_nograph_ours"}
    assert {r.question for r in TABLE3_ROWS} == {"hard"}
    assert [r.run for r in GENERAL_ROWS if r.variant == "sft"][-3:] == ["sft_ours_hard", "sft_ours_hard",
                                                                       "sft_ours_nograph"]


def test_row_mode_is_typed():
    from admemo.agent.memory import MemoryMode
    r = Row("x", "ours", reference="memory")
    assert r.mode is MemoryMode.ours and r.memory_mode is MemoryMode.reference
    assert r.run == "sft_ours" and r.tag == "sft_ours_reference"
    with pytest.raises(ValueError, match="trained with memory mode"):
        Row("y", "reference")
    with pytest.raises(ValueError):
        Row("z", "mine")
