"""``admemo reproduce --preset quick|standard|full --out DIR``: the paper's tables from scratch, in one world or both.

The world is a parameter (``--world allway|general|both``, :data:`WORLDS`): the all-way-stop reproduction (Tables
1-2, in OUT/; :mod:`admemo.reproduce.allway`, its report :mod:`admemo.reproduce.allway_report`) and the general-driving
one (Table 3 and its checks, in OUT/general/; :mod:`admemo.reproduce.general`, :mod:`admemo.reproduce.general_report`),
all-way first when both run. Each world runs its stages (each writes a ``done`` marker; a killed run started again
skips finished stages), then writes its report. The call's config is saved as typed JSON in
``OUT/reproduce_config.json`` (``admemo reproduce --config OUT/reproduce_config.json`` runs it again).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, ClassVar, Literal

from admemo import checks
from admemo.configfile import save_config
from admemo.errors import AdmemoError
from admemo.eval.seeds import SeedPlan
from admemo.reproduce import allway, allway_report, general, general_report
from admemo.reproduce.presets import GENERAL_PRESETS, PRESETS, GeneralPreset, Preset, describe, unknown_fields


@dataclass
class ReproduceConfig:
    """``admemo reproduce``: build data, train and evaluate every row of Tables 1-2 on the embedded world."""

    preset: Literal["quick", "standard", "seeds", "full"] = "quick"
    """Scale of the run (values listed above): quick (CPU, 2 cores, with the install: about 15 min from a fresh clone,
    docs/experiments/2026-12-21-quick-reproduction.md), standard (CPU, within the hour on 2 cores, the README gives the
    measured time; adds text pretraining, 300 clips and portability) or full (the paper-scale GPU configuration)."""
    out: Path = Path("runs/reproduce")
    """Output directory (data/, one run directory per model, eval/, tables.md, results.json, figures)."""
    seed: int = 0
    """Seed of the data build (its SFT / RL / validation clips), training and evaluation."""
    test_seed: int | None = None
    """Data seed of the test world (None: the preset's ``test_seed``; it must differ from ``seed``)."""
    eval_split: Literal["test", "val"] = "test"
    """Split every evaluation of the run reads: ``test`` (the claims: the test world) or ``val`` (a development run:
    every choice of a preset is made on validation, docs/design.md "Splits"). An output directory holds one of
    them (refused otherwise: use another ``--out``)."""
    workers: int = 2
    """Processes for the data build."""
    ray: str | None = None
    """Run the stages (and the data build's shards) as Ray tasks on this cluster instead of ``--lanes`` local workers
    (``--ray`` alone: Ray's default, a local cluster if none is running; :mod:`admemo.distributed.ray_tasks`): one
    CPU and one torch thread per stage, the results of a ``--lanes 2`` run."""
    lanes: int = 2
    """Stages run in this many worker processes (1 torch thread each) in parallel, each taking the ready stage on the
    longest remaining chain (:mod:`admemo.reproduce.stages`); 1 = one after the other in this process, every thread."""
    overrides: dict = field(default_factory=dict)
    """Preset field overrides (for the reduced CI test)."""
    skip_invalid: bool = False
    """Skip invalid clips in training and evaluation (counted, reasons listed) instead of refusing the file."""
    world: Literal["allway", "general", "both"] = "allway"
    """Which reproduction: the all-way-stop tables (Tables 1-2, OUT/), the general-driving ones (Table 3, the
    per-scene table, the easy-vs-hard and decision-graph checks; :mod:`admemo.reproduce.general`, OUT/general/),
    or both (all-way first)."""
    general_overrides: dict = field(default_factory=dict)
    """GeneralPreset field overrides of the general-driving part (for the reduced CI test)."""
    rl_seeds: tuple[int, ...] = ()
    """Extra RL seeds (besides ``seed``, on top of the preset's): the main Da Capo rows (No mem., AD-Memo) are trained
    once per (SFT seed, RL seed) and, where the Table 2 ablations run, Capo, Capo + const. and GRPO once per RL seed
    from the base SFT model (:mod:`admemo.eval.seeds`). tables.md then lists every run ("Rows over seeds") and the
    claims compare those rows with the hierarchical bootstrap over seeds and clips. Each seed is one more RL run
    and eval per row (standard: about 7 min per AD-Memo run, 2.5 min per no-memory run)."""
    sft_seeds: tuple[int, ...] = ()
    """Extra SFT seeds (besides ``seed``, on top of the preset's) for the No mem. / AD-Memo SFT rows (own and
    reference memory) and their Da Capo rows: each seed is one more SFT run per row from the same initial model
    (batch order and sampling change), its evals, and an RL run per RL seed. One training run per row does not
    cover training-seed variance, which at this scale is as large as the row differences (docs/design.md 8e); the
    claims over these rows use the seed-level test. About 28 min of stage time per seed for the SFT part (standard,
    6 epochs: 1136 + 383 s and the evals); ``--preset seeds`` runs 3 SFT x 5 RL seeds."""
    rl_steps: int | None = None
    """Optimiser steps of every RL run (None: the preset's ``rl["steps"]``). In a finished run, RL stages trained for
    fewer steps continue from their checkpoints to this many (RL's learning rate is constant and step s draws its
    clips from ``[seed, s]``, so that equals an uninterrupted run; tests/training/rl), and every stage after them (the
    evals of the RL rows, the memory-horizon sweeps, the closed loop, portability) runs again: ``admemo reproduce
    --preset standard --out runs/standard --rl-steps 20`` takes a finished standard run's RL to 20 steps (docs/design.md
    8h) without training SFT again. Fewer steps than a finished RL run has are refused."""
    rl_ablations: bool | None = None
    """Run the Table 2 ablations (``Preset.rl_ablations``)? None: the preset's (on in full, off in quick and standard).
    With ``rl_seeds`` their extra seeds cover trajectory-level GRPO too. Stages already done in ``out`` are kept, so
    ``--rl-ablations True --rl-seeds 1 2`` on a finished standard run trains only the new RL runs (7 runs and their
    evals: measured 37.6 min on 2 cores, docs/experiments/2026-12-21-standard-reproduction.md)."""
    response_order: Literal["cot-mem-traj", "cot-traj-mem"] | None = None
    """Order of the driving response of every all-way-stop SFT row (and so of their RL rows; ``SFTConfig.response_order``;
    the general-driving part keeps its preset's). None: the preset's: the paper's (CoT, memory entry, trajectory) in
    quick and full, ``cot-traj-mem`` (the entry after the trajectory, not in the paper) in standard, where, measured by
    hand, it removed most of the memory rows' stop gap (docs/design.md 8f, 8g). ``cot-mem-traj`` sets the paper's back."""
    vqa_lams: tuple[float, ...] = ()
    """lambda_VQA values of the App. ablation (besides the RL config's own, 0.5): AD-Memo's Da Capo row trained
    again with each (same seed, SFT model and steps); tables.md then gets "lambda_VQA ablation" (one row per value,
    paired differences against the default). One more RL run and eval per value, so no preset turns it on."""

    former_class_names: ClassVar[tuple[str, ...]] = (".".join(("admemo", "eval", "reproduce")) + ":ReproduceConfig",)
    """Where this class was saved from before (``OUT/reproduce_config.json`` of older runs loads with ``--config``)."""

    def __post_init__(self):
        checks.at_least(self, 1, "workers", "lanes")
        checks.seeds(self, "seed", "rl_seeds", "sft_seeds")
        if self.preset == "seeds" and self.world != "allway":
            raise AdmemoError("--preset seeds is the all-way-stop reproduction over seeds: use --world allway")
        if any(not lam >= 0 for lam in self.vqa_lams):
            raise AdmemoError(f"--vqa-lams: lambda_VQA values must be >= 0, got {list(self.vqa_lams)}")
        for flag, cls, given in (("--overrides", Preset, self.overrides),
                                 ("--general-overrides", GeneralPreset, self.general_overrides)):
            if unknown := unknown_fields(cls, given):
                raise AdmemoError(f"{flag}: unknown preset fields {unknown} "
                                  f"(known: {[f.name for f in dataclasses.fields(cls)]})")

    @staticmethod
    def help_epilog() -> str:
        """The presets' values, for ``admemo reproduce --help``."""
        return ("Presets (--preset NAME):\n" + "\n".join(f"  {name}: {describe(p)}" for name, p in PRESETS.items())
                + "\n\nGeneral-driving presets (--world general|both):\n"
                + "\n".join(f"  {name}: {describe(p)}" for name, p in GENERAL_PRESETS.items()))

    def run(self) -> dict:
        return reproduce(self)


def preset_of(cfg: ReproduceConfig) -> Preset:
    """The all-way preset a run uses: ``cfg.preset`` with ``cfg.overrides``, ``cfg.response_order``,
    ``cfg.rl_ablations``, ``cfg.rl_steps`` and ``cfg.test_seed`` applied."""
    p = dataclasses.replace(PRESETS[cfg.preset], **cfg.overrides)
    if cfg.response_order is not None:
        p = dataclasses.replace(p, sft=p.sft.replace(response_order=cfg.response_order))
    if cfg.rl_ablations is not None:
        p = dataclasses.replace(p, rl_ablations=cfg.rl_ablations)
    if cfg.rl_steps is not None:
        p = dataclasses.replace(p, rl=p.rl.replace(steps=cfg.rl_steps))
    if cfg.test_seed is not None:
        p = dataclasses.replace(p, test_seed=cfg.test_seed)
    if not {"none", "ours"} <= set(p.modes) <= {"none", "cot", "ours"} or len(set(p.modes)) != len(p.modes):
        raise AdmemoError(f"reproduce: preset modes {list(p.modes)}: need 'none' and 'ours' (the claims compare them), "
                          "optionally 'cot', each once")
    return p


def general_preset_of(cfg: ReproduceConfig) -> GeneralPreset:
    """The general-driving preset a run uses: ``cfg.preset`` with ``cfg.general_overrides``."""
    return dataclasses.replace(GENERAL_PRESETS[cfg.preset], **cfg.general_overrides)


def allway_run(cfg: ReproduceConfig) -> allway.AllwayRun:
    p = preset_of(cfg)
    return allway.AllwayRun(cfg.preset, p, cfg.out, cfg.seed, cfg.eval_split, cfg.workers, cfg.lanes, cfg.ray,
                            cfg.skip_invalid, SeedPlan.of(cfg.seed, (*p.sft_seeds, *cfg.sft_seeds),
                                                          (*p.rl_seeds, *cfg.rl_seeds)), tuple(cfg.vqa_lams))


def general_run(cfg: ReproduceConfig) -> general.GeneralRun:
    return general.GeneralRun(cfg.preset, general_preset_of(cfg), cfg.out / "general", cfg.seed, cfg.workers,
                              cfg.lanes, cfg.skip_invalid)


@dataclass(frozen=True)
class World:
    """One world's reproduction: its run from the call's config, its stages, its report."""

    name: str
    run_of: Callable
    """ReproduceConfig -> the world's run (what its stages and report read)."""
    stages: Callable
    """run -> (stage seconds, start time): runs or resumes every stage."""
    report: Callable
    """(run, stage seconds, start time) -> the world's results (and its tables.md, results.json)."""


WORLDS = {"allway": World("allway", allway_run, allway.run_graph, allway_report.write_tables),
          "general": World("general", general_run, general.run_graph, general_report.write_tables)}
"""``--world`` -> its reproduction (``both``: all-way, then general)."""


def reproduce(cfg: ReproduceConfig) -> dict:
    """Run (or resume) the reproduction of ``cfg.world``. Returns the all-way rows' metrics (world allway), the
    general part's results.json dict (general), or ``{"allway": ..., "general": ...}`` (both)."""
    cfg.out.mkdir(parents=True, exist_ok=True)
    save_config(cfg.out / "reproduce_config.json", cfg, command="reproduce")  # `admemo reproduce --config` reruns it
    res = {}
    for name in (["allway", "general"] if cfg.world == "both" else [cfg.world]):
        world = WORLDS[name]
        run = world.run_of(cfg)
        res[name] = world.report(run, *world.stages(run))
    return res if cfg.world == "both" else res[cfg.world]
