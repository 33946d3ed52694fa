"""The general-driving reproduction's stages (``admemo reproduce --world general|both``; everything in ``OUT/general``).

Stages (:mod:`admemo.reproduce.stages`; markers in ``OUT/general/stages``, a rerun skips finished ones):

* data: ``admemo data general`` (decision-graph curation, rule annotator), the same scenarios curated
  again with ``--no-use-graph`` (``data_nograph``), and ``data_hard``: the SFT split with each clip's
  verified hard question as its MCQ (clips without one dropped) for the overfitting check;
* SFT (c1 = 1 for every row, as the paper's general-driving setting: "we also train [no memory and
  CoT-as-memory] on the same memory writing data"): no memory, CoT memory, AD-Memo; AD-Memo trained on
  hard questions; AD-Memo trained on memory curated without the decision graph (the runs of
  :data:`admemo.reproduce.rows.GENERAL_ROWS`);
* Da Capo on AD-Memo and on no memory;
* portability (presets with ``portability``): AD-Memo SFT on ``data_unmerged`` (the same curation, keyframe memory
  without the merge step, :func:`admemo.curation.graph.with_memory_variant`), then ``admemo portability`` with
  both models' own memory (:mod:`admemo.portability.experiment`);
* eval of every row on the test split's questions (``EvalConfig.question``; App. D.2: easy questions
  train, hard ones test), every keyframe, K rollouts with their own memories;
* the perception check (``GeneralPreset.checks``).

The tables are :mod:`admemo.reproduce.general_report`'s. Departures: the paper's CoT mem. (SFT+ref. mem) and CoT
mem. (SFT+Da Capo) rows are not run; scene categories come from the world's family (7 of 15 occur), not from an LLM.
"""

from __future__ import annotations

import functools
import itertools
import time
from dataclasses import dataclass
from pathlib import Path

from admemo import blocks
from admemo.eval.evaluate import EvalConfig, evaluate
from admemo.reproduce.presets import GeneralPreset
from admemo.reproduce.rows import GENERAL_ROWS, Row
from admemo.reproduce import estimates
from admemo.reproduce.stages import Stage, open_stages, run_stage, run_stages, stage_graph_of, stage_seconds
from admemo.atomic import write_json
from admemo.training.rl.trainer import RLConfig, train_rl
from admemo.training.sft import SFTConfig, train_sft


@dataclass(frozen=True)
class GeneralRun:
    """One general-driving reproduction: preset name and values, output directory (OUT/general), seed,
    build workers, lanes, skip_invalid."""

    preset: str
    p: GeneralPreset
    out: Path
    seed: int = 0
    workers: int = 2
    lanes: int = 2
    skip_invalid: bool = False

    @property
    def mk_sft(self):
        return SFTConfig.tiny_preset if self.p.tiny_configs else functools.partial(blocks.build, SFTConfig)

    @property
    def mk_rl(self):
        return RLConfig.tiny_preset if self.p.tiny_configs else functools.partial(blocks.build, RLConfig)


def hard_split(src: Path, dst: Path, split: str = "sft") -> dict:
    """Write ``dst/SPLIT.parquet``: the clips of ``src/SPLIT.parquet`` with their verified hard question as MCQ
    (:func:`admemo.curation.graph.select_question`); clips without one are dropped. Returns the counts."""
    from admemo.curation.graph import CurationSkip, select_question
    from admemo.schema.io import read_clips, write_clips
    kept, dropped = [], 0
    for c in read_clips(src / f"{split}.parquet"):
        try:
            kept.append(select_question(c, "hard"))
        except CurationSkip:
            dropped += 1
    n = write_clips(dst / f"{split}.parquet", kept)
    write_json(dst / "hard_split.json", {"source": str(src), "split": split, "kept": n, "dropped_no_hard_question": dropped})
    return {"kept": n, "dropped": dropped}


def unmerged_split(src: Path, dst: Path, split: str = "sft") -> dict:
    """Write ``dst/SPLIT.parquet``: the clips of ``src/SPLIT.parquet`` with their unmerged memory as keyframe memory
    (:func:`admemo.curation.graph.with_memory_variant`; the same drafts, CoT and questions). Returns the counts."""
    from admemo.curation.graph import with_memory_variant
    from admemo.schema.io import read_clips, write_clips
    n = write_clips(dst / f"{split}.parquet", (with_memory_variant(c, "unmerged") for c in read_clips(src / f"{split}.parquet")))
    write_json(dst / "unmerged_split.json", {"source": str(src), "split": split, "clips": n})
    return {"clips": n}


