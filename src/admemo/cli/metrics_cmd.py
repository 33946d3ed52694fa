"""``admemo metrics PREDICTIONS``: the paper-style table and JSON of a predictions file."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import tyro

from admemo import checks
from admemo.atomic import write_json
from admemo.metrics.core import MetricsConfig
from admemo.metrics.predictions import load_predictions, metrics_from_predictions
from admemo.metrics.table import markdown_table


@dataclass
class MetricsCmd:
    """Compute every metric of App. B.1 from a predictions file (.npz, docs/format.md)."""

    predictions: tyro.conf.Positional[Path]
    """Predictions file (.npz) written by admemo eval or by your own code (docs/format.md)."""
    out: Path | None = None
    """JSON output (default: next to the predictions, <name>.metrics.json)."""
    name: str = "model"
    """Row name in the table."""
    bootstrap: int = 0
    """Bootstrap resamples over clips for 95% CIs (0: none)."""
    seed: int = 0
    """Seed of the bootstrap."""
    metrics: MetricsConfig = field(default_factory=MetricsConfig)
    """Metric thresholds (App. B.1 defaults)."""

    def __post_init__(self):
        checks.at_least(self, 0, "bootstrap")

    def run(self) -> dict:
        d = load_predictions(self.predictions)
        res, cis = metrics_from_predictions(d, self.metrics, self.bootstrap, self.seed)
        print(markdown_table({self.name: res}, cis={self.name: cis} if cis else None))
        out = self.out or self.predictions.with_name(self.predictions.name.removesuffix(".npz") + ".metrics.json")
        write_json(out, {"metrics": res, "ci95": cis})
        print(f"wrote {out}")
        return res
