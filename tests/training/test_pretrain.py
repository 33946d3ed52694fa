"""Text-only pretraining (admemo train text): generated samples, determinism, resume, SFT --init."""

import numpy as np
import torch

from admemo.blocks import build
from admemo.agent.grammar import IMAGE, parse_answer
from admemo.curation.allway import question_vehicles
from admemo.curation.memory import arrival_ages, parse_memory_entry
from admemo.eval.memory import read_answer
from admemo.training.pretrain import (PretrainConfig, batch_for_step, draw_episode, drive_text_sample, text_spec,
                                      vqa_text_sample)

TINY = dict(hidden_size=32, num_layers=1, num_heads=2, intermediate_size=64)


def _cfg(tmp_path, **kw):
    base = dict(out=tmp_path / "text", steps=4, batch_size=3, warmup_steps=1, keyframes=(4, 8), corpus_episodes=60,
                eval_questions=4, save_every=2, tiny=TINY)
    base.update(kw)
    return build(PretrainConfig, **base)


def test_episodes_are_answerable_from_their_memory():
    """Every generated question follows from its memory: the rule-based reader (curation's parser) gets it
    right, the rationale cites exactly the ages the prompt stamps on the 'arrives' entries."""
    rng = np.random.default_rng(0)
    n_two = 0
    for _ in range(200):
        ep = draw_episode(rng, (4, 20), 0.7, 0.5)
        for e in ep.entries:
            parse_memory_entry(e, strict=True)  # inside the one grammar
        assert read_answer(ep.entries, ep.mcq, strict=True) in ep.mcq.correct
        ages = arrival_ages(ep.entries)
        for name in question_vehicles(ep.mcq.question):
            assert f"[-{ages[name]:.1f}s] {name} arrives" in ep.mcq.rationale
        n_two += len(ep.mcq.options) == 3
    assert 100 < n_two < 190  # about 70% two-car questions


def test_samples_are_the_sft_vqa_format(tmp_path):
    from admemo.agent.spec import AgentSpec
    cfg = _cfg(tmp_path)
    spec = AgentSpec.for_bins(128, 8, 5, "reference", cfg.window)
    ep = draw_episode(np.random.default_rng(1), (6, 6), 1.0, 0.0)
    prompt, target = vqa_text_sample(spec, ep)
    assert prompt.images is None and IMAGE not in prompt.text
    assert prompt.text.startswith("\nMemory:\n[-0.4s] ") and f"Question: {ep.mcq.question}\nOptions: A. " in prompt.text
    p = parse_answer(target, len(ep.mcq.options))
    assert p.ok("answer") and ord(p.answer) - 65 == ep.mcq.correct[0]
    assert "Thus" not in target and p.rationale == ep.mcq.rationale.split(" Thus,")[0]


def test_batches_are_deterministic_and_follow_the_curriculum(tmp_path):
    from admemo.agent.spec import AgentSpec
    cfg = _cfg(tmp_path, steps=10, curriculum=0.5, short_keyframes=3, batch_size=8, keyframes=(9, 12))
    spec = AgentSpec.for_bins(128, 8, 5, "reference", cfg.window)
    a, b = batch_for_step(cfg, spec, 3), batch_for_step(cfg, spec, 3)
    assert [(p.text, t) for p, t in a] == [(p.text, t) for p, t in b]
    assert [p.text for p, _ in a] != [p.text for p, _ in batch_for_step(cfg, spec, 4)]
    for step, (lo, hi) in ((4, (1, 3)), (5, (9, 12))):  # steps < 0.5 * 10 are short two-car episodes
        for p, _ in batch_for_step(cfg, spec, step):
            n = p.text.count("\n[-")  # memory lines (every entry has the ego)
            assert lo <= n <= hi, (step, n)
            if step == 4:  # curriculum: two-car questions, ego + one other vehicle only
                assert "Which arrives at the crossing earlier" in p.text
                assert {n for e in p.text.split("Question:")[0].splitlines()[2:] for n in
                        parse_memory_entry(e.split("] ", 1)[1])} <= {"ego"} | set(question_vehicles(p.text.split("Question: ")[1]))


