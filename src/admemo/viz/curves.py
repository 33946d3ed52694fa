"""Training curves with EMA (Fig. 12-13) and ``admemo plot-training RUN_DIR``."""

from __future__ import annotations

import csv
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import tyro


def read_metrics(run_dir: Path) -> dict[str, np.ndarray]:
    with open(Path(run_dir) / "metrics.csv") as f:
        rows = list(csv.DictReader(f))
    return {k: np.array([float(r[k]) for r in rows]) for k in rows[0]} if rows else {}


def ema(x: np.ndarray, alpha: float = 0.3) -> np.ndarray:
    out, m = np.empty_like(x), np.nan
    for i, v in enumerate(x):
        m = v if np.isnan(m) else (m if np.isnan(v) else alpha * v + (1 - alpha) * m)
        out[i] = m
    return out


def plot_runs(runs: dict[str, Path], out: Path, keys=("reward", "l2", "vqa_acc", "decode_rate")) -> Path:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(keys), figsize=(3.2 * len(keys), 2.8))
    for i, (name, d) in enumerate(runs.items()):
        m = read_metrics(d)
        for ax, k in zip(axes, keys):
            if k in m:
                ax.plot(m["step"], m[k], color=f"C{i}", alpha=0.3)
                ax.plot(m["step"], ema(m[k]), color=f"C{i}", label=name)
    for ax, k in zip(axes, keys):
        ax.set(title=k, xlabel="RL step")
    axes[0].legend(fontsize=6)
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


@dataclass
class PlotTrainingCmd:
    """Draw the RL (or SFT) curves of one or more run directories with EMA."""

    run_dirs: tyro.conf.Positional[list[Path]]
    out: Path | None = None
    keys: tuple[str, ...] = ("reward", "l2", "vqa_acc", "decode_rate")
    seed: int = 0

    def run(self) -> Path:
        out = self.out or self.run_dirs[0] / "curves.png"
        keys = self.keys if "reward" in read_metrics(self.run_dirs[0]) else ("loss", "grad_norm", "nll_driving", "nll_vqa")
        plot_runs({d.name: d for d in self.run_dirs}, out, keys)
        print(f"wrote {out}")
        return out
