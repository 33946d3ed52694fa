"""The all-way-stop reproduction's stages: data -> text pretraining -> perception warm-up -> the stage graph.

Before the graph, with every thread (each later stage starts from their model): the data build, the text pretraining
and the perception warm-up with its check. The graph (:mod:`admemo.reproduce.stages`): the learnability check, SFT
per memory mode and the evals of the SFT rows (:data:`admemo.reproduce.rows.SFT_ROWS`), the memory-use eval, the SFT
rows over extra seeds, the compute-matched rows, the Da Capo rows and the Table 2 variants (and their extra seeds), the
lambda_VQA ablation, the memory-horizon sweeps, portability and the closed loop. Each builder below returns its part
of the graph, ``{name: Stage(deps, fn, estimated seconds)}`` (:mod:`admemo.reproduce.estimates`); :func:`run_graph` runs them all (the report,
:mod:`admemo.reproduce.allway_report`, reads what they wrote).
"""

from __future__ import annotations

import dataclasses
import functools
import itertools
import time
from dataclasses import dataclass, field
from pathlib import Path

from admemo import blocks
from admemo.data.allway import BuildConfig, build
from admemo.eval import memory_use
from admemo.eval.evaluate import EvalConfig, evaluate
from admemo.eval.seeds import SeedPlan, rl_run, sft_eval, sft_run
from admemo.reproduce.presets import Preset
from admemo.reproduce.rows import ABLATION_ROWS, MATCHED_ROWS, RL_ROWS, SFT_ROWS, Row
from admemo.reproduce import estimates
from admemo.reproduce.stages import Stage, open_stages, run_stage, run_stages, stage_graph_of, stage_seconds
from admemo.atomic import write_json
from admemo.training.rl.trainer import RLConfig, train_rl
from admemo.training.sft import SFTConfig, train_sft

PERCEPTION_CHECK_CLIPS = 20
"""Test clips of the perception check that follows the perception warm-up."""


@dataclass(frozen=True)
class AllwayRun:
    """One all-way reproduction: the preset (with the call's options applied), where it writes, its seeds."""

    preset: str
    p: Preset
    out: Path
    seed: int = 0
    split: str = "test"
    workers: int = 2
    lanes: int = 2
    ray: str | None = None
    skip_invalid: bool = False
    plan: SeedPlan = field(default_factory=lambda: SeedPlan.of(0))
    vqa_lams: tuple[float, ...] = ()

    @property
    def data(self) -> Path:
        return self.out / "data"

    @property
    def sft_rows(self) -> list[Row]:
        return [r for r in SFT_ROWS if r.mode in self.p.modes]

    @property
    def rl_rows(self) -> list[Row]:
        """The Da Capo rows of the run's modes, then the Table 2 variants where they run."""
        return [r for r in RL_ROWS if r.mode in self.p.modes] + (list(ABLATION_ROWS) if self.p.rl_ablations else [])

    @property
    def matched(self) -> bool:
        """The compute-matched rows run: asked for, and AD-Memo has memory-writing samples (c1 > 0)."""
        return self.p.compute_matched and float(self.p.sft.get("c1", 0.0)) > 0

    @property
    def init(self) -> dict:
        """``{"init": model}`` every SFT row starts from: the perception warm-up's, else the text model, else none."""
        if self.p.perception is not None:
            return {"init": self.out / "perception" / "model"}
        if self.p.pretrain is not None:
            return {"init": self.out / "text" / "model"}
        return {}

    def sft(self, out: str, mode: str, seed: int | None = None, **kw) -> SFTConfig:
        """The SFT config of the run ``OUT/out`` (``kw`` over the preset's SFT fields)."""
        mk = SFTConfig.tiny_preset if self.p.tiny_configs else functools.partial(blocks.build, SFTConfig)
        return mk(data=self.data, out=self.out / out, memory_mode=mode, seed=self.seed if seed is None else seed,
                  window=self.p.window, skip_invalid=self.skip_invalid, resume=True, **{**self.p.sft, **self.init, **kw})

    def rl(self, **kw) -> RLConfig:
        mk = RLConfig.tiny_preset if self.p.tiny_configs else functools.partial(blocks.build, RLConfig)
        return mk(**kw)

    @property
    def lams(self) -> list[float]:
        """lambda_VQA values of the ablation besides the RL config's own."""
        base = self.rl(init=self.out, **self.p.rl).lam
        return [lam for lam in dict.fromkeys(self.vqa_lams) if lam != base]


