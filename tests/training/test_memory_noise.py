"""SFT memory noise: the mistakes it puts in prompt memory, and its place in the SFT loop."""

import numpy as np

from admemo.curation.memory import EGO, STATES, parse_memory_entry
from admemo.training.memory_noise import perturb_entries

ENTRIES = ["ego approaches", "ego approaches; left car approaches", "ego almost arrives; left car almost arrives",
           None, "ego arrives; left car arrives", "ego waits; left car waits"]


def _diff(a, b):
    return [i for i, (x, y) in enumerate(zip(a, b)) if x != y]


def test_one_persistent_mistake_from_a_random_entry_on():
    kinds = set()
    for seed in range(200):
        out = perturb_entries(ENTRIES, np.random.default_rng(seed))
        assert len(out) == len(ENTRIES) and out[3] is None  # empty slots stay empty
        changed = _diff(ENTRIES, out)
        assert changed, seed
        later = [i for i in range(changed[0], len(ENTRIES)) if ENTRIES[i] is not None]
        for i in changed:
            ref, new = parse_memory_entry(ENTRIES[i]), parse_memory_entry(out[i])  # still inside the grammar
            assert EGO in new or EGO not in ref or set(ref) - set(new) == set()
            if set(new) < set(ref):
                kinds.add("drop")
                assert set(ref) - set(new) == {"left car"}  # the ego is never dropped
                assert all("left car" not in parse_memory_entry(out[j]) for j in later)  # kept from there on
            elif set(new) > set(ref):
                kinds.add("invent")
                (name,) = set(new) - set(ref)
                assert name != "left car" and all(name in parse_memory_entry(out[j]) for j in later)
            else:
                kinds.add("state")
                moved = [n for n in ref if ref[n] != new[n]]
                assert len(moved) == 1 and abs(STATES.index(ref[moved[0]]) - STATES.index(new[moved[0]])) == 1
                assert changed == [j for j in later if moved[0] in parse_memory_entry(ENTRIES[j]) and
                                   parse_memory_entry(ENTRIES[j])[moved[0]] != parse_memory_entry(out[j])[moved[0]]]
    assert kinds == {"drop", "invent", "state"}


def test_nothing_to_perturb_and_determinism():
    assert perturb_entries([None, None], np.random.default_rng(0)) == [None, None]
    assert perturb_entries([], np.random.default_rng(0)) == []
    a = perturb_entries(ENTRIES, np.random.default_rng(7))
    assert a == perturb_entries(ENTRIES, np.random.default_rng(7)) and ENTRIES[0] == "ego approaches"


def test_sft_noisy_memory_changes_prompts_only(tiny_data):
    from admemo.agent.prompts import ClipFrames
    from admemo.agent.spec import AgentSpec
    from admemo.schema.io import read_clips
    from admemo.training.samples import clip_samples
    from admemo.training.sft import SFTConfig, noisy_memory
    clip = next(iter(read_clips(tiny_data / "sft.parquet")))
    spec = AgentSpec.for_bins(128, 8, 5, "ours", 20)
    fr = ClipFrames(clip)
    batch = clip_samples(spec, clip, 0.0, 10.0, fr)
    cfg = SFTConfig.tiny_preset(data=tiny_data, memory_noise=1.0)
    out = noisy_memory(spec, cfg, 3, batch, [clip] * len(batch), [fr] * len(batch))
    assert [(s.target, s.weight, s.kind) for s in out] == [(s.target, s.weight, s.kind) for s in batch]
    changed = [a.prompt.text != b.prompt.text for a, b in zip(batch, out)]
    drive = [s.kind == "driving" and s.k > 0 for s in batch]
    assert sum(changed) > 0 and all(d for c, d in zip(changed, drive) if c)  # only driving prompts with memory
    assert all(a.prompt.image_key == b.prompt.image_key for a, b in zip(batch, out))
    again = noisy_memory(spec, cfg, 3, batch, [clip] * len(batch), [fr] * len(batch))
    assert [s.prompt.text for s in again] == [s.prompt.text for s in out]  # a function of (seed, step)
    off = noisy_memory(spec, SFTConfig.tiny_preset(data=tiny_data, memory_noise=0.0), 3, batch, [clip] * len(batch),
                       [fr] * len(batch))
    assert [s.prompt.text for s in off] == [s.prompt.text for s in batch]
