"""``admemo eval``: semi-closed-loop evaluation over the test split (Sec. 4.1 settings).

K rollouts per clip with their own memories (temperature 0.6, top-p 0.98), every metric of App. B.1
(ADE, FDE, corner distance, the stop metrics), MCQ accuracy over (clip, rollout) answers and decode
success rates per part, each with a clip-bootstrap 95% CI. Writes ``predictions.npz``
(docs/format.md), ``metrics.json``, ``metrics.md`` and ``written_memory.jsonl`` (one line per clip:
``clip_id``, the curated ``reference`` entries and, per rollout, the entries the model wrote at each
keyframe, oldest first, null where the memory block did not decode; in memory modes that write none the
rollouts hold the CoT or nulls), so the memory a model wrote can be read and analysed after the run.

Both embedded worlds (:func:`world_of`): all-way stop — keyframes before the ground-truth stop (the
ego's last stop in the clip, found with the App. B.1 rule that the metrics use: speed < 0.5 m/s for
>= 0.2 s; :func:`before_stop_mask`), Table 1's columns, the memory metrics of :mod:`admemo.eval.memory`, and
the same trajectory metrics on the *co-waiting keyframes* (:func:`waiting_mask`: the ego at rest at its line,
before it departs; ``predictions_waiting.npz``, ``metrics.json["waiting_keyframes"]``; not in the paper);
general driving — every keyframe (Sec. 4.3 reports all 145462 keyframes), Table 3's columns
(min/Avg./ML ADE and FDE, corner distance, MCQ), ``--question hard`` for the paper's test questions
(App. D.2: easy questions train, hard ones test), and the memory metrics reported as "n/a for this
world" (they read the all-way-stop arrival grammar).
"""

from __future__ import annotations

import dataclasses
import itertools
import logging
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np
import torch
from tqdm import tqdm

from admemo.agent.memory import MemoryMode
from admemo.agent.spec import resolve_eval_spec
from admemo.configfile import save_config
from admemo.blocks import RunIO, Sampling
from admemo.defaults import ROLLOUTS
from admemo.errors import AdmemoError
from admemo.eval.memory import memory_report, own_entries
from admemo.eval.memory_use import other_clip_memory
from admemo.eval.question_time import ask
from admemo.eval.teacher_forced import trajectory_nll
from admemo.geometry import METRICS, stop_runs, track_speeds
from admemo.metrics.core import MetricsConfig
from admemo.metrics.language import correct_mask
from admemo.metrics.predictions import metrics_from_predictions, save_predictions
from admemo.metrics.table import markdown_table
from admemo.models.card import record_eval
from admemo.models.loading import load_policy
from admemo.models.registry import check_frame_sizes
from admemo.rollout.engine import run_rollouts
from admemo.schema.clip import DT_S, FUTURE_STEPS, Clip, world_of
from admemo.schema.io import SkipReport, check_disjoint_splits, read_clips
from admemo.atomic import strict_json, write_json, write_jsonl
from admemo.training.common import environment

log = logging.getLogger(__name__)


