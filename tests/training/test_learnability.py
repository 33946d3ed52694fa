import json

from admemo.training.learnability import LearnabilityConfig, vqa_learnability

TINY = dict(hidden_size=32, num_layers=1, num_heads=2, intermediate_size=64)


def test_learnability_mechanics(tiny_data, tmp_path):
    """A few steps on the 10-clip set: both rows trained and answered, paired CI, verdict, json."""
    cfg = LearnabilityConfig(data=tiny_data, out=tmp_path, steps=3, batch_size=4, warmup_steps=1, eval_split="test",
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
