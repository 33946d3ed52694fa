"""Dataset statistics of App. D.1 (`admemo data stats`) and the clip picture (`admemo data show`)."""

from __future__ import annotations

import json
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import tyro

from admemo.schema.io import read_clip, read_clips

TIE_S = 0.5


def _order(a: float | None, b: float | None) -> str | None:
    if a is None or b is None:
        return None
    return "simultaneous" if abs(a - b) <= TIE_S else ("earlier" if a < b else "later")


def dataset_stats(data_dir: Path) -> dict:
    clips = [c for split in ("sft", "rl", "test") if (data_dir / f"{split}.parquet").exists()
             for c in read_clips(data_dir / f"{split}.parquet", columns_without_frames=True)]
    n_kf = np.array([len(c.keyframes) for c in clips])
    cowait = np.array([c.meta.get("cowait_s", np.nan) for c in clips])
    n_veh = Counter("2 cars" if len(c.mcq.options) == 3 and c.meta.get("n_paired", 1) == 1 else "3+ cars" for c in clips)
    stop, go = Counter(), Counter()
    for c in clips:
        arr, gos = c.meta["arrivals"], c.meta["goes"]
        for k in arr:
            if k != "ego":
                if (o := _order(arr["ego"], arr[k])) is not None:
                    stop[o] += 1
                if (o := _order(gos["ego"], gos.get(k))) is not None:
                    go[o] += 1
    toks = np.array([len(k.memory.split()) for c in clips for k in c.keyframes])
    frac = lambda cnt: {k: cnt[k] / max(1, sum(cnt.values())) for k in ("earlier", "later", "simultaneous")}  # noqa: E731
    return {"clips": len(clips), "keyframes": int(n_kf.sum()), "keyframes_per_clip_mean": float(n_kf.mean()),
            "questions": dict(n_veh), "share_2car": n_veh["2 cars"] / max(1, len(clips)),
            "cowait_s_mean": float(np.nanmean(cowait)), "cowait_s_median": float(np.nanmedian(cowait)),
            "cowait_ge_5s": float(np.mean(cowait >= 5)), "cowait_ge_10s": float(np.mean(cowait >= 10)),
            "ego_stop_order": frac(stop), "ego_go_order": frac(go), "memory_words_mean": float(toks.mean()),
            "_n_kf": n_kf.tolist(), "_cowait": cowait.tolist()}


@dataclass
class StatsCmd:
    """Print and plot the paper's dataset statistics (App. D.1) of a built dataset."""

    data: tyro.conf.Positional[Path]
    seed: int = 0

    def run(self) -> dict:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        s = dataset_stats(self.data)
        fig, ax = plt.subplots(1, 2, figsize=(9, 3.2))
        ax[0].hist(s["_n_kf"], bins=30, color="tab:blue")
        ax[0].set(title="Number of keyframes", xlabel="keyframes per clip", ylabel="clips")
        ax[1].hist(s["_cowait"], bins=30, color="tab:orange")
        ax[1].set(title="Co-wait time", xlabel="max co-wait with another vehicle (s)")
        fig.tight_layout()
        fig.savefig(self.data / "stats_keyframes_cowait.png", dpi=110)
        plt.close(fig)
        fig, ax = plt.subplots(figsize=(5, 3))
        keys = ["earlier", "later", "simultaneous"]
        x = np.arange(3)
        ax.bar(x - 0.2, [s["ego_stop_order"][k] for k in keys], 0.4, label="stop")
        ax.bar(x + 0.2, [s["ego_go_order"][k] for k in keys], 0.4, label="go")
        ax.set_xticks(x, [f"ego {k}" for k in keys])
        ax.set(title="Stop/go order of the ego vs. other vehicles", ylabel="share of pairs")
        ax.legend()
        fig.tight_layout()
        fig.savefig(self.data / "stats_order_bias.png", dpi=110)
        plt.close(fig)
        pub = {k: v for k, v in s.items() if not k.startswith("_")}
        (self.data / "stats.json").write_text(json.dumps(pub, indent=2))
        print(json.dumps(pub, indent=2))
        return pub


@dataclass
class ShowCmd:
    """Picture of one clip: camera frames at a few keyframes, bird's-eye view, memory timeline."""

    data: tyro.conf.Positional[Path]
    clip_id: tyro.conf.Positional[str]
    out: Path | None = None
    split: str | None = None
    """Split file to look in (default: search sft, rl, test)."""
    seed: int = 0

    def run(self) -> Path:
        from admemo.viz.clip_figure import clip_figure

        splits = [self.split] if self.split else ["sft", "rl", "test"]
        for sp in splits:
            try:
                clip = read_clip(self.data / f"{sp}.parquet", self.clip_id)
                break
            except (KeyError, FileNotFoundError):
                continue
        else:
            raise SystemExit(f"no clip {self.clip_id!r} in {self.data} ({', '.join(splits)})")
        out = self.out or self.data / f"show_{self.clip_id}.png"
        clip_figure(clip, out)
        print(f"wrote {out}")
        return out