def lam_tag(lam: float) -> str:
    """Run and eval tag of AD-Memo's Da Capo row trained with lambda_VQA = ``lam`` (``--vqa-lams``)."""
    return f"rl_ours_dacapo_lam{lam:g}".replace(".", "p").replace("-", "m")


def eval_stage(run: AllwayRun, model: str, mode: str, ref_kind: str, tag: str, deps: list[str], seconds: float,
               **kw) -> dict:
    """``{eval_TAG: ...}``: the eval of the model of run ``OUT/model`` into OUT/eval/TAG (``kw`` over the preset's)."""
    p, o = run.p, run.out / "eval" / tag
    horizon = kw.pop("horizon", p.window)
    return {f"eval_{tag}": Stage(deps, lambda: evaluate(blocks.build(EvalConfig,
        model=run.out / model / "model", data=run.data, out=o, memory_mode=mode, reference_kind=ref_kind,
        horizon=horizon, seed=run.seed, name=tag, skip_invalid=run.skip_invalid, split=run.split, **{**p.eval, **kw})),
        seconds)}


def row_eval(run: AllwayRun, row: Row, **kw) -> dict:
    """The eval stage of a table row."""
    trained = "sft" if row.variant == "sft" else "rl"
    return eval_stage(run, row.run, row.memory_mode, row.reference_kind, row.tag, [row.run],
                      estimates.evaluation(row.mode, trained), **kw)


def blank_frames(mode: str) -> dict:
    """The no-memory rows also answer with blank frames (the frames-only check)."""
    return {"blank_question_frames": True} if mode == "none" else {}


def learnability_stage(run: AllwayRun) -> dict:
    """The VQA learnability check: can the backbone read memory at all?"""
    p = run.p
    if p.learnability is None:
        return {}
    from admemo.training.learnability import LearnabilityConfig
    kw = dict(run.init) or ({"tiny": p.sft["tiny"]} if "tiny" in p.sft else {})
    return {"learnability": Stage([], lambda: blocks.build(LearnabilityConfig,
        data=run.data, out=run.out / "learnability", window=p.window, seed=run.seed, eval_split=run.split,
        **{**kw, **p.learnability}).run(), estimates.LEARNABILITY_SECONDS)}


def sft_stages(run: AllwayRun) -> dict:
    """SFT per memory mode, the evals of the SFT rows, the memory-use eval."""
    stages = {f"sft_{m}": Stage([], lambda m=m: train_sft(run.sft(f"sft_{m}", m)), estimates.sft(m)) for m in run.p.modes}
    for row in run.sft_rows:
        stages.update(row_eval(run, row, **(blank_frames(row.mode) if row.reference is None else {})))
    if run.p.memory_use:  # does the agent read its memory? the same model with another clip's memory
        stages.update(eval_stage(run, "sft_ours", "reference", "memory", memory_use.TAG, ["sft_ours"],
                                 estimates.evaluation("ours", "sft"), memory_from="other"))
    return stages


def seed_sft_stages(run: AllwayRun) -> dict:
    """The SFT rows of C1-C3 over the extra training seeds, from the same initial model."""
    stages = {}
    for sd, mode in itertools.product(run.plan.sft[1:], ("none", "ours")):
        tag = sft_run(mode, sd, run.seed)
        stages[tag] = Stage([], lambda mode=mode, sd=sd, tag=tag: train_sft(run.sft(tag, mode, seed=sd)),
                            estimates.sft(mode))
        secs = estimates.evaluation(mode, "sft")
        stages.update(eval_stage(run, tag, mode, "memory", sft_eval(mode, sd, run.seed), [tag], secs,
                                 **blank_frames(mode)))
        if mode == "ours":
            stages.update(eval_stage(run, tag, "reference", "memory", sft_eval(mode, sd, run.seed, True), [tag], secs))
    return stages


