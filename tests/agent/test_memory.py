"""prompt_memory: the one function deciding a prompt's memory entries, in every mode and window."""

import pytest

from admemo.agent.grammar import render_memory_block
from admemo.agent.memory import prompt_memory, written_entry
from admemo.agent.prompts import ClipFrames, driving_prompt, vqa_prompt
from admemo.agent.spec import AgentSpec
from tests.conftest import make_clip

MEM = ["memory at 15", "memory at 19", "memory at 23"]
COT = ["cot at 15", "cot at 19", "cot at 23"]
OWN = ["a", None, "c", "d"]


def spec(mode, window=50, kind="memory"):
    return AgentSpec.for_bins(128, 8, 5, mode, window, kind)


@pytest.mark.parametrize("mode, kind, own, expect", [
    ("none", "memory", None, []),
    ("none", "memory", OWN, []),
    ("ours", "memory", None, MEM),  # SFT teacher forcing: curated memory
    ("cot", "memory", None, COT),  # SFT teacher forcing: curated CoT
    ("ours", "memory", OWN, ["a", None, "c"]),  # rollout: its own entries, failed slot kept
    ("cot", "memory", OWN, ["a", None, "c"]),
    ("reference", "memory", None, MEM),
    ("reference", "memory", OWN, MEM),  # reference ignores what the rollout wrote
    ("reference", "cot", None, COT),  # CoT-as-memory with curated CoT (was ignored by the old SFT copy)
    ("reference", "cot", OWN, COT),
])
def test_every_mode(mode, kind, own, expect):
    assert prompt_memory(spec(mode, kind=kind), make_clip(), 3, own) == expect


def test_window_keeps_the_newest_and_their_ages():
    clip = make_clip()
    assert prompt_memory(spec("ours", 2), clip, 3) == MEM[1:]
    assert prompt_memory(spec("ours", 2), clip, 3, OWN) == [None, "c"]
    assert prompt_memory(spec("reference", 1, "cot"), clip, 3) == ["cot at 23"]
    assert prompt_memory(spec("ours", 0), clip, 3) == []
    assert prompt_memory(spec("ours", 5), clip, 0) == []
    n = len(clip.keyframes)
    assert prompt_memory(spec("ours", 50), clip, n) == [kf.memory for kf in clip.keyframes]  # the VQA prompt
    # the rendered block: newest first, the empty slot keeps its age
    assert render_memory_block(prompt_memory(spec("ours", 50), clip, 3, OWN)) == "[-0.4s] c\n[-1.2s] a"


def test_prompts_carry_exactly_that_memory():
    clip = make_clip()
    fr = ClipFrames(clip)
    p = driving_prompt(spec("reference", 2, "cot"), clip, fr, 3, prompt_memory(spec("reference", 2, "cot"), clip, 3))
    assert "Memory:\n[-0.4s] cot at 23\n[-0.8s] cot at 19\nDrive." in p.text and "memory at" not in p.text
    q = vqa_prompt(spec("reference", 50, "cot"), clip, fr, prompt_memory(spec("reference", 50, "cot"), clip, len(clip.keyframes)))
    assert q.text.count("] cot at ") == len(clip.keyframes)


def test_sft_samples_use_it_for_reference_cot():
    from admemo.training.samples import clip_samples
    clip = make_clip()
    s = clip_samples(spec("reference", 50, "cot"), clip, c1=1.0, frames=ClipFrames(clip))
    drive = [x for x in s if x.kind == "driving"]
    assert "[-0.4s] cot at 15" in drive[1].prompt.text and "memory at" not in drive[1].prompt.text
    vqa = [x for x in s if x.kind == "vqa"][0]
    assert vqa.prompt.text.count("] cot at ") == len(clip.keyframes)


def test_bad_calls_are_named():
    clip = make_clip()
    with pytest.raises(ValueError, match="own entries"):
        prompt_memory(spec("ours"), clip, 3, ["a"])
    with pytest.raises(ValueError, match="outside"):
        prompt_memory(spec("ours"), clip, len(clip.keyframes) + 1)
    with pytest.raises(ValueError, match="curated"):
        prompt_memory(spec("reference"), None, 2, ["a", "b"])
    assert prompt_memory(spec("ours"), None, 2, ["a", "b", "c"]) == ["a", "b"]  # the streaming agent: no clip


def test_written_entry():
    assert written_entry(spec("cot"), "the cot", "the memory") == "the cot"
    assert written_entry(spec("ours"), "the cot", "the memory") == "the memory"
    assert written_entry(spec("ours"), "the cot", None) is None  # an empty slot