@dataclass
class EvalConfig:
    """``admemo eval``: evaluate a model on the test split (the agent format comes from the model)."""

    model: Path
    """Saved model directory (its admemo_model.json gives the memory mode, horizon and format)."""
    io: RunIO = field(default_factory=RunIO)
    """Reads DATA/SPLIT.parquet (its first MAX_CLIPS clips); writes into OUT (default: MODEL/eval-<memory_mode>).
    Everything the eval writes is under OUT; only an OUT inside the model directory (the default) also adds the run
    to the model's card. The seed decides the rollouts and the bootstrap."""
    memory_mode: MemoryMode | None = None
    """Memory the prompts show (default: the model's). "reference" (an eval-time choice) feeds the curated text."""
    reference_kind: Literal["memory", "cot"] | None = None
    """With --memory-mode reference: curated memory (AD-Memo) or curated CoT (CoT-as-memory); default: "cot" for
    a model trained with CoT memory, else "memory"."""
    memory_from: Literal["same", "other"] = "same"
    """With --memory-mode reference: each clip's own curated text, or another test clip's (the memory-use check,
    :mod:`admemo.eval.memory_use`: do the outputs depend on what memory says?)."""
    rollouts: int = ROLLOUTS
    """K: rollouts per clip, each with its own memory."""
    horizon: int | None = None
    """Memory horizon T (entries; default: the model's window)."""
    sampling: Sampling = field(default_factory=Sampling)
    """Decoding of the rollouts."""
    split: str = "test"
    """Split file to evaluate (SPLIT.parquet in --data)."""
    clips_per_batch: int = 16
    """Clips rolled out together (memory vs speed)."""
    bootstrap: int = 1000
    """Bootstrap resamples over clips for the 95% CIs (0: none)."""
    name: str = "model"
    """Row name in the table and the model card."""
    keyframes: Literal["auto", "before_stop", "all"] = "auto"
    """Keyframes the trajectory metrics use: before the ground-truth stop (the all-way-stop setting), all of
    them (general driving), or auto: all for general-driving clips (:func:`world_of`), else before_stop."""
    question: Literal["as_built", "easy", "hard", "object", "past_anchor", "multi_hop"] = "as_built"
    """Which curated question each clip is asked (general driving, ``meta["questions"]``): as_built = the
    clip's ``mcq``; easy / hard / a kind = :func:`admemo.curation.graph.select_question` (a clip without
    one is still driven but asks no question; counted in metrics.json ``questions_missing``)."""
    wait_question: bool = True
    """All-way stop: also ask each clip's question at the last keyframe at which every asked vehicle still waits
    (the question that needs memory, :func:`admemo.curation.allway.waiting_question`; metric ``mcq_acc_wait``, over
    the clips that have such a keyframe; :mod:`admemo.eval.question_time`). Its answers come from their own
    generator, so the other metrics are the same without it."""
    blank_question_frames: bool = False
    """Also ask the question(s) with every frame black (``mcq_acc_blank``, ``mcq_acc_wait_blank``): with memory mode
    none, the frames-only check's floor (what the question alone gives)."""
    teacher_forced: bool = False
    """Also score the curated driving responses under teacher forcing (:mod:`admemo.eval.teacher_forced`): the
    expert trajectory's NLL per token, per keyframe (``traj_nll_tf`` in the predictions files and metrics). One
    more forward pass per keyframe; says whether the trajectory is learned, apart from sampling and own memory."""
    sampling_seeds: Literal["shared", "per_request"] = "shared"
    """Randomness of the rollouts: ``shared``, one generator over all batches in order; ``per_request``, one seed per
    (clip, rollout, step) from ``--seed`` (:func:`admemo.rollout.engine.request_seed`): results then do not depend
    on ``--clips-per-batch`` nor on where a batch runs (``--ray`` needs it)."""
    ray: str | None = None
    """Roll out each batch of ``--clips-per-batch`` clips as a Ray task (``--ray`` alone: Ray's default cluster;
    ``--ray ADDRESS``; :mod:`admemo.distributed.ray_tasks`): the tasks load ``--model``, the metrics and files are
    the local path's. Needs ``--sampling-seeds per_request``."""

    def __post_init__(self):
        from admemo import checks
        checks.choice(self, "memory_mode", MemoryMode)
        checks.at_least(self, 1, "rollouts", "clips_per_batch")
        checks.at_least(self, 0, "horizon", "bootstrap")
        if self.ray is not None and self.sampling_seeds != "per_request":
            raise AdmemoError("--ray needs --sampling-seeds per_request (a shared generator makes each batch depend on "
                              "the ones before it)")
        if self.reference_kind == "cot" and self.memory_mode is not MemoryMode.reference:
            checks.fail(self, "reference_kind", "'memory' (or unset) unless memory_mode is 'reference' (it picks the "
                        "reference text)", self.reference_kind)

    def run(self) -> dict:
        return evaluate(self)


def batch_rollouts(job):
    """The rollouts of one eval batch, as a Ray task runs them: ``job`` = (model dir, spec, clips, K, temperature,
    top-p, seed, max new tokens). The model is loaded once per worker process; prompts (frames) are dropped from
    the records sent back (nothing after the rollouts reads them)."""
    model_dir, spec, batch, k, temperature, top_p, seed, max_new = job
    key = str(model_dir)
    if _WORKER_POLICY.get("key") != key:
        _WORKER_POLICY.update(key=key, policy=load_policy(model_dir).eval())
    res = run_rollouts(_WORKER_POLICY["policy"], spec, batch, k, temperature, top_p, None, max_new, seed=seed)
    for r in res.records:
        r.prompt = None
    return res