def _steps_matched_sft(out: Path, cfg: SFTConfig) -> Path:
    """The no-memory SFT row trained for as many optimiser steps as AD-Memo's (``OUT/sft_ours``'s final step), with
    its epochs scaled by the steps' ratio to the equal-epoch no-memory row (``OUT/sft_none``): same data order
    rule, a cosine schedule over the longer run."""
    from admemo.training.common import checkpoint_step, find_checkpoint
    n_ours, n_none = (checkpoint_step(find_checkpoint(out / d)) for d in ("sft_ours", "sft_none"))
    return train_sft(dataclasses.replace(cfg, epochs=cfg.epochs * n_ours / n_none, max_steps=n_ours))


def matched_sft_stages(run: AllwayRun) -> dict:
    """The baselines matched on optimiser steps (c1 > 0 doubles AD-Memo's; docs/design.md 8g)."""
    if not run.matched:
        return {}
    steps, c1_0, _ = MATCHED_ROWS
    stages = {steps.run: Stage(["sft_none", "sft_ours"], lambda: _steps_matched_sft(run.out, run.sft(steps.run, "none")),
                               estimates.sft(steps.mode, steps.data))}
    stages.update(row_eval(run, steps, blank_question_frames=True))
    stages[c1_0.run] = Stage([], lambda: train_sft(run.sft(c1_0.run, "ours", c1=0.0)), estimates.sft(c1_0.mode, c1_0.data))
    stages.update(row_eval(run, c1_0))
    return stages


def rl_stage(run: AllwayRun, tag: str, sft_dir: str, mode: str, variant: str, seed: int, **rl_kw) -> dict:
    """An RL run from the SFT model in OUT/``sft_dir`` (``rl_kw`` over the preset's RL fields), and its eval."""
    stages = {tag: Stage([sft_dir], lambda: train_rl(run.rl(
        init=run.out / sft_dir / "model", data=run.data, out=run.out / tag, memory_mode=mode, variant=variant,
        seed=seed, window=run.p.window, skip_invalid=run.skip_invalid, resume=True, **{**run.p.rl, **rl_kw})),
        estimates.rl(mode))}
    return {**stages, **eval_stage(run, tag, mode, "memory", tag, [tag], estimates.evaluation(mode, "rl"))}


def rl_stages(run: AllwayRun) -> dict:
    """The Da Capo rows and Table 2's variants, their extra seeds, the step-matched Da Capo row, lambda_VQA."""
    stages, base, plan = {}, run.seed, run.plan
    for row in run.rl_rows:
        stages.update(rl_stage(run, row.run, f"sft_{row.mode}", row.mode, row.variant, base))
    for mode, sd, r in itertools.product(("none", "ours"), plan.sft, plan.rl):  # main rows over (SFT seed, RL seed)
        if (sd, r) != (base, base):
            stages.update(rl_stage(run, rl_run(mode, "dacapo", sd, r, base), sft_run(mode, sd, base), mode, "dacapo", r))
    for row in (ABLATION_ROWS if run.p.rl_ablations else ()):  # the Table 2 variants over RL seeds, base SFT model
        for r in plan.rl[1:]:
            stages.update(rl_stage(run, rl_run("ours", row.variant, base, r, base), "sft_ours", "ours", row.variant, r))
    if run.matched:
        row = MATCHED_ROWS[2]
        stages.update(rl_stage(run, row.run, MATCHED_ROWS[0].run, row.mode, row.variant, base))
    for lam in run.lams:  # the App. lambda_VQA ablation
        stages.update(rl_stage(run, lam_tag(lam), "sft_ours", "ours", "dacapo", base, lam=lam))
    return stages


def sweep_modes(p: Preset) -> list[str]:
    """Memory modes of the memory-horizon sweeps."""
    return [m for m in ("ours", "cot") if m in p.modes]


def horizon_stages(run: AllwayRun) -> dict:
    """The memory-horizon ablation (App. E): the Da Capo models' evals at each horizon T."""
    stages, p = {}, run.p
    for mode, T in itertools.product(sweep_modes(p), p.horizons):
        tag = f"rl_{mode}_dacapo"
        stages.update(eval_stage(run, tag, mode, "memory", f"horizon_{mode}_T{T}", [tag],
                                 estimates.HORIZON_EVAL_SECONDS, horizon=T, max_clips=p.horizon_clips, bootstrap=0))
    return stages


