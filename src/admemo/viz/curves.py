"""Training curves with EMA (Fig. 12-13) and ``admemo plot-training RUN_DIR...``.

``metrics.csv`` (one row per optimiser step, written by ``MetricLogger``) is read with pandas; the
smoothed curve is pandas' exponentially weighted mean with ``alpha = 0.3`` and no bias correction
(``adjust=False``: m_0 = x_0, m_t = alpha x_t + (1 - alpha) m_{t-1}); NaN samples are skipped and
hold the previous value. The raw curve is drawn faintly under it. Steps are integers on the x axis.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import tyro

from admemo.errors import AdmemoError, MissingFileError, NotFoundError

RL_KEYS = ("reward", "l2", "vqa_acc", "decode_rate")
"""Default panels for an RL run (its metrics.csv has a ``reward`` column)."""
SFT_KEYS = ("loss", "grad_norm", "nll_driving", "nll_vqa")
"""Default panels for an SFT run."""
EMA_ALPHA = 0.3

LABELS = {
    "reward": ("mean driving reward", "max(-0.2 ADE / m, -1)"), "l2": ("ADE of decoded trajectories", "ADE (m)"),
    "vqa_acc": ("MCQ accuracy", "accuracy (fraction)"), "decode_rate": ("decode success rate", "rate (fraction)"),
    "loss": ("training loss", "loss (per token)"), "nll_driving": ("driving NLL", "NLL (nats / token)"),
    "nll_vqa": ("VQA NLL", "NLL (nats / token)"), "grad_norm": ("gradient norm (before clipping)", "L2 norm (-)"),
    "kl": ("k3 KL to the SFT policy", "KL (nats / token)"), "clip_frac": ("PPO clip fraction", "fraction of tokens"),
    "lr": ("learning rate", "lr (-)"), "tokens_per_s": ("throughput", "tokens / s"),
    "rollouts_per_s": ("rollout throughput", "rollouts / s"), "step_s": ("time per step", "s"),
}
"""key -> (panel title, y-axis label with unit); other keys are drawn with the key as title."""


def read_metrics(run_dir: Path) -> dict[str, np.ndarray]:
    """Columns of ``run_dir/metrics.csv`` as float arrays (empty dict for a header-only file)."""
    import pandas as pd
    path = Path(run_dir) / "metrics.csv"
    if not path.exists():
        raise MissingFileError(f"{path}: no metrics.csv (is {run_dir} a training run directory?)")
    try:
        df = pd.read_csv(path)
    except (pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError) as e:
        raise AdmemoError(f"{path}: not a readable metrics CSV ({e})") from e
    if "step" not in df.columns:
        raise AdmemoError(f"{path}: no 'step' column (columns: {list(df.columns)})")
    bad = [k for k in df.columns if not pd.api.types.is_numeric_dtype(df[k])]
    if bad:
        raise AdmemoError(f"{path}: non-numeric column(s) {bad}")
    return {k: df[k].to_numpy(np.float64) for k in df.columns} if len(df) else {}


def ema(x: np.ndarray, alpha: float = EMA_ALPHA) -> np.ndarray:
    """Exponential moving average (same length as ``x``); NaN entries keep the previous value."""
    import pandas as pd
    return pd.Series(np.asarray(x, np.float64)).ewm(alpha=alpha, adjust=False, ignore_na=True).mean().to_numpy()


def plot_runs(runs: dict[str, Path], out: Path, keys=RL_KEYS, xlabel: str = "RL step") -> Path:
    """One panel per key, one colour per run (raw faint, EMA solid); keys no run has are an error."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import MaxNLocator

    keys = tuple(keys)
    if not keys:
        raise AdmemoError("plot-training: no keys to plot")
    data = {name: read_metrics(d) for name, d in runs.items()}
    have = set().union(*(m.keys() for m in data.values())) if data else set()
    missing = [k for k in keys if k not in have]
    if missing:
        raise NotFoundError(f"no run has column(s) {missing} in metrics.csv; available: {sorted(have - {'step'})}")
    fig, axes = plt.subplots(1, len(keys), figsize=(3.3 * len(keys), 2.9), squeeze=False)
    axes = axes[0]
    steps = np.unique(np.concatenate([m["step"] for m in data.values() if "step" in m] or [np.zeros(0)]))
    few = len(steps) <= 20  # mark the points, or a run of one or two steps draws nothing visible
    for i, (name, m) in enumerate(data.items()):
        for ax, k in zip(axes, keys):
            if k in m:
                ax.plot(m["step"], m[k], color=f"C{i}", alpha=0.3, lw=1)
                ax.plot(m["step"], ema(m[k]), color=f"C{i}", label=name, lw=1.6, marker="o" if few else None, ms=3)
    for ax, k in zip(axes, keys):
        title, ylabel = LABELS.get(k, (k, k))
        ax.set(title=title, xlabel=xlabel, ylabel=ylabel)
        if len(steps) and steps.max() - steps.min() < 4:  # too short for a locator: one tick per step
            ax.set_xticks(steps)
            ax.set_xlim(steps.min() - 0.5, steps.max() + 0.5)
        else:
            ax.xaxis.set_major_locator(MaxNLocator(integer=True))
        if not any(k in m and np.isfinite(m[k]).any() for m in data.values()):
            ax.text(0.5, 0.5, f"no finite values of {k!r}", transform=ax.transAxes, ha="center", va="center",
                    fontsize=8, color="0.4")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7, title=f"EMA (alpha {EMA_ALPHA}); faint: raw", title_fontsize=6)
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return Path(out)