_WORKER_POLICY: dict = {}


GENERAL_KEYS = ["min_ade", "avg_ade", "ml_ade", "min_fde", "avg_fde", "ml_fde", "corner", "mcq_acc", "mcq_acc_letter",
                "decode_rate"]
"""Table 3's columns (general driving) and the decode rate."""
MEMORY_NA = ("n/a for this world: the memory fidelity metrics and the rule-based reader read the all-way-stop "
             "arrival grammar (admemo.eval.memory); general-driving memory has its own grammar")


def select_questions(clips: list[Clip], which: str) -> tuple[list[Clip], int]:
    """Clips with their ``which`` question as ``mcq`` (:func:`admemo.curation.graph.select_question`); a clip
    without one keeps its driving and asks nothing (mcq None). Returns (clips, number without one)."""
    if which == "as_built":
        return clips, 0
    from admemo.curation.graph import CurationSkip, select_question
    out, missing = [], 0
    for c in clips:
        if "questions" not in (c.meta or {}):
            raise AdmemoError(f"--question {which}: clip {c.clip_id!r} has no meta['questions'] (not curated by the "
                              "decision-graph pipeline); use --question as_built")
        try:
            out.append(select_question(c, which))
        except CurationSkip:
            out.append(dataclasses.replace(c, mcq=None))
            missing += 1
    return out, missing


def _check_token_budget(policy, spec, clips: list[Clip], max_new_tokens: int, n: int = 8) -> None:
    """Warn when curated driving responses (CoT + memory + trajectory) of the first ``n`` clips are longer than
    ``max_new_tokens``: such rollouts are cut before the trajectory and count as decode failures (general-driving
    memory entries are longer than all-way-stop ones)."""
    from admemo.agent.prompts import driving_target
    encode = getattr(policy, "encode_response", None)
    if encode is None:
        return
    mem = None if spec.memory_mode.writes_memory else ""  # as the SFT targets (training.samples)
    lens = [len(encode(driving_target(spec, c, k, mem))) for c in clips[:n] for k in range(len(c.keyframes))]
    over = sum(x > max_new_tokens for x in lens)
    if over:
        log.warning("eval: %d of %d curated driving responses (first %d clips) are longer than --max-new-tokens %d "
                    "(longest %d tokens): rollouts that long are cut and count as decode failures", over, len(lens),
                    min(n, len(clips)), max_new_tokens, max(lens))


def before_stop_mask(clip: Clip) -> np.ndarray:
    """(n,) bool: keyframes whose t0 is before the ego's (last) ground-truth stop starts.

    The stop is App. B.1's (``geometry.METRICS``: speed < 0.5 m/s for >= 0.2 s), on the speeds the
    metrics use: finite differences of the ego positions at 10 Hz. Timeline speed sample ``s`` covers
    ``(t_{s-1}, t_s]``, so a stop run starting at sample ``s`` starts at ``t_{s-1}``, and keyframe ``t0``
    is before it when ``index < s - 1`` (the metrics' "stop starts after t0": first stop sample >= 1).
    The last stop is the one at the crossing (earlier ones are queueing).
    """
    run = _crossing_stop(clip)
    if run is None:
        return np.zeros(len(clip.keyframes), bool)
    return np.array([kf.index < run[0] - 1 for kf in clip.keyframes], bool)


