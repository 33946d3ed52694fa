"""`admemo portability` on the embedded world: plumbing and the rule-reader rows, checked by hand."""

import json

import numpy as np

from admemo.agent.memory import prompt_memory
from admemo.agent.spec import AgentSpec
from admemo.eval.memory import read_answer
from admemo.portability.experiment import PortabilityConfig, clip_memories, train_text_answerer
from admemo.schema import read_clips


def test_portability_rows_and_paired_ci(tiny_data, tmp_path):
    cfg = PortabilityConfig(data=tiny_data, out=tmp_path / "p", train_steps=2, tiny=dict(hidden_size=32, num_layers=1,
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
