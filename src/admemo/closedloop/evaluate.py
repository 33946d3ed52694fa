"""``admemo eval-closed-loop``: closed-loop episodes on the test clips' scenarios, metrics with clip-level CIs.

Writes to ``OUT``: ``metrics.json`` (every metric's value over episodes with its 95% bootstrap CI,
resampling episodes = clips), ``metrics.md`` (a markdown table row), ``episodes.jsonl`` (one line
per episode: its metrics), ``episodes/<episode>.json`` (the full record: tracks, predictions, memory;
input of ``admemo viz``) and ``closedloop_config.json``. Definitions: docs/closed-loop.md.
"""

from __future__ import annotations

import dataclasses
import itertools
import json
import logging
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np

from admemo.agent.memory import MemoryMode
from admemo.closedloop.episode import EpisodeLog, ScriptedDriver, run_episodes, scenario_for
from admemo.closedloop.metrics import episode_metrics
from admemo.blocks import RunIO, Sampling
from admemo import atomic, blocks
from admemo.errors import AdmemoError
from admemo.paths import data_file

log = logging.getLogger("admemo.closedloop")

RATES = ("score", "stop_infraction", "row_violation", "collision", "at_fault_collision", "ttc_violation", "progress",
         "stuck", "comfortable")
"""Per-episode 0/1 (or [0, 1]) metrics averaged over episodes; all shown in percent except the score."""
COLUMNS = (("score", "Score"), ("stop_infraction", "Stop inf."), ("row_violation", "RoW viol."),
           ("at_fault_collision", "At-fault coll."), ("collision", "Coll."), ("ttc_violation", "TTC<0.95s"),
           ("progress", "Progress"), ("stuck", "Stuck"), ("comfortable", "Comfort"), ("time_to_clear_s", "Clear (s)"))


DRIVER_NAMES = {"model": "model", "expert": "expert replay", "rolling": "rolling through (6 m/s)",
                "stop-then-go": "stop 0.5 s, then go"}
"""Default row name of each ``--driver``."""


@dataclass
class ClosedLoopConfig:
    """``admemo eval-closed-loop``: drive the ego with a model (or a scripted driver) in the simulator, closed loop."""

    model: Path | None = None
    """Saved model directory (its admemo_model.json gives the memory mode and format); not needed for scripted drivers."""
    io: RunIO = field(default_factory=RunIO)
    """Reads DATA: SPLIT.parquet (its first MAX_CLIPS clips, whose scenario seeds start the episodes) and manifest.json
    (the world); writes into OUT (default: MODEL/closedloop-<memory_mode>, or runs/closedloop-<driver> for scripted
    drivers). The seed decides the sampling and the bootstrap."""
    driver: Literal["model", "expert", "rolling", "stop-then-go"] = "model"
    """Who drives: the model, or a scripted baseline (expert replay, rolling through at 6 m/s, stop 0.5 s then go)."""
    memory_mode: MemoryMode | None = None
    """Memory the prompts show (default: the model's); "reference" is curated on the fly from the episode's own tracks."""
    reference_kind: Literal["memory", "cot"] | None = None
    """With --memory-mode reference: curated memory or curated CoT (default as in admemo eval)."""
    horizon: int | None = None
    """Memory horizon T (entries; default: the model's window)."""
    reactive: bool = True
    """Other vehicles react to the ego (IDM + first-come-first-served); --no-reactive replays them from the log."""
    split: str = "test"
    """Split whose clips give the scenario seeds."""
    episodes_per_batch: int = 32
    """Episodes run together (one generate call per keyframe for all of them)."""
    after_clear_s: float = 1.0
    """An episode ends this long (s) after the ego has cleared the intersection box (or at the end of the log)."""
    sampling: Sampling = field(default_factory=Sampling)
    """Decoding of the model's responses."""
    bootstrap: int = 1000
    """Bootstrap resamples over episodes (one per clip) for the 95% CIs (0: none)."""
    name: str | None = None
    """Row name in the table (default: "model" for --driver model, else the scripted driver's name, e.g.
    "expert replay")."""

    def __post_init__(self):
        from admemo import checks
        checks.choice(self, "memory_mode", MemoryMode)
        checks.at_least(self, 1, "episodes_per_batch")
        checks.at_least(self, 0, "horizon", "bootstrap", "after_clear_s")
        if self.driver == "model" and self.model is None:
            checks.fail(self, "model", "given with --driver model (or choose --driver expert|rolling|stop-then-go)", None)
        if self.reference_kind == "cot" and self.memory_mode is not MemoryMode.reference:
            checks.fail(self, "reference_kind", "'memory' (or unset) unless memory_mode is 'reference' (it picks the "
                        "reference text)", self.reference_kind)

    def run(self) -> dict:
        return evaluate_closed_loop(self)