def waiting_mask(clip: Clip) -> np.ndarray:
    """(n,) bool: keyframes at which the ego is at rest at the crossing and its ground-truth future starts with
    that stop (admemo's *co-waiting keyframes*; not in the paper).

    Same stop and sample convention as :func:`before_stop_mask`: the last stop run ``[s, e)`` (speed samples)
    covers ``t0`` of keyframe ``i`` when ``i >= s - 1``, and the future's first stop starts at its first sample
    when at least the rule's minimum duration of the run remains after ``t0`` (``e - (i + 1) >= min_samples``).
    These are the keyframes where two vehicles may stand at their lines together and the current frame alone
    may not reveal who arrived first (App. D.1's memory proxy): the ego's departure then depends on the order.
    The metrics count them with ``MetricsConfig(stop_phase="waiting")`` (:data:`WAITING_METRICS`).
    """
    run = _crossing_stop(clip)
    if run is None:
        return np.zeros(len(clip.keyframes), bool)
    s, e = run
    need = METRICS.min_samples(DT_S)
    return np.array([kf.index >= s - 1 and e - (kf.index + 1) >= need for kf in clip.keyframes], bool)


def _crossing_stop(clip: Clip) -> tuple[int, int] | None:
    """The ego's last stop run ``(start, end)`` (speed samples, end exclusive): the stop at the crossing."""
    runs = stop_runs(track_speeds(clip.ego.xyz_m[:, :2]), METRICS, valid=np.asarray(clip.ego.valid, bool))
    return runs[-1] if runs else None


WAITING_METRICS = MetricsConfig(stop_phase="waiting")
"""Metric thresholds of the co-waiting keyframes (:func:`waiting_mask`): App. B.1's, stop metrics at rest at t0."""
WAITING_KEYS = ["min_ade", "avg_ade", "ml_ade", "go_sr", "d_dur"]
"""The columns that mean something on co-waiting keyframes (Go SR: departs when the expert does; Delta_dur: error
of the remaining wait)."""