def _build(run: GeneralRun, out: Path, use_graph: bool) -> None:
    from admemo.data.general import GeneralBuildConfig, build
    build(GeneralBuildConfig(out=out, clips=run.p.clips, seed=run.seed, workers=run.workers,
                             shard_size=run.p.shard_size, use_graph=use_graph))


def sft_runs(p: GeneralPreset) -> dict[str, Row]:
    """SFT run directory -> a row it trains (its memory mode and data variant), in the rows' order; the unmerged-memory
    run of the portability stage too where it runs."""
    runs = {r.run: r for r in GENERAL_ROWS if r.variant == "sft"}
    if p.portability is not None:
        runs["sft_ours_unmerged"] = Row("", "ours", data="unmerged")
    return runs


def sft_stages(run: GeneralRun) -> dict:
    """The SFT runs of the rows, from the perception warm-up (else the text model)."""
    out, p, init = run.out, run.p, sft_init(run)
    return {name: Stage([], lambda name=name, row=row: train_sft(run.mk_sft(
        data=out / ("data" + (f"_{row.data}" if row.data else "")), out=out / name, memory_mode=row.mode, seed=run.seed,
        window=p.window, skip_invalid=run.skip_invalid, **{**p.sft, **init})), estimates.sft(row.mode))
        for name, row in sft_runs(p).items()}


def learnability_stage(run: GeneralRun) -> dict:
    """Reading: can the (warmed-up) model read hard questions from memory at all?"""
    out, p, init = run.out, run.p, sft_init(run)
    if p.learnability is None:
        return {}
    from admemo.training.learnability import LearnabilityConfig
    return {"learnability": Stage([], lambda: blocks.build(LearnabilityConfig,
        data=out / "data", out=out / "learnability", window=p.window, seed=run.seed, question="hard",
        **{**init, **({} if init else {"tiny": p.sft.get("tiny", {})}), **p.learnability}).run(),
        estimates.LEARNABILITY_SECONDS)}


def rl_stages(run: GeneralRun) -> dict:
    """Da Capo on AD-Memo and on no memory."""
    out, p = run.out, run.p
    return {f"rl_{mode}_dacapo": Stage([f"sft_{mode}"], lambda mode=mode: train_rl(run.mk_rl(
        init=out / f"sft_{mode}" / "model", data=out / "data", out=out / f"rl_{mode}_dacapo", memory_mode=mode,
        variant="dacapo", seed=run.seed, window=p.window, skip_invalid=run.skip_invalid, **p.rl)), estimates.rl(mode))
        for mode in ("ours", "none")}


def eval_stages(run: GeneralRun) -> dict:
    """The eval of every row."""
    out, p = run.out, run.p
    return {f"eval_{row.tag}": Stage([row.run], lambda row=row: evaluate(blocks.build(EvalConfig,
        model=out / row.run / "model", data=out / "data", out=out / "eval" / row.tag, memory_mode=row.memory_mode,
        reference_kind=row.reference_kind, horizon=p.window, question=row.question, seed=run.seed, name=row.tag,
        skip_invalid=run.skip_invalid, **p.eval)), estimates.evaluation(row.mode, "sft" if row.variant == "sft" else "rl"))
        for row in GENERAL_ROWS}


def portability_stage(run: GeneralRun) -> dict:
    """A frozen answerer with both models' own memory (Table 4 analogue)."""
    out, p = run.out, run.p
    if p.portability is None:
        return {}
    from admemo.portability.experiment import PortabilityConfig
    answerer = {"text_model": out / "text" / "model"} if p.pretrain is not None else {"init": out / "sft_none" / "model"}
    return {"portability": Stage(["sft_none", "sft_ours", "sft_ours_unmerged"], lambda: blocks.build(PortabilityConfig,
        data=out / "data", out=out / "portability", window=p.window, memory_model=out / "sft_ours" / "model",
        unmerged_model=out / "sft_ours_unmerged" / "model", seed=run.seed,
        **{"question": "hard", **answerer, **p.portability}).run(), estimates.PORTABILITY_SECONDS)}


def check_stage(run: GeneralRun) -> dict:
    if not run.p.checks:
        return {}
    return {"check_perception": Stage(perception_model(run)[1], lambda: check_perception(run), estimates.OTHER_SECONDS)}


STAGE_BUILDERS = (sft_stages, learnability_stage, rl_stages, eval_stages, portability_stage, check_stage)
"""The graph's parts, in the order of its dict (the scheduler's tie-break)."""


def stage_graph(run: GeneralRun) -> dict:
    """The stages of the graph, from :data:`STAGE_BUILDERS`."""
    return stage_graph_of(STAGE_BUILDERS, run)