def test_pretrain_resumes_exactly_and_sft_starts_from_it(tmp_path, tiny_data):
    from admemo.models.loading import load_policy
    from admemo.training.sft import SFTConfig
    full = _cfg(tmp_path / "a", corpus_episodes=150).run()
    _cfg(tmp_path / "b", corpus_episodes=150, stop_after=2).run()
    resumed = _cfg(tmp_path / "b", corpus_episodes=150, resume=True).run()
    m1, m2 = load_policy(full), load_policy(resumed)
    for (k, v), (_, w) in zip(m1.state_dict().items(), m2.state_dict().items()):
        assert torch.equal(v, w), k
    assert (tmp_path / "a" / "text" / "pretrain_report.json").exists()
    assert text_spec(m1, 30).memory_mode == "reference"
    # SFT starts from it: same tokenizer, every word of the SFT text is a whole piece (no character soup)
    out = SFTConfig.tiny_preset(data=tiny_data, out=tmp_path / "sft", init=full, max_steps=1, batch_size=4,
                                max_clips=2).run()
    sft = load_policy(out)
    vocab = sft.codec.tok.get_vocab()
    assert vocab == m1.codec.tok.get_vocab()
    from admemo.schema.io import read_clips
    pieces = {p for c in read_clips(tiny_data / "sft.parquet") for kf in c.keyframes for t in (kf.cot, kf.memory)
              for p, _ in sft.codec.tok.pre_tokenizer.pre_tokenize_str(" " + t)}
    assert pieces and {p for p in pieces if p not in vocab} == set()
    assert sft.train_history[0]["stage"] == "text" and sft.train_history[-1]["stage"] == "sft"


def test_memory_writing_samples_are_the_driving_format(tmp_path):
    """Text-only memory writing: the driving prompt's memory block of keyframes 0..k-1 and the SFT driving
    target's CoT + memory of keyframe k (no trajectory); batches hold round(share * batch) of them first."""
    from admemo.agent.grammar import COT_START, MEM_END, TRAJ_START, parse_driving
    from admemo.agent.spec import AgentSpec
    spec = AgentSpec.for_bins(128, 8, 5, "reference", 20)
    ep = draw_episode(np.random.default_rng(2), (8, 8), 1.0, 0.0)
    prompt, target = drive_text_sample(spec, ep, 5)
    assert prompt.images is None and prompt.text.endswith("\nDrive.\n")
    lines = prompt.text.split("Memory:\n")[1].split("\nDrive.")[0].splitlines()
    assert lines == [f"[-{0.4 * (i + 1):.1f}s] {e}" for i, e in enumerate(reversed(ep.entries[:5]))]
    assert target.startswith(COT_START) and target.endswith(MEM_END) and TRAJ_START not in target
    p = parse_driving(target + "<|traj_future_start|> <|traj_future_end|>", 0, 1)
    assert p.memory == ep.entries[5] and p.cot == ep.cots[5]
    first, _ = drive_text_sample(spec, ep, 0)
    assert "[-" not in first.text  # keyframe 0: an empty memory block
    cfg = _cfg(tmp_path, batch_size=8, memory_writing=0.25)
    kinds = ["Drive." in p.text for p, _ in batch_for_step(cfg, spec, 0)]
    assert kinds == [True, True] + [False] * 6
    assert not any("Drive." in p.text for p, _ in batch_for_step(_cfg(tmp_path, batch_size=8), spec, 0))


def test_writing_fidelity_counts_like_eval(tmp_path):
    """The pretraining report's writing fidelity: a model that writes nothing parseable scores 0; the copy rule
    is computed from the episodes alone."""
    from admemo.eval.memory import entry_fidelity
    from admemo.models.base import Sample
    from admemo.training.pretrain import writing_fidelity

    class Echo:  # writes the reference entry of the last keyframe for even episodes, garbage for odd ones
        def __init__(self, eps):
            self.eps, self.i = eps, 0

        def generate(self, prompts, *a):
            out = []
            for _ in prompts:
                e = self.eps[self.i]
                self.i += 1
                out.append(Sample([], [], f"<|cot_start|> x <|cot_end|><|mem_start|> {e.entries[-1]} <|mem_end|>"
                                  if self.i % 2 else "nonsense"))
            return out

    from admemo.agent.spec import AgentSpec
    spec = AgentSpec.for_bins(128, 8, 5, "reference", 20)
    rng = np.random.default_rng(3)
    eps = [draw_episode(rng, (4, 10), 1.0, 0.0) for _ in range(6)]
    r = writing_fidelity(Echo(eps), spec, eps, batch=4)
    n = [len(parse_memory_entry(e.entries[-1])) for e in eps]
    assert r["memory_exact"] == 0.5 and abs(r["memory_fidelity"] - sum(n[0::2]) / sum(n)) < 1e-12
    cf = [entry_fidelity(e.entries[-2], e.entries[-1]) for e in eps]
    assert abs(r["copy_memory_fidelity"] - sum(f.state_match for f in cf) / sum(f.states for f in cf)) < 1e-12