def world_config(data: Path):
    """The WorldConfig the dataset was built with (manifest.json's "world")."""
    from admemo.sim.world import WorldConfig

    path = Path(data) / "manifest.json"
    try:
        w = json.loads(path.read_text())["world"]
    except (OSError, ValueError, KeyError, TypeError) as e:
        raise AdmemoError(f"{path}: cannot read the world settings ({e}); closed loop needs the dataset's manifest") from e
    fields = {f.name for f in dataclasses.fields(WorldConfig)}
    unknown = sorted(set(w) - fields)
    if unknown:
        raise AdmemoError(f"{path}: world has fields {unknown} this WorldConfig does not know")
    return WorldConfig(**{k: tuple(v) if isinstance(v, list) else v for k, v in w.items()})


def _driver(cfg: ClosedLoopConfig, clip):
    from admemo.closedloop import scripted

    if cfg.driver != "model":
        fn = {"expert": scripted.expert_replay, "rolling": scripted.rolling(6.0), "stop-then-go": scripted.stop_then_go(0.5)}
        return ScriptedDriver(fn[cfg.driver]), None
    import torch

    from admemo.agent.spec import resolve_eval_spec
    from admemo.closedloop.policy import PolicyDriver
    from admemo.models.loading import load_policy
    from admemo.models.registry import check_frame_sizes

    policy = load_policy(cfg.model)
    policy.eval()
    spec = resolve_eval_spec(policy, cfg)
    check_frame_sizes(policy, clip, spec)
    gen = torch.Generator().manual_seed(cfg.io.seed)
    rig = {c.name: c.intrinsics for c in clip.cameras}
    return PolicyDriver(policy, spec, rig, cfg.sampling.temperature, cfg.sampling.top_p, cfg.sampling.max_new_tokens, gen), spec


