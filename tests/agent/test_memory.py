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


def test_memory_mode_is_its_string_and_says_what_it_implies():
    import json

    from admemo.agent.memory import TRAINED_MODES, MemoryMode
    assert [m.value for m in MemoryMode] == [m.name for m in MemoryMode] == ["none", "cot", "ours", "reference"]
    assert MemoryMode("ours") is MemoryMode.ours and MemoryMode.ours == "ours" and {"ours": 1}[MemoryMode.ours] == 1
    assert f"eval-{MemoryMode.cot}" == "eval-cot" and str(MemoryMode.none) == "none" and "%s" % MemoryMode.ours == "ours"
    assert json.dumps({"m": MemoryMode.reference}) == '{"m": "reference"}'
    table = {m.value: (m.shows_memory, m.writes_memory, m.feeds_own_entries, m.entry_kind, m.entry("c", "m"))
             for m in MemoryMode}
    assert table == {"none": (False, False, False, "memory", "m"), "cot": (True, False, True, "cot", "c"),
                     "ours": (True, True, True, "memory", "m"), "reference": (True, True, False, "memory", "m")}
    assert TRAINED_MODES == (MemoryMode.none, MemoryMode.cot, MemoryMode.ours)
    with pytest.raises(ValueError):
        MemoryMode("own")


def test_spec_holds_the_mode_and_saves_its_string():
    from admemo.agent.memory import MemoryMode
    s = spec("cot")
    assert s.memory_mode is MemoryMode.cot and written_entry(s, "c", "m") == "c"
    d = s.to_dict()
    assert d["memory_mode"] == "cot" and type(d["memory_mode"]) is str
    assert AgentSpec.from_dict(d) == s and s.replace(memory_mode="ours").memory_mode is MemoryMode.ours
    with pytest.raises(ValueError, match="not in"):
        spec("own")


def test_configs_take_the_strings_and_a_saved_config_loads(tmp_path):
    import json
    from pathlib import Path

    from admemo.agent.memory import MemoryMode
    from admemo.checks import ConfigValueError
    from admemo.configfile import config_to_dict, load_config, save_config
    from admemo.eval.evaluate import EvalConfig
    from admemo.training.rl.trainer import RLConfig
    from admemo.training.sft import SFTConfig
    assert SFTConfig(memory_mode="cot").memory_mode is MemoryMode.cot
    m = Path("m")
    assert EvalConfig(m, memory_mode="reference").memory_mode is MemoryMode.reference and EvalConfig(m).memory_mode is None
    with pytest.raises(ConfigValueError, match="memory_mode must be one of 'none', 'cot', 'ours'"):
        RLConfig(init=m, memory_mode="reference")  # an evaluation mode: not trained
    with pytest.raises(ConfigValueError):
        EvalConfig(m, memory_mode="own")
    assert config_to_dict(SFTConfig(memory_mode="none"))["memory_mode"] == "none"
    # a config saved with the plain string (as every saved run has it) loads as the member
    f = tmp_path / "sft_config.json"
    save_config(f, SFTConfig(memory_mode="cot"), command="train sft")
    assert json.loads(f.read_text())["config"]["memory_mode"] == "cot"
    got = load_config(SFTConfig, f)
    assert got == SFTConfig(memory_mode="cot") and got.memory_mode is MemoryMode.cot
    d = json.loads(f.read_text())
    d["config"]["memory_mode"] = "reference"
    f.write_text(json.dumps(d))
    with pytest.raises(Exception, match="reference"):
        load_config(SFTConfig, f)

