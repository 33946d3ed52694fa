import numpy as np
import torch

from admemo.agent.grammar import SPECIAL_TOKENS, render_answer, render_driving
from admemo.models.base import Sample
from admemo.rollout.engine import naive_rollouts, run_rollouts
from admemo.schema import read_clips
from admemo.training.rl.core import BLOCK_MEM, BLOCK_TRAJ, BLOCK_VQA
from admemo.training.sft import spec_for


class ScriptedPolicy:
    """Writes a random memory id per call, so rollouts' memories differ; answers 'A'."""

    def __init__(self, n_tokens, seed=0, order="cot-mem-traj"):
        self.n_tokens, self.rng, self.config, self.order = n_tokens, np.random.default_rng(seed), None, order
        self.stops = []
        self.vocab = {t: i for i, t in enumerate(SPECIAL_TOKENS)}

    def encode_response(self, text):
        return [self.vocab[text]] if text in self.vocab else [99]

    def generate(self, prompts, temperature, top_p, max_new_tokens, stop_text, generator):
        out = []
        self.stops.append(tuple(stop_text))
        for p in prompts:
            if "Question:" in p.text:
                text = render_answer("r", "A")
            else:
                text = render_driving("c", f"note {self.rng.integers(1000)}", [64] * self.n_tokens, self.order)
            out.append(Sample([self.vocab["<|traj_future_start|>"], 1, self.vocab["<|traj_future_end|>"]], [-1.0] * 3, text))
        return out


def test_memories_are_per_rollout(tiny_data):
    from admemo.agent.prompts import AgentSpec
    clip = next(read_clips(tiny_data / "test.parquet"))
    spec = AgentSpec.for_bins(128, 8, 5, "ours", 30)
    res = run_rollouts(ScriptedPolicy(spec.action_space.n_tokens), spec, [clip], 3)
    own = {}
    for r in res.records:
        if r.step == 3:
            own[r.rollout] = r.prompt.text
    assert len(set(own.values())) == 3  # each rollout is conditioned on its own memory history
    assert all(text.count("] note ") == 3 for text in own.values())  # the three notes it wrote, newest first
    assert all(r.traj_xy is not None and r.traj_xy.shape == (64, 2) for r in res.records if r.step >= 0)
    assert [r.answer for r in res.records if r.step < 0] == [0, 0, 0]


def test_the_entry_after_the_trajectory_is_read_back_and_stops_generation(tiny_data):
    from admemo.agent.grammar import MEM_END, TRAJ_END
    from admemo.agent.prompts import AgentSpec
    clip = next(read_clips(tiny_data / "test.parquet"))
    spec = AgentSpec.for_bins(128, 8, 5, "ours", 30, response_order="cot-traj-mem")
    pol = ScriptedPolicy(spec.action_space.n_tokens, order="cot-traj-mem")
    res = run_rollouts(pol, spec, [clip], 2)
    n = len(clip.keyframes)
    assert pol.stops[:n] == [(MEM_END,)] * n  # a driving response of this order ends with the entry
    last = [r for r in res.records if r.step == n - 1]
    assert all(r.prompt.text.count("] note ") == n - 1 for r in last)  # every entry it wrote came back
    assert all(r.traj_xy is not None and r.memory.startswith("note ") for r in res.records if r.step >= 0)
    paper = ScriptedPolicy(spec.action_space.n_tokens)
    run_rollouts(paper, spec.replace(response_order="cot-mem-traj"), [clip], 1)
    assert paper.stops[0] == (TRAJ_END,)


def test_k_rollouts_with_their_own_memories(tiny_model_factory, tiny_data):
    m = tiny_model_factory()
    clips = list(read_clips(tiny_data / "test.parquet"))
    spec = spec_for(m, "ours", 30)
    res = run_rollouts(m, spec, clips, 3, generator=torch.Generator().manual_seed(0), max_new_tokens=12)
    n = sum(len(c.keyframes) for c in clips)
    assert len(res.records) == 3 * n + 3 * len(clips)
    step1 = [r for r in res.records if r.clip == 0 and r.step == 2]
    assert len({r.prompt.image_key for r in step1}) == 1  # the K rollouts share the replayed frames
    vqa = [r for r in res.records if r.step < 0]
    assert all(set(r.blocks) == {BLOCK_VQA} for r in vqa)
    assert all(set(r.blocks) <= {BLOCK_MEM, BLOCK_TRAJ} for r in res.records if r.step >= 0)
    rd, rv = res.rewards(0)
    assert rd.shape == (3, len(clips[0].keyframes)) and ((rd >= -1) & (rd <= 0)).all()


def test_memory_modes(tiny_model_factory, tiny_data):
    m = tiny_model_factory()
    clip = next(read_clips(tiny_data / "test.parquet"))
    ref = run_rollouts(m, spec_for(m, "reference", 30), [clip], 2, max_new_tokens=4, vqa=False)
    p = [r.prompt.text for r in ref.records if r.step == 3]
    assert p[0] == p[1] and clip.keyframes[2].memory in p[0]  # curated memory, newest first
    none = run_rollouts(m, spec_for(m, "none", 30), [clip], 1, max_new_tokens=4, vqa=False)
    assert all("Memory:" not in r.prompt.text for r in none.records)
    # reference CoT (CoT-as-memory fed the curated CoT), window 2: the last two CoTs, newest first, in every rollout
    cot = run_rollouts(m, spec_for(m, "reference", 2, "cot"), [clip], 2, max_new_tokens=4)
    kf = clip.keyframes
    block = f"Memory:\n[-0.4s] {kf[2].cot}\n[-0.8s] {kf[1].cot}\nDrive."
    assert all(block in r.prompt.text for r in cot.records if r.step == 3)
    vqa = [r.prompt.text for r in cot.records if r.step < 0]
    assert len(vqa) == 2 and all(f"[-0.4s] {kf[-1].cot}\n[-0.8s] {kf[-2].cot}\nQuestion:" in t for t in vqa)


def test_batched_equals_naive_when_greedy(tiny_model_factory, tiny_data):
    m = tiny_model_factory()
    clips = list(read_clips(tiny_data / "test.parquet"))
    spec = spec_for(m, "ours", 30)
    a = run_rollouts(m, spec, clips, 2, temperature=0.0, max_new_tokens=10)
    b = naive_rollouts(m, spec, clips, 2, temperature=0.0, max_new_tokens=10)
    key = lambda r: (r.clip, r.rollout, r.step)  # noqa: E731
    ra, rb = sorted(a.records, key=key), sorted(b.records, key=key)
    same = sum(x.ids == y.ids for x, y in zip(ra, rb))
    assert same / len(ra) > 0.9  # left padding changes float rounding only
