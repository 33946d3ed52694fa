"""`admemo portability` on the embedded world: plumbing and the rule-reader rows, checked by hand."""

import json

import numpy as np
import pytest

from admemo.blocks import build
from admemo.agent.memory import prompt_memory
from admemo.agent.spec import AgentSpec
from admemo.eval.memory import read_answer
from admemo.portability.experiment import PortabilityConfig, clip_memories, train_text_answerer
from admemo.schema import read_clips


def test_portability_rows_and_paired_ci(tiny_data, tmp_path):
    cfg = build(PortabilityConfig, data=tiny_data, out=tmp_path / "p", train_steps=2, tiny=dict(hidden_size=32, num_layers=1,
                            num_heads=2, intermediate_size=64), n_boot=200, window=30,
                            max_new_tokens=4)
    rep = cfg.run()
    clips = [c for c in read_clips(tiny_data / "test.parquet") if c.mcq is not None]
    spec = AgentSpec.for_bins(16, 8, 5).replace(memory_mode="reference", reference_kind="memory", window=30)
    want = np.mean([read_answer(prompt_memory(spec, c, len(c.keyframes)), c.mcq) in c.mcq.correct for c in clips])
    rule = rep["rows"]["rule"]
    assert rep["clips"] == len(clips) and rule["acc_with"] == want and rule["acc_without"] == 0.0  # no memory: abstains
    assert rule["difference"]["diff"] == want and rule["failed_without"] == 1.0
    lo, hi = rule["difference"]["ci95"]
    assert lo <= want <= hi
    assert set(rep["rows"]) == {"rule", "text"} and rep["text_training"]["steps"] == 2
    back = json.loads((tmp_path / "p" / "portability.json").read_text())
    assert back["rows"]["rule"]["acc_with"] == want
    assert "| rule |" in (tmp_path / "p" / "portability.md").read_text()
    assert (tmp_path / "p" / "text_answerer" / "config.json").exists()


def test_own_memory_written_by_a_model(tiny_data, tiny_model_factory):
    m = tiny_model_factory()
    clip = next(c for c in read_clips(tiny_data / "test.parquet"))
    spec = AgentSpec.for_bins(16, 8, 5).replace(window=5)
    mem = clip_memories([clip], spec, m, max_new_tokens=3)[0]
    assert len(mem) == min(5, len(clip.keyframes))  # the last T entries the model wrote (None: no memory block)
    ref = clip_memories([clip], spec)[0]
    assert ref == [kf.memory for kf in clip.keyframes][-5:]


def test_text_answerer_training_sees_memory_and_no_memory_prompts(tiny_data):
    train = list(read_clips(tiny_data / "sft.parquet"))[:3]
    model, losses = train_text_answerer(train, steps=2, window=10, tiny=dict(hidden_size=32, num_layers=1, num_heads=2,
                                                                             intermediate_size=64), batch_size=2)
    assert len(losses) == 2 and all(np.isfinite(losses)) and model.agent_spec.window == 10


@pytest.fixture(scope="module")
def general_data(tmp_path_factory):
    from admemo.cli.main import main
    out = tmp_path_factory.mktemp("general")
    assert main(["data", "general", "--out", str(out), "--clips", "5", "--shard-size", "5", "--seed", "1"]) == 0
    return out


TINY = dict(hidden_size=32, num_layers=1, num_heads=2, intermediate_size=64)


def test_general_world_merged_and_unmerged_memory_rows(general_data, tmp_path):
    clips = list(read_clips(general_data / "test.parquet"))
    spec = AgentSpec.for_bins(16, 8, 5).replace(window=30)
    un = clip_memories(clips, spec, variant="unmerged")
    assert un == [c.meta["memory_unmerged"][-30:] for c in clips] != clip_memories(clips, spec)
    rep = build(PortabilityConfig, data=general_data, out=tmp_path / "p", train_steps=2, tiny=TINY, n_boot=100,
                            max_new_tokens=4).run()
    assert rep["sources"] == ["reference", "reference, unmerged"] and rep["clips"] == len(clips)
    # general questions: the rule reader is the curation's verifier, which answers every one from the curated memory
    assert set(rep["rows"]) == {"rule", "text"} and rep["rows"]["rule"]["acc_with"] == 1.0
    assert rep["rows"]["rule"]["acc_without"] == 0.0
    x = rep["rows"]["text"]["sources"]["reference, unmerged"]
    assert set(x) == {"acc", "ci95", "failed", "vs_without", "vs_first"}
    assert x["vs_first"]["diff"] == pytest.approx(x["acc"] - rep["rows"]["text"]["acc_with"])
    md = (tmp_path / "p" / "portability.md").read_text()
    assert "| text | reference, unmerged |" in md and "| text | none |" in md and "| rule | reference |" in md
    # a model trained on unmerged memory as one more source: the same saved model twice gives the same memory
    model = tmp_path / "p" / "text_answerer"
    two = build(PortabilityConfig, data=general_data, train_steps=0, text_model=model, memory_model=model,
                            unmerged_model=model, n_boot=50, max_new_tokens=4, no_memory="empty_block").run()
    assert two["sources"] == ["AD-Memo (own)", "AD-Memo trained unmerged (own)", "reference", "reference, unmerged"]
    same = two["rows"]["text"]["sources"]["AD-Memo trained unmerged (own)"]["vs_first"]
    assert same["diff"] == 0.0 and same["ci95"] == [0.0, 0.0]


def test_answerer_reads_both_wordings_in_training(general_data, tiny_data):
    from admemo.curation.graph import with_memory_variant
    from admemo.portability.experiment import answerer_samples
    from admemo.training.sft import spec_for
    gen = list(read_clips(general_data / "sft.parquet"))
    model, _ = train_text_answerer(gen, steps=1, window=10, tiny=TINY, batch_size=2)
    from admemo.portability.answerers import TextAnswerer
    ta, ref = TextAnswerer(model, 10), spec_for(model, "reference", 10, "memory")
    samples = answerer_samples(ta, gen, ref)
    assert len(samples) == 3 * len(gen)  # reference (merged), none, unmerged
    c = gen[0]
    want = ta.prompt(prompt_memory(ref, with_memory_variant(c, "unmerged"), len(c.keyframes)), c.mcq.question, c.mcq.options)
    assert samples[2][0].text == want.text != samples[0][0].text
    allway = [c for c in read_clips(tiny_data / "sft.parquet") if c.mcq is not None][:2]
    assert len(answerer_samples(ta, allway, ref)) == 2 * len(allway)  # one wording only


def test_question_selection_counts_skips(general_data):
    from admemo.errors import AdmemoError
    from admemo.portability.experiment import _questions
    clips = list(read_clips(general_data / "sft.parquet"))
    kept, skipped = _questions(clips, "hard", "sft")
    assert len(kept) + skipped == len(clips) and all(c.meta["question_type"] == "hard" for c in kept)
    assert _questions(clips, None, "sft") == (clips, 0)
    with pytest.raises(AdmemoError, match="sft: no clips with a verified 'lane_change' question"):
        _questions(clips, "lane_change", "sft")


def test_rule_row_is_missing_only_for_questions_it_cannot_read():
    from admemo.curation.graph.questions import MULTI_Q
    from admemo.portability.experiment import _rule_reads
    assert _rule_reads(MULTI_Q)  # a decision-graph question: abstentions count as wrong, the row stays
    assert not _rule_reads("What colour was the sky?")