def units(metrics: list[dict]) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Per-episode (sums, counts) of every reported metric (ratio form, :mod:`admemo.metrics.bootstrap`)."""
    pairs = {key: (np.array([float(m[key]) for m in metrics]), np.ones(len(metrics))) for key in RATES}
    t = [m["time_to_clear_s"] for m in metrics]
    pairs["time_to_clear_s"] = (np.array([x or 0.0 for x in t]), np.array([float(x is not None) for x in t]))
    return pairs


def read_rows(out: Path) -> dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """metric -> (clip ids, sums, counts) of a finished run (``OUT/episodes.jsonl``), for paired comparisons
    (:func:`admemo.metrics.bootstrap.align_clips` / ``difference_table``)."""
    path = Path(out) / "episodes.jsonl"
    try:
        rows = [json.loads(line) for line in path.read_text().splitlines() if line.strip()]
    except (OSError, ValueError) as e:
        raise AdmemoError(f"{path}: cannot read the episode records ({e})") from e
    ids = np.array([r["clip_id"] for r in rows])
    return {k: (ids, s, c) for k, (s, c) in units(rows).items()}


def summarize(metrics: list[dict], clip_ids: list[str], n_boot: int = 1000, seed: int = 0) -> dict:
    """Mean over episodes of each metric with its 95% bootstrap CI (clips resampled; one episode per clip)."""
    from admemo.metrics.bootstrap import bootstrap_cis, clip_sums, ratio

    ids = np.array(clip_ids)
    pairs = units(metrics)
    out = {"episodes": len(metrics), "decode_failures": int(sum(m["decode_failures"] for m in metrics)),
           "steps": int(sum(m["steps"] for m in metrics))}
    per_clip = {k: clip_sums(s, c, ids)[1:] for k, (s, c) in pairs.items()}
    cis = bootstrap_cis(per_clip, n_boot, seed) if n_boot > 0 and len(metrics) else {}
    for k, (s, c) in per_clip.items():
        out[k] = {"value": ratio(s, c), "ci95": list(cis.get(k, (math.nan, math.nan)))}
    return out


def markdown_row(name: str, summary: dict) -> str:
    cells = []
    for key, _ in COLUMNS:
        # None: a NaN as metrics.json holds it (strict JSON)
        v, (lo, hi) = atomic.num(summary[key]["value"]), map(atomic.num, summary[key]["ci95"])
        k = 1.0 if key in ("score", "time_to_clear_s") else 100.0
        if not np.isfinite(v):
            cells.append("N/A")
        elif np.isfinite(lo):
            cells.append(f"{k * v:.{2 if k == 1 else 1}f} [{k * lo:.{2 if k == 1 else 1}f}, {k * hi:.{2 if k == 1 else 1}f}]")
        else:
            cells.append(f"{k * v:.{2 if k == 1 else 1}f}")
    return f"| {name} | {summary['episodes']} | " + " | ".join(cells) + " |"


def markdown_table(rows: dict[str, dict]) -> str:
    head = "| Model | Episodes | " + " | ".join(c for _, c in COLUMNS) + " |"
    lines = [head, "|" + "---|" * (len(COLUMNS) + 2)]
    lines += [markdown_row(n, s) for n, s in rows.items()]
    note = ("\nRates in % of episodes (Progress: mean ratio in %), Score in [0, 1], Clear: mean time to clear over "
            "the episodes that cleared; [95% CI, bootstrap over clips]. Definitions: docs/closed-loop.md.")
    return "\n".join(lines) + "\n" + note


def evaluate_closed_loop(cfg: ClosedLoopConfig) -> dict:
    from admemo.configfile import save_config
    from admemo.logs import JobSummary
    from admemo.schema.io import SkipReport, check_disjoint_splits, read_clips

    t0 = time.time()
    path = Path(cfg.io.data) / f"{cfg.split}.parquet"
    report = SkipReport() if cfg.io.skip_invalid else None
    check_disjoint_splits(cfg.io.data)  # a clip also in sft/rl would be scored as test
    clips = list(itertools.islice(read_clips(path, on_invalid="skip" if cfg.io.skip_invalid else "raise", report=report),
                                  cfg.io.max_clips))
    if not clips:
        raise AdmemoError(f"{path}: no clips to evaluate")
    wcfg = world_config(cfg.io.data)
    driver, spec = _driver(cfg, clips[0])
    mode = spec.memory_mode if spec is not None else MemoryMode.none
    if spec is not None:
        cfg = dataclasses.replace(cfg, memory_mode=spec.memory_mode, horizon=spec.window, reference_kind=spec.reference_kind)
    out = cfg.io.out or (Path(cfg.model) / f"closedloop-{mode}" if cfg.driver == "model" else Path(f"runs/closedloop-{cfg.driver}"))
    (out / "episodes").mkdir(parents=True, exist_ok=True)
    save_config(out / "closedloop_config.json", cfg, command="eval-closed-loop")
    logs: list[EpisodeLog] = []
    for b in range(0, len(clips), cfg.episodes_per_batch):
        batch = clips[b:b + cfg.episodes_per_batch]
        scs = [scenario_for(c, wcfg) for c in batch]
        logs += run_episodes(driver, scs, wcfg, [c.clip_id for c in batch], reactive=cfg.reactive,
                             after_clear_s=cfg.after_clear_s, start=[c.keyframes[0].index for c in batch])
        log.info("closed loop: %d / %d episodes", len(logs), len(clips))
    metrics = [episode_metrics(ep) for ep in logs]
    with open(out / "episodes.jsonl", "w") as f:
        for ep, m in zip(logs, metrics):
            f.write(json.dumps({"episode": ep.episode_id, "clip_id": ep.clip_id, "seed": ep.seed, **m}) + "\n")
            data_file(out / "episodes", ep.episode_id, ".json").write_text(json.dumps(ep.to_dict()))  # the id is data
    summary = summarize(metrics, [ep.clip_id for ep in logs], cfg.bootstrap, cfg.io.seed)
    cfg = dataclasses.replace(cfg, name=cfg.name or DRIVER_NAMES[cfg.driver])
    summary.update(name=cfg.name, driver=cfg.driver, memory_mode=mode, reactive=cfg.reactive, wall_s=time.time() - t0)
    atomic.write_json(out / "metrics.json", summary)
    atomic.write_text(out / "metrics.md", markdown_table({cfg.name: summary}) + "\n")
    js = JobSummary("eval-closed-loop")
    js.wrote("metrics", out / "metrics.json")
    js.wrote("table", out / "metrics.md")
    js.wrote("episode records", out / "episodes", len(logs))
    if report is not None and report.count:
        js.skip("invalid clip", report.count)
        log.warning("%s: %s", path, report.summary())
    js.log(log)
    return summary


def closed_loop_table(rows: dict[str, dict], data: Path, out: Path, baseline: str | None = None,
                      **common) -> tuple[str, dict]:
    """Run several closed-loop rows and write ``out/closed_loop.md`` (one table; paired differences
    against ``baseline`` with 95% CIs over the same clips) and ``out/closed_loop.json``.

    rows: row name -> ClosedLoopConfig fields (e.g. ``{"model": dir, "memory_mode": "reference"}``);
    common: fields shared by every row (``max_clips``, ``seed``, ``bootstrap``, ...). For the reproduction:
    no memory / CoT-as-memory / AD-Memo / AD-Memo with reference memory (curated on the fly)."""
    from admemo.metrics.bootstrap import align_clips, difference_table

    out = Path(out)
    res, units_by_row = {}, {}
    for name, fields in rows.items():
        sub = out / name.lower().replace(" ", "-").replace("/", "-")
        res[name] = evaluate_closed_loop(blocks.build(ClosedLoopConfig, data=Path(data), out=sub, name=name,
                                                           **{**common, **fields}))
        units_by_row[name] = read_rows(sub)
    text = "## Closed loop (reactive all-way-stop world)\n\n" + markdown_table(res)
    if baseline is not None and len(rows) > 1:
        metrics = [k for k, _ in COLUMNS]
        aligned = {}
        for m in metrics:
            cols = align_clips(*(units_by_row[r][m] for r in rows))
            for r, col in zip(rows, cols):
                aligned.setdefault(r, {})[m] = col
        pairs = [(r, baseline) for r in rows if r != baseline]
        text += "\n\n" + difference_table(aligned, pairs, metrics, common.get("bootstrap", 1000), common.get("seed", 0),
                                          rates=set(RATES) - {"score"})
    (out / "closed_loop.md").write_text(text + "\n")
    atomic.write_json(out / "closed_loop.json", res)
    return text, res