@dataclass
class PlotTrainingCmd:
    """Draw the RL (or SFT) curves of one or more run directories with EMA."""

    run_dirs: tyro.conf.Positional[list[Path]]
    """Run directories (each with a metrics.csv)."""
    out: Path | None = None
    """Output PNG (default: RUN_DIR/curves.png of the first run)."""
    keys: tuple[str, ...] | None = None
    """metrics.csv columns to plot, one panel each (default: reward l2 vqa_acc decode_rate for RL runs,
    loss grad_norm nll_driving nll_vqa for SFT runs)."""
    seed: int = 0
    """Accepted so that every command takes --seed; plotting draws nothing at random."""

    def run(self) -> Path:
        out = self.out or self.run_dirs[0] / "curves.png"
        rl = "reward" in read_metrics(self.run_dirs[0])
        keys = self.keys if self.keys else (RL_KEYS if rl else SFT_KEYS)
        plot_runs({d.name: d for d in self.run_dirs}, out, keys, xlabel="RL step" if rl else "SFT step")
        print(f"wrote {out}")
        return out


METRIC_LABELS = {
    "min_ade": "minADE (m)", "avg_ade": "Avg. ADE (m)", "ml_ade": "ML ADE (m)", "min_fde": "minFDE (m)",
    "avg_fde": "Avg. FDE (m)", "ml_fde": "ML FDE (m)", "stop_sr": "Stop SR (fraction)", "go_sr": "Go SR (fraction)",
    "roll": "Roll (fraction)", "delta_pos": "Δpos (m)", "delta_dur": "Δdur (s)", "corner": "corner distance (m)",
    "mcq_acc": "MCQ accuracy (fraction)", "decode_rate": "decode success (fraction)",
    "memory_fidelity": "memory fidelity (fraction)", "reader_acc_own": "reader accuracy, own memory (fraction)",
}
"""Evaluation metric key -> y-axis label with unit (App. B.1 metrics, memory metrics)."""


def plot_memory_horizon(rows_by_mode: dict[str, list[dict]], horizons, out: Path,
                        keys=("min_ade", "avg_ade", "go_sr", "mcq_acc")) -> Path:
    """Metrics against the memory horizon T (App. E): one panel per key, one line per memory mode.

    rows_by_mode: mode ("ours", "cot", ...) -> one metrics dict per entry of ``horizons`` (T, keyframes).
    """
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = {"ours": "AD-Memo", "cot": "CoT as memory", "none": "no memory", "reference": "reference memory"}
    horizons = list(horizons)
    fig, axes = plt.subplots(1, len(keys), figsize=(3.3 * len(keys), 2.9), squeeze=False)
    axes = axes[0]
    for mode, rows in rows_by_mode.items():
        if len(rows) != len(horizons):
            raise ValueError(f"memory mode {mode!r}: {len(rows)} results for {len(horizons)} horizons {horizons}")
        for ax, k in zip(axes, keys):
            ax.plot(horizons, [r.get(k, np.nan) for r in rows], marker="o", label=names.get(mode, mode))
    for ax, k in zip(axes, keys):
        label = METRIC_LABELS.get(k, k)
        ax.set(title=label.split(" (")[0], xlabel="memory horizon T (keyframes)", ylabel=label)
        ax.set_xticks(horizons)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return Path(out)