def sft_init(run: GeneralRun) -> dict:
    """``{"init": model}`` every SFT row (and the reading check) starts from: the perception warm-up's model, else the
    text-pretrained one, else none (a new tiny VLA)."""
    if run.p.perception is not None:
        return {"init": run.out / "perception" / "model"}
    if run.p.pretrain is not None:
        return {"init": run.out / "text" / "model"}
    return {}


def pretrain(run: GeneralRun) -> None:
    from admemo.training.pretrain import PretrainConfig, pretrain_text
    tiny = {"tiny": run.p.sft["tiny"]} if "tiny" in run.p.sft else {}
    pretrain_text(blocks.build(PretrainConfig, out=run.out / "text", seed=run.seed, window=run.p.window, world="general",
                                 data=run.out / "data", **{**tiny, **run.p.pretrain}))


def perception(run: GeneralRun) -> None:
    """The perception warm-up: memory writing from the frames alone, from the text model. Its targets are the SFT
    split's *unmerged* entries (``data_unmerged``): each keyframe's own draft states every object it shows (a merged
    entry leaves out a static fact stated before, e.g. the light that is still red, which the frames do show)."""
    p, out = run.p, run.out
    init = {"init": out / "text" / "model"} if p.pretrain is not None else {}
    keep = {k: v for k, v in p.sft.items() if k in ("tiny", "batch_size", "micro_batches")}
    train_sft(run.mk_sft(data=out / "data_unmerged", out=out / "perception", task="perception", seed=run.seed,
                         window=p.window, skip_invalid=run.skip_invalid, **{**keep, **init, **p.perception}))


def perception_model(run: GeneralRun) -> tuple[Path, list[str]]:
    """(model the perception check reads, the stages it needs): the warmed-up model, else AD-Memo's SFT model."""
    if run.p.perception is not None:
        return run.out / "perception" / "model", []
    return run.out / "sft_ours" / "model", ["sft_ours"]


def check_perception(run: GeneralRun) -> None:
    """The perception check per family on the first test clips (OUT/general/check_perception/perception_check.json)."""
    from admemo.curation.graph import with_memory_variant
    from admemo.eval.general.perception import perception_by_family
    from admemo.models.loading import load_policy
    from admemo.schema.io import read_clips
    p, out = run.p, run.out
    model_dir, _ = perception_model(run)
    policy = load_policy(model_dir)
    policy.eval()
    clips = [with_memory_variant(c, "unmerged") for c in itertools.islice(read_clips(
        out / "data" / "test.parquet", on_invalid="skip" if run.skip_invalid else "raise"), p.perception_check.clips)]
    r = perception_by_family(policy, policy.agent_spec, clips, max_new_tokens=p.perception_check.max_new_tokens,
                             seed=run.seed, n_boot=max(200, int(p.eval.get("bootstrap", 1000))))
    (out / "check_perception").mkdir(parents=True, exist_ok=True)
    write_json(out / "check_perception" / "perception_check.json",
               {"clips": len(clips), "model": str(model_dir.relative_to(out)), **r})


def before_the_graph(run: GeneralRun, times: dict) -> list[str]:
    """The data builds and splits, the text pretraining and the perception warm-up, one after the other with every
    thread (every later stage starts from their outputs); returns their names."""
    out, p = run.out, run.p
    run_stage(out, "data", lambda: _build(run, out / "data", True), times)
    run_stage(out, "data_nograph", lambda: _build(run, out / "data_nograph", False), times)
    run_stage(out, "data_hard", lambda: hard_split(out / "data", out / "data_hard"), times)
    pre = ["data", "data_nograph", "data_hard"]
    if p.portability is not None or p.perception is not None:
        run_stage(out, "data_unmerged", lambda: unmerged_split(out / "data", out / "data_unmerged"), times)
        pre.append("data_unmerged")
    if p.pretrain is not None:
        run_stage(out, "text", lambda: pretrain(run), times)
        pre.append("text")
    if p.perception is not None:
        run_stage(out, "perception", lambda: perception(run), times)
        pre.append("perception")
    return pre


def run_graph(run: GeneralRun) -> tuple[dict[str, float], float]:
    """Run (or resume) every stage into ``run.out`` (e.g. OUT/general); returns the stage seconds and the
    ``time.perf_counter()`` of the start (the tables, :mod:`admemo.reproduce.general_report`, come next)."""
    out = run.out
    open_stages(out)
    t0 = time.perf_counter()
    times: dict[str, float] = {}
    pre = before_the_graph(run, times)
    order = run_stages(out, stage_graph(run), run.lanes)
    times.update({n: stage_seconds(out, n) for n in pre + order})
    return times, t0