def portability_stage(run: AllwayRun) -> dict:
    """Is AD-Memo's memory useful to another model? (docs/portability.md) The answerer: the text-pretrained model,
    frozen, where the preset pretrains one (it never saw a clip's memory); else one trained from the SFT rows' init."""
    p = run.p
    if p.portability is None:
        return {}
    from admemo.portability.experiment import PortabilityConfig
    answerer = {"text_model": run.out / "text" / "model"} if p.pretrain is not None else run.init
    return {"portability": Stage(["rl_ours_dacapo"], lambda: blocks.build(PortabilityConfig,
        data=run.data, out=run.out / "portability", window=p.window, memory_model=run.out / "rl_ours_dacapo" / "model",
        seed=run.seed, split=run.split, **{**answerer, **p.portability}).run(), estimates.PORTABILITY_SECONDS)}


def closed_loop_stage(run: AllwayRun) -> dict:
    """The agent drives, the others react (docs/closed-loop.md); needs the Da Capo runs."""
    if run.p.closed_loop is None:
        return {}
    return {"closed_loop": Stage([f"rl_{m}_dacapo" for m in run.p.modes], lambda: closed_loop(run),
                                 estimates.CLOSED_LOOP_SECONDS)}


def closed_loop(run: AllwayRun) -> None:
    """The closed-loop table (docs/closed-loop.md) for the Da Capo models, and one watchable episode (mp4 + Rerun)."""
    from admemo.closedloop.evaluate import closed_loop_table
    out, p = run.out, run.p
    rows = {"No mem.": {"model": out / "rl_none_dacapo" / "model"},
            **({"CoT-as-mem.": {"model": out / "rl_cot_dacapo" / "model"}} if "cot" in p.modes else {}),
            "AD-Memo": {"model": out / "rl_ours_dacapo" / "model"},
            "AD-Memo + ref. mem.": {"model": out / "rl_ours_dacapo" / "model", "memory_mode": "reference"}}
    closed_loop_table(rows, run.data, out / "closed_loop", baseline="No mem.", seed=run.seed, split=run.split,
                      **p.closed_loop)
    try:  # an example episode a person can watch; the table stands without it (PyAV / rerun-sdk are extras)
        from admemo.viz.episode import load_track, write_mp4, write_rrd
        eps = sorted((out / "closed_loop" / "ad-memo" / "episodes").glob("*.json"))
        if eps:
            track = load_track(eps[0])
            write_mp4(track, out / "episode.mp4")
            write_rrd(track, out / "episode.rrd")
    except ImportError as e:
        import logging
        logging.getLogger(__name__).warning(f"example episode video skipped: {e}")


STAGE_BUILDERS = (learnability_stage, sft_stages, seed_sft_stages, matched_sft_stages, rl_stages, horizon_stages,
                  portability_stage, closed_loop_stage)
"""The graph's parts, in the order of its dict (the scheduler's tie-break)."""


def stage_graph(run: AllwayRun) -> dict:
    """The stages after the text pretraining and the perception warm-up."""
    return stage_graph_of(STAGE_BUILDERS, run)


def perception(run: AllwayRun) -> None:
    """The perception warm-up, then its check on the evaluation split (OUT/perception/perception_check.json)."""
    from admemo.eval.perception import perception_check
    from admemo.models.loading import load_policy
    from admemo.schema.io import read_clips
    p = run.p
    init = {"init": run.out / "text" / "model"} if p.pretrain is not None else {}
    mk = SFTConfig.tiny_preset if p.tiny_configs else functools.partial(blocks.build, SFTConfig)
    cfg = mk(data=run.data, out=run.out / "perception", task="perception", seed=run.seed, window=p.window,
             skip_invalid=run.skip_invalid, **{**{k: v for k, v in p.sft.items() if k == "tiny"}, **init, **p.perception})
    policy = load_policy(train_sft(cfg))
    policy.eval()
    clips = list(itertools.islice(read_clips(run.data / f"{run.split}.parquet",
                                             on_invalid="skip" if cfg.io.skip_invalid else "raise"), PERCEPTION_CHECK_CLIPS))
    write_json(cfg.io.out / "perception_check.json",
               {"clips": len(clips), **perception_check(policy, policy.agent_spec, clips, seed=run.seed)})


