"""Training curves: EMA, integer steps, units on the axes, and ``plot-training --keys``."""

from __future__ import annotations

import matplotlib.figure
import numpy as np
import pytest
import tyro

from admemo.viz.curves import PlotTrainingCmd, ema, plot_runs


def _run(tmp_path, name, cols, n=7):
    d = tmp_path / name
    d.mkdir()
    rng = np.random.default_rng(len(name))
    rows = ["step," + ",".join(cols)] + [",".join([str(s + 1)] + [f"{rng.normal():.4f}" for _ in cols]) for s in range(n)]
    (d / "metrics.csv").write_text("\n".join(rows) + "\n")
    return d


@pytest.fixture
def saved(monkeypatch):
    figs = []
    orig = matplotlib.figure.Figure.savefig

    def rec(self, *a, **k):
        figs.append(self)
        return orig(self, *a, **k)
    monkeypatch.setattr(matplotlib.figure.Figure, "savefig", rec)
    return figs


def test_ema_matches_hand_computation():
    x = np.array([np.nan, 1.0, 2.0, np.nan, 5.0])
    m1 = 1.0
    m2 = 0.3 * 2 + 0.7 * m1
    m4 = 0.3 * 5 + 0.7 * m2
    np.testing.assert_allclose(ema(x), [np.nan, m1, m2, m2, m4])


def test_keys_select_the_plotted_series(tmp_path, saved):
    rl = ("reward", "l2", "vqa_acc", "decode_rate", "kl", "loss")
    a, b = _run(tmp_path, "a", rl), _run(tmp_path, "bb", rl)
    cmd = tyro.cli(PlotTrainingCmd, args=[str(a), str(b), "--keys", "kl", "l2", "--out", str(tmp_path / "c.png")])
    assert cmd.keys == ("kl", "l2")
    cmd.run()
    fig = saved[-1]
    assert [ax.get_title() for ax in fig.axes] == ["k3 KL to the SFT policy", "ADE of decoded trajectories"]
    kl = fig.axes[0]
    assert kl.get_ylabel() == "KL (nats / token)" and kl.get_xlabel() == "RL step"
    ys = [ln.get_ydata() for ln in kl.get_lines()]
    assert len(ys) == 4  # raw + EMA for each of the two runs
    want = np.loadtxt(a / "metrics.csv", delimiter=",", skiprows=1)[:, 1 + rl.index("kl")]
    np.testing.assert_allclose(ys[0], want)
    fig.canvas.draw()
    ticks = [t for t in kl.get_xticks() if kl.get_xlim()[0] <= t <= kl.get_xlim()[1]]
    assert ticks and all(float(t).is_integer() for t in ticks)
    assert (tmp_path / "c.png").stat().st_size > 5_000


def test_defaults_by_run_kind_and_unknown_key(tmp_path, saved):
    sft = _run(tmp_path, "sft", ("loss", "grad_norm", "nll_driving", "nll_vqa", "lr"))
    PlotTrainingCmd(run_dirs=[sft]).run()
    assert [ax.get_xlabel() for ax in saved[-1].axes] == ["SFT step"] * 4
    assert (sft / "curves.png").exists()
    with pytest.raises(KeyError, match="rewrd"):
        plot_runs({"sft": sft}, tmp_path / "x.png", keys=("rewrd",))


def test_a_one_step_run_gets_one_integer_tick_and_visible_points(tmp_path, saved):
    d = _run(tmp_path, "one", ("reward", "l2", "vqa_acc", "decode_rate"), n=1)
    PlotTrainingCmd(run_dirs=[d]).run()
    ax = saved[-1].axes[0]
    assert list(ax.get_xticks()) == [1.0]
    assert any(ln.get_marker() == "o" for ln in ax.get_lines())


def test_memory_horizon_plot_has_units_and_the_values(tmp_path, saved):
    from admemo.viz.curves import plot_memory_horizon

    rows = {"ours": [{"min_ade": 1.0, "go_sr": 0.2}, {"min_ade": 0.5, "go_sr": 0.4}],
            "cot": [{"min_ade": 2.0, "go_sr": 0.1}, {"min_ade": 1.5}]}
    plot_memory_horizon(rows, [10, 30], tmp_path / "h.png", keys=("min_ade", "go_sr"))
    ade, go = saved[-1].axes
    assert ade.get_ylabel() == "minADE (m)" and go.get_ylabel() == "Go SR (fraction)"
    assert ade.get_xlabel().startswith("memory horizon T")
    assert [list(ln.get_ydata()) for ln in ade.get_lines()] == [[1.0, 0.5], [2.0, 1.5]]
    assert np.isnan(go.get_lines()[1].get_ydata()[1])  # a missing metric is a gap, not a zero
    assert [t.get_text() for t in ade.get_legend().get_texts()] == ["AD-Memo", "CoT as memory"]
    with pytest.raises(ValueError, match="horizons"):
        plot_memory_horizon(rows, [10, 30, 50], tmp_path / "x.png")


def test_bad_run_dirs_are_named_errors(tmp_path):
    from admemo.errors import AdmemoError, MissingFileError
    from admemo.viz.curves import read_metrics

    with pytest.raises(MissingFileError, match="no metrics.csv"):
        read_metrics(tmp_path / "nope")
    d = tmp_path / "bad"
    d.mkdir()
    (d / "metrics.csv").write_text("step,loss\n1,0.5\n2,oops\n")
    with pytest.raises(AdmemoError, match=r"bad/metrics.csv: non-numeric column\(s\) \['loss'\]"):
        read_metrics(d)