def evaluate(cfg: EvalConfig, policy=None) -> dict:
    """Evaluate ``cfg.model`` (or ``policy``) on ``cfg.split``; writes the files of the module docstring and returns
    the summary as ``metrics.json`` holds it (strict JSON: a metric with no value is None, not NaN), so a fresh run
    and a file read back give the same dict."""
    policy = policy or load_policy(cfg.model)
    policy.eval()
    spec = resolve_eval_spec(policy, cfg)
    cfg = dataclasses.replace(cfg, memory_mode=spec.memory_mode, horizon=spec.window, reference_kind=spec.reference_kind)
    out = cfg.io.out or Path(cfg.model) / f"eval-{cfg.memory_mode}"
    out.mkdir(parents=True, exist_ok=True)
    save_config(out / "eval_config.json", cfg, command="eval")
    report = SkipReport()
    check_disjoint_splits(cfg.io.data)  # a clip also in sft/rl would be scored as test
    clips = list(itertools.islice(read_clips(cfg.io.data / f"{cfg.split}.parquet", on_invalid="skip" if cfg.io.skip_invalid else "raise",
                                             report=report), cfg.io.max_clips))
    if not clips:
        raise AdmemoError(f"no clips to evaluate in {cfg.io.data / f'{cfg.split}.parquet'}" + (f" ({report.summary()})" if report.count else ""))
    check_frame_sizes(policy, clips[0], spec)
    worlds = sorted({world_of(c) for c in clips})
    if len(worlds) > 1:
        raise AdmemoError(f"{cfg.io.data / f'{cfg.split}.parquet'}: mixes all-way-stop and general-driving clips; "
                          "evaluate each world's clips separately")
    world = worlds[0]
    clips, questions_missing = select_questions(clips, cfg.question)
    truth = clips  # memory metrics and written_memory.jsonl compare with each clip's own curated memory
    if cfg.memory_from == "other":
        if cfg.memory_mode is not MemoryMode.reference:
            raise AdmemoError(f"--memory-from other swaps the curated memory between clips: it needs --memory-mode "
                              f"reference, got {str(cfg.memory_mode)!r}")
        clips = other_clip_memory(clips)
    rule = cfg.keyframes if cfg.keyframes != "auto" else ("all" if world == "general" else "before_stop")
    _check_token_budget(policy, spec, clips, cfg.sampling.max_new_tokens)
    gen = torch.Generator().manual_seed(cfg.io.seed)
    variants = [v for v, on in (("wait", cfg.wait_question and world == "allway"), ("blank", cfg.blank_question_frames),
                                ("wait_blank", cfg.blank_question_frames and cfg.wait_question and world == "allway")) if on]
    gen_q = torch.Generator().manual_seed(int(np.random.SeedSequence([cfg.io.seed, 1]).generate_state(1)[0]))
    asked: dict[str, list] = {v: [] for v in variants}  # variant -> [(clip index, chosen (K,), correct, n options)]
    K = cfg.rollouts
    pred, gt, lp, valid, cidx, sel, wait = [], [], [], [], [], [], []
    chosen, by_letter, correct, n_opts, mcq_clip, ok = [], [], [], [], [], []
    own: list = []
    bar = tqdm(total=len(clips), desc=f"eval[{cfg.memory_mode}]", unit="clip")
    starts = list(range(0, len(clips), cfg.clips_per_batch))
    seed = cfg.io.seed if cfg.sampling_seeds == "per_request" else None
    remote = None
    if cfg.ray is not None:  # every batch's rollouts as a Ray task, the rest as below
        from admemo.distributed.ray_tasks import ray_map
        remote = ray_map(batch_rollouts, [(cfg.model, spec, clips[b0:b0 + cfg.clips_per_batch], K, cfg.sampling.temperature, cfg.sampling.top_p,
                                           seed, cfg.sampling.max_new_tokens) for b0 in starts], cfg.ray, torch.get_num_threads())
    for bi, b0 in enumerate(starts):
        batch = clips[b0:b0 + cfg.clips_per_batch]
        res = remote[bi] if remote is not None else run_rollouts(
            policy, spec, batch, K, cfg.sampling.temperature, cfg.sampling.top_p, None if seed is not None else gen, cfg.sampling.max_new_tokens,
            seed=seed)
        own.extend(own_entries(res))  # each rollout's written memory, for the memory metrics (H5b)
        for c, clip in enumerate(batch):
            n = len(clip.keyframes)
            p = np.zeros((n, K, FUTURE_STEPS, 2))
            v = np.zeros((n, K), bool)
            l = np.zeros((n, K))
            for r in res.driving(c):
                if r.traj_xy is not None:
                    p[r.step, r.rollout], v[r.step, r.rollout] = r.traj_xy, True
                l[r.step, r.rollout] = sum(r.logps)
                ok.extend(s == "ok" for key, s in r.status.items() if key in ("cot", "memory", "traj"))
            pred.append(p), valid.append(v), lp.append(l)
            gt.append(np.stack([kf.future_xy_m for kf in clip.keyframes]))
            cidx.append(np.full(n, b0 + c)), sel.append(before_stop_mask(clip) if rule == "before_stop" else np.ones(n, bool))
            wait.append(waiting_mask(clip) if world == "allway" else np.zeros(n, bool))
            if clip.mcq is not None:
                ans, letter = np.full(K, -1), np.full(K, -1)
                for r in res.records:
                    if r.clip == c and r.step < 0:
                        ans[r.rollout], letter[r.rollout] = r.answer, r.answer_letter
                        ok.append(r.status.get("answer") == "ok")
                chosen.append(ans), by_letter.append(letter)
                correct.append(clip.mcq.correct)
                n_opts.append(len(clip.mcq.options))
                mcq_clip.append(b0 + c)
        for v in variants:  # the question at another moment / with blank frames (admemo.eval.question_time)
            for a in ask(policy, spec, res, v, cfg.sampling.temperature, cfg.sampling.top_p, gen_q, cfg.sampling.max_new_tokens,
                         truth[b0:b0 + len(batch)]):
                asked[v].append((b0 + a.clip, a.chosen, a.question.mcq.correct, len(a.question.mcq.options)))
        bar.update(len(batch))
    bar.close()
    allkf = {"pred_xy": np.concatenate(pred), "gt_xy": np.concatenate(gt), "logp": np.concatenate(lp),
             "pred_valid": np.concatenate(valid), "clip_index": np.concatenate(cidx)}
    if cfg.teacher_forced:
        allkf["traj_nll_tf"] = np.concatenate(trajectory_nll(policy, spec, clips))
    m = np.concatenate(sel)
    arrays = {k: v[m] for k, v in allkf.items()}
    # MCQ: (C, K) chosen indices and a (C, O) bool mask, O = the most options of any question (padding is False)
    arrays.update(mcq_chosen=np.array(chosen, np.int64).reshape(-1, K), mcq_correct=correct_mask(correct, n_opts),
                  mcq_clip_index=np.array(mcq_clip, np.int64), decode_ok=np.array(ok, bool))
    if world == "general" and chosen:  # the letter alone beside the scored answer (agent.prompts.answer_choice)
        arrays.update(mcq_chosen_letter=np.array(by_letter, np.int64).reshape(-1, K), mcq_correct_letter=arrays["mcq_correct"],
                      mcq_clip_index_letter=arrays["mcq_clip_index"])
    for v, rows in asked.items():
        arrays.update({f"mcq_chosen_{v}": np.array([r[1] for r in rows], np.int64).reshape(-1, K),
                       f"mcq_correct_{v}": correct_mask([r[2] for r in rows], [r[3] for r in rows]),
                       f"mcq_clip_index_{v}": np.array([r[0] for r in rows], np.int64)})
    save_predictions(out / "predictions.npz", **arrays)
    save_predictions(out / "predictions_all_keyframes.npz", **allkf)  # every keyframe, for figures and subsets
    write_jsonl(out / "written_memory.jsonl", [{"clip_id": c.clip_id, "reference": [kf.memory for kf in c.keyframes],
                                                "rollouts": o} for c, o in zip(truth, own)])
    res_m, cis = metrics_from_predictions(arrays, n_boot=cfg.bootstrap, seed=cfg.io.seed)
    # -- memory itself (admemo.eval.memory): fidelity of the written memory, rule-based reader
    memory_error = None
    if world == "allway":
        try:
            mem_m, mem_ci = memory_report(truth, own, spec, cfg.bootstrap, cfg.io.seed)
            res_m.update(mem_m), cis.update(mem_ci)
        except ValueError as e:  # reference memory outside the grammar (a dataset built before it): say so, keep the rest
            memory_error = str(e)
            log.warning("eval: no memory metrics: %s", e)
    # -- end of memory metrics
    all_m, _ = metrics_from_predictions({**allkf, "decode_ok": arrays["decode_ok"]})
    keys = GENERAL_KEYS if world == "general" else None
    table = markdown_table({cfg.name: res_m}, keys, cis={cfg.name: cis} if cis else None)
    (out / "metrics.md").write_text(table + "\n" + (f"\nMemory metrics: {MEMORY_NA}.\n" if world == "general" else ""))
    summary = {"metrics": res_m, "ci95": cis, "all_keyframes": all_m, "keyframes_evaluated": int(m.sum()),
               "keyframe_rule": rule, "world": world, "question": cfg.question, "questions_missing": questions_missing,
               "clips": len(clips), "memory_mode": cfg.memory_mode, "rollouts": K, "horizon": cfg.horizon,
               "questions_by_variant": {"end": len(chosen), **{v: len(r) for v, r in asked.items()}}}
    if rule == "before_stop":
        summary["keyframes_before_stop"] = int(m.sum())
    w = np.concatenate(wait)
    if w.any():  # all-way stop: the co-waiting keyframes (waiting_mask), their own predictions file and metrics
        warr = {k: v[w] for k, v in allkf.items()}
        save_predictions(out / "predictions_waiting.npz", **warr)
        wm, wci = metrics_from_predictions(warr, WAITING_METRICS, n_boot=cfg.bootstrap, seed=cfg.io.seed)
        summary["waiting_keyframes"] = {"metrics": wm, "ci95": wci, "keyframes": int(w.sum())}
    if world == "general":
        summary["memory_metrics"] = MEMORY_NA
    if memory_error:
        summary["memory_metrics_error"] = memory_error
    write_json(out / "metrics.json", {**summary, "environment": environment()})  # what the numbers depend on
    summary = strict_json(summary)  # the caller gets what metrics.json holds (a NaN as None), fresh or read back
    print(table)
    if report.count:
        log.warning("eval: %s", report.summary())
    if Path(out).resolve().is_relative_to(Path(cfg.model).resolve()):  # --out elsewhere: the model dir is not touched
        record_eval(cfg.model, out, {**summary, "reference_kind": cfg.reference_kind}, cfg.name, cfg.split)
    return summary
