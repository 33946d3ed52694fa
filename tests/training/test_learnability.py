import json

import torch

from admemo.blocks import build
from admemo.training.learnability import LearnabilityConfig, vqa_learnability

TINY = dict(hidden_size=32, num_layers=1, num_heads=2, intermediate_size=64)


def test_learnability_mechanics(tiny_data, tmp_path):
    """A few steps on the 10-clip set: both rows trained and answered, paired CI, verdict, json."""
    cfg = build(LearnabilityConfig, data=tiny_data, out=tmp_path, steps=3, batch_size=4, warmup_steps=1, eval_split="test",
                             max_new_tokens=8, n_boot=200, tiny=TINY)
    r = vqa_learnability(cfg)
    assert set(r["mcq_acc"]) == {"reference", "none"} and r["eval_clips"] == 2
    for m in ("reference", "none"):
        assert 0.0 <= r["mcq_acc"][m] <= 1.0 and r["final_loss"][m] > 0
        lo, hi = r["ci95"][m]
        assert lo <= r["mcq_acc"][m] <= hi
    d = r["difference"]
    assert d["diff"] == r["mcq_acc"]["reference"] - r["mcq_acc"]["none"]
    assert d["ci95"][0] <= d["diff"] <= d["ci95"][1]
    assert r["passed"] == (d["ci95"][0] > 0.0 and r["ci95"]["reference"][0] > r["chance_acc"])
    assert r["verdict"].startswith("PASS" if r["passed"] else "FAIL")
    assert 0.0 < r["chance_acc"] < 1.0
    assert json.loads((tmp_path / "learnability.json").read_text())["passed"] == r["passed"]
    assert 0.0 <= r["reader_acc_reference"] <= 1.0


def test_learnability_starts_both_rows_from_init(tiny_data, tmp_path, monkeypatch):
    """With ``init`` (a text-pretrained model) both trainings start from those weights and that tokenizer."""
    import admemo.training.learnability as L
    from admemo.models.loading import load_policy
    from admemo.training.pretrain import PretrainConfig
    init = build(PretrainConfig, out=tmp_path / "text", steps=2, batch_size=2, warmup_steps=1, keyframes=(4, 6),
                          corpus_episodes=40, eval_questions=0, tiny=TINY).run()
    ref = load_policy(init).state_dict()
    built = []
    real_build = L._build

    def spy(cfg, clips):
        m = real_build(cfg, clips)
        built.append({k: v.clone() for k, v in m.state_dict().items()})
        return m
    monkeypatch.setattr(L, "_build", spy)
    r = vqa_learnability(build(LearnabilityConfig, data=tiny_data, steps=1, batch_size=2, warmup_steps=1, max_new_tokens=4,
                                            n_boot=50, init=init))
    assert len(built) == 2 and r["config"]["init"] == str(init)
    for sd in built:
        assert sd.keys() == ref.keys() and all(torch.equal(sd[k], ref[k]) for k in ref)
