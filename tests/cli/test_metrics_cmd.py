import json

import numpy as np

from admemo.cli.main import main
from admemo.metrics.predictions import save_predictions


def test_metrics_command(tmp_path, capsys):
    rng = np.random.default_rng(0)
    gt = np.cumsum(rng.uniform(0, 1, (30, 64, 2)), 1)
    pred = gt[:, None] + rng.normal(0, 1, (30, 6, 64, 2))
    p = save_predictions(tmp_path / "p.npz", pred_xy=pred, gt_xy=gt, logp=rng.normal(size=(30, 6)),
                         clip_index=np.arange(30) // 5, mcq_chosen=np.array([[0] * 6, [1] * 6]),
                         mcq_correct=np.array([[True, False], [True, False]]), decode_ok=np.ones(10, bool))
    assert main(["metrics", str(p), "--bootstrap", "50", "--name", "mine"]) == 0
    out = capsys.readouterr().out
    assert "| mine |" in out and "minADE" in out
    res = json.loads((tmp_path / "p.metrics.json").read_text())
    assert res["metrics"]["mcq_acc"] == 0.5 and res["metrics"]["decode_rate"] == 1.0
    lo, hi = res["ci95"]["avg_ade"]
    assert lo <= res["metrics"]["avg_ade"] <= hi


def test_unknown_command_is_usage_error(capsys):
    assert main(["nope"]) == 2
    err = capsys.readouterr().err
    assert "unknown command 'nope'" in err and "usage" in err