def pretrain(run: AllwayRun) -> None:
    """Text-only pretraining (docs/design.md 8b): every SFT row starts from its model."""
    from admemo.training.pretrain import PretrainConfig, pretrain_text
    p = run.p
    tiny_kw = {"tiny": p.sft["tiny"]} if "tiny" in p.sft else {}
    pretrain_text(blocks.build(PretrainConfig, out=run.out / "text", seed=run.seed, window=p.window,
                               **{**tiny_kw, **p.pretrain}))


def before_the_graph(run: AllwayRun, times: dict) -> list[str]:
    """The data build, the text pretraining and the perception warm-up, one after the other with every thread (every
    other stage needs them); returns their names."""
    p = run.p
    run_stage(run.out, "data", lambda: build(BuildConfig(out=run.data, clips=p.clips, seed=run.seed,
                                                         test_seed=p.test_seed, workers=run.workers, ray=run.ray)), times)
    names = ["data"]
    if p.pretrain is not None:
        run_stage(run.out, "text", lambda: pretrain(run), times)
        names.append("text")
    if p.perception is not None:  # the frames' grounding (docs/design.md 8d)
        run_stage(run.out, "perception", lambda: perception(run), times)
        names.append("perception")
    return names


def continue_rl(out: Path, stages: dict, rl_stages: list[str], steps: int) -> None:
    """RL stages done with fewer than ``steps`` steps (their checkpoint's step) run again, continuing from it, and so
    does every stage after them (:func:`admemo.reproduce.stages.invalidate`); more steps than ``steps`` are refused."""
    from admemo.errors import AdmemoError
    from admemo.reproduce.stages import done, invalidate
    from admemo.training.common import checkpoint_step, find_checkpoint
    short = []
    for n in (n for n in rl_stages if done(out, n)):
        ckpt = find_checkpoint(out / n)
        if ckpt is None:
            raise AdmemoError(f"reproduce: {out / n}: stage {n!r} is done but has no complete checkpoint, so its step "
                              f"count is unknown; remove its stages/{n}.done to train it again")
        have = checkpoint_step(ckpt)
        if have > steps:
            raise AdmemoError(f"reproduce: {out / n} has {have} RL steps, more than the {steps} asked for (RL cannot be "
                              f"shortened): pass --rl-steps {have} to keep it, or use another --out")
        if have < steps:
            short.append(n)
    if short:
        again = invalidate(out, stages, short)
        print(f"[reproduce] RL to {steps} steps: continuing {short}; running again after them: "
              f"{[n for n in again if n not in short]}", flush=True)


def check_split(out: Path, split: str) -> str:
    """The evaluation split of the run in ``out`` (``OUT/stages/eval_split``, written by its first call); a call with
    another split is refused, so a validation run's evaluations never mix with a test run's."""
    from admemo.errors import AdmemoError
    marker = out / "stages" / "eval_split"
    if marker.exists() and marker.read_text().strip() != split:
        raise AdmemoError(f"reproduce: {out} evaluates the {marker.read_text().strip()!r} split; --eval-split {split} "
                          "needs another --out")
    marker.write_text(split + "\n")
    return split


def run_graph(run: AllwayRun) -> tuple[dict[str, float], float]:
    """Run (or resume) every stage of the all-way reproduction into ``run.out``; returns the stage seconds and the
    ``time.perf_counter()`` of the start (the report, :mod:`admemo.reproduce.allway_report`, comes next)."""
    out = run.out
    open_stages(out)
    check_split(out, run.split)
    t_start = time.perf_counter()
    times: dict[str, float] = {}
    before = before_the_graph(run, times)
    stages = stage_graph(run)
    # the workers take the ready stage on the longest remaining chain first (admemo.reproduce.stages): on 2 cores
    # the AD-Memo chain (its SFT is the longest stage) on one, the other chains and the evals around them on the other
    continue_rl(out, stages, [n for n in stages if n.startswith("rl_")], run.p.rl["steps"])
    order = run_stages(out, stages, run.lanes, ray=run.ray)
    times.update({n: stage_seconds(out, n) for n in before + order})
    return times, t_start
