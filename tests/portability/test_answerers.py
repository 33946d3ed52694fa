"""Answerers behind one interface: letter extraction, the rule reader, the text answerer and a tiny HF VLM."""

import numpy as np
import pytest

from admemo.portability.answerers import (Answer, HFAnswerer, RuleReader, TextAnswerer, answer_prompt, extract_letter,
                                         reply_letter)
from admemo.schema import read_clips


@pytest.mark.parametrize("text,n,want", [
    ("B", 3, "B"), ("(C) the left car", 3, "C"), ("B. left car", 3, "B"), ("**A**", 2, "A"),
    ("I think the answer is C.", 3, "C"), ("Answer: B", 3, "B"), ("the answer is a car", 3, None), ("The answer is A... no, the answer is B", 3, "B"),
    ("Option D", 3, None),  # beyond the options
    ("I would say A", 3, "A"),  # one standalone valid letter ("I" the pronoun is not one)
    ("A or B", 3, None), ("no idea", 3, None), ("", 3, None), (None, 3, None),
])
def test_extract_letter(text, n, want):
    assert extract_letter(text, n) == want


def test_answer_prompt_renders_memory_like_the_agent():
    p = answer_prompt(["ego waits", None, "left car arrives"], "Who first?", ("ego", "left car"))
    assert "[-0.4s] left car arrives\n[-1.2s] ego waits" in p and "Options: A. ego B. left car" in p
    assert "Memory" not in answer_prompt(None, "Who first?", ("ego", "left car"))
    assert "(empty)" in answer_prompt([], "Q", None) and "one short sentence" in answer_prompt([], "Q", None)


def test_waymoqa_prompt_style():
    p = answer_prompt(["ego waits", "bus passes"], "What next?", ["A. stop", "B. go"], style="waymoqa")
    assert p == ("Memory written earlier in this drive by the driving agent (newest first):\n[-0.4s] bus passes\n"
                 "[-0.8s] ego waits\n\nQuestion:\nWhat next?\n\nOptions:\nA. stop\nB. go\n\nAnswer with A/B/C/D only.")
    assert answer_prompt(None, "Q?", ["x", "y"], style="waymoqa").startswith("Question:\nQ?")
    assert [reply_letter(r, 2, "waymoqa") for r in ("b", "2", "A or B", "none")] == ["B", "B", "A", None]
    assert [reply_letter(r, 2) for r in ("b", "2", "A or B")] == [None, None, None]  # admemo's own rule differs
    with pytest.raises(ValueError, match="prompt style"):
        answer_prompt(None, "Q", ["x"], style="lingo")


def test_rule_reader_answers_from_memory_only(tiny_data):
    from admemo.agent.memory import prompt_memory
    from admemo.agent.spec import AgentSpec
    clips = [c for c in read_clips(tiny_data / "test.parquet")] + [c for c in read_clips(tiny_data / "sft.parquet")]
    spec = AgentSpec.for_bins(16, 8, 5).replace(memory_mode="reference", reference_kind="memory")
    r = RuleReader()
    right = 0
    for c in clips:
        mem = prompt_memory(spec, c, len(c.keyframes))
        a = r.answer(None, mem, c.mcq.question, c.mcq.options)
        right += a.index() in c.mcq.correct
        assert r.answer(None, None, c.mcq.question, c.mcq.options).letter is None  # no memory: abstain
    assert right >= len(clips) - 1  # the ceiling on reference memory at T = 50 (H5a measured 1.000 on 300 clips)
    assert "arrival-order" in r.answer(None, ["x"], "What colour?", ("red", "blue")).error


def test_text_answerer_sees_no_image(tiny_model_factory):
    m = tiny_model_factory()
    a = TextAnswerer(m, max_new_tokens=4)
    p = a.prompt(["ego waits", "left car arrives"], "Who first?", ("ego", "left car"))
    assert p.images is None and "<|image|>" not in p.text and "[-0.4s] left car arrives" in p.text
    assert "Memory" not in a.prompt(None, "Who first?", ("ego", "left car")).text
    out = a.answer(np.zeros((1, 8, 8, 3), np.uint8), ["ego waits"], "Who first?", ("ego", "left car"))
    assert isinstance(out, Answer) and (out.letter is None) == (out.error is not None)



def test_text_answerer_scores_replies_as_eval_does(tiny_model_factory, monkeypatch):
    """Hand-made replies: a decision-graph answer counts the option it restates word for word (its letter aside, as
    ``admemo eval`` scores it); an all-way answer counts its letter; a reply with neither is an error."""
    from types import SimpleNamespace
    m = tiny_model_factory()
    graph_q = "What links the scene 2.4 seconds ago with the situation 0.8 seconds ago?"
    graph_opts = ("car ahead brakes; later, car ahead is stopped", "car ahead leads the ego; later, car ahead brakes",
                  "car ahead leads the ego; later, car ahead is stopped")
    allway_opts = ("left car arrives earlier", "ego arrives earlier", "within 0.5 s")
    replies = iter(["<|answer_start|> so: car ahead leads the ego; later, car ahead brakes (B). Answer: A <|answer_end|>",
                    "<|answer_start|> so: ego arrives earlier. Answer: A <|answer_end|>",
                    "<|answer_start|> no idea <|answer_end|>"])
    monkeypatch.setattr(m, "generate", lambda prompts, *a, **k: [SimpleNamespace(text=next(replies)) for _ in prompts])
    a = TextAnswerer(m, max_new_tokens=4)
    got = a.answer_many([(None, ["car ahead brakes"], graph_q, graph_opts), (None, None, "Who first?", allway_opts),
                         (None, None, "Who first?", allway_opts)], batch=1)
    assert (got[0].letter, got[0].text, got[0].error) == ("B", graph_opts[1], None)  # the restated option, not "A"
    assert (got[1].letter, got[1].text) == ("A", allway_opts[0])  # the all-way world: the letter
    assert got[2].letter is None and "no parseable answer" in got[2].error

def test_hf_answerer_on_a_tiny_random_qwen2vl(tmp_path):
    pytest.importorskip("transformers")
    from tests.models.test_hf import tiny_qwen2vl
    m = tiny_qwen2vl()
    d = tmp_path / "vlm"
    m.model.save_pretrained(d)
    m.tokenizer.save_pretrained(d)
    m.image_processor.save_pretrained(d)
    a = HFAnswerer(d, max_new_tokens=3)
    frames = np.full((1, 56, 56, 3), 90, np.uint8)
    out = a.answer(frames, ["left car arrives"], "Who first?", ("ego", "left car"))
    assert isinstance(out, Answer) and out.raw is not None and (out.letter is None) == (out.error is not None)
    free = a.answer(frames[0], None, "What is ahead?", None)
    assert free.letter is None and free.error is None and isinstance(free.text, str)
