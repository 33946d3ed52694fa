"""Resumable, parallel, sharded dataset builds: the machinery shared by ``data allway`` and ``data general``.

A :class:`Recipe` says how to make clip ``i`` of a seed (and which exceptions are counted skips);
:func:`build` runs shards of ``cfg.shard_size`` scenario seeds. Each shard is written to
``OUT/shards/`` as soon as it is finished (Parquet, then a JSON record of accepted / skipped counts;
both atomic), so a killed build resumes where it stopped. A shard whose record or file is unreadable
(truncated, checksum failure) is rebuilt, with a warning naming it (scenarios are seeded, so the
rebuild is identical). Skips are counted by reason; an OSError (out of disk space) is an error
naming the shard, never a skip; so is a :class:`~admemo.errors.StopRun` (an endpoint's circuit breaker): the
job stops, finished shards kept; any other exception is logged and counted as ``error:<Type>``. A build whose
first ``NO_CLIP_AFTER`` scenarios gave no clip stops, naming the skip reasons. ``OUT/run.json`` records the build
(:mod:`admemo.runid`): another seed, world or command into the same directory is refused before a shard is
added, and so is a second process building into it.
Progress is per clip; the end-of-job summary goes to the recipe's logger.

Splits (docs/design.md "Splits, test worlds and claims"): the first ``clips`` accepted clips of ``seed`` (in seed
order) go to the SFT / RL / validation splits 60/20/20 by a seeded permutation; the **test** split is a second
world, built the same way from the scenario seeds of ``test_seed`` (``OUT/test_world/shards/``), as many clips as
the validation split. Validation is for every development choice; the test world, from a seed no development run
uses, only for claims. No clip is in two splits (different seeds give different scenarios and clip ids).

``cfg`` is the command's config: it needs ``out``, ``clips``, ``seed``, ``test_seed``, ``workers``, ``shard_size``; with
``ray`` (not None) the shards run as Ray tasks instead of pool processes (:mod:`admemo.distributed.ray_tasks`; the
same shards, the same files).
"""

from __future__ import annotations

import dataclasses
import errno
import functools
import json
import logging
import multiprocessing as mp
import os
import queue
from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np
from tqdm import tqdm

from admemo import runid
from admemo.atomic import write_json
from admemo.data.card import write_card
from admemo.data.splits import SPLIT_NAMES, dev_assignment, split_sizes, test_seed_of, write_splits
from admemo.errors import AdmemoError, StopRun
from admemo.logs import JobSummary
from admemo.schema.io import ClipWriter, open_clip_file, read_clips

SPLITS = (("sft", 0.6), ("rl", 0.2), ("test", 0.2))
"""The three-way split of real-data builds (``data pai``: its clips are split as they come; no test world)."""
log = logging.getLogger("admemo.data.builder")


@dataclass(frozen=True)
class Recipe:
    """How a build makes its clips. ``make_clip(seed, i, cfg)`` returns a validated clip or raises one of
    ``skips`` (each with a ``reason`` attribute); ``manifest(cfg)`` gives the manifest's extra fields.
    Functions must be module-level (they go to worker processes)."""

    name: str  # "data allway": the summary's prefix
    desc: str  # progress bar label
    logger: str  # logger name
    make_clip: Callable
    skips: tuple
    manifest: Callable
    preflight: Callable | None = None
    """``preflight(cfg)`` runs once before any shard (e.g. refuse an unreachable endpoint); None = nothing."""


def scenario_seed(seed: int, i: int) -> int:
    return int(np.random.SeedSequence([seed, i]).generate_state(1)[0])


_PROGRESS = None
"""In pool workers: a queue of per-scenario events (1 = clip accepted, 0 = skipped) for the progress bar."""


def _init_worker(q) -> None:
    global _PROGRESS
    _PROGRESS = q


def _tick(ok: bool, on_clip=None) -> None:
    if on_clip is not None:
        on_clip(ok)
    elif _PROGRESS is not None:
        _PROGRESS.put(int(ok))


def write_error(path: Path, e: OSError) -> AdmemoError:
    why = "out of disk space" if getattr(e, "errno", None) == errno.ENOSPC or "No space left" in str(e) else "write failed"
    return AdmemoError(f"{path}: {why} while writing the shard ({e}); finished shards are kept, "
                       f"rerun the same command to resume")


def done_shard(path: Path, info: Path, logger: logging.Logger = log) -> tuple[int, dict] | None:
    """(accepted, skipped) of a finished shard, or None (with a warning) if it must be rebuilt."""
    if not (info.exists() and path.exists()):
        return None
    try:
        d = json.loads(info.read_text())
        accepted, skipped = int(d["accepted"]), {str(k): int(v) for k, v in d["skipped"].items()}
    except (OSError, ValueError, KeyError, TypeError, AttributeError) as e:
        logger.warning("%s: unreadable shard record (%s); rebuilding the shard", info, e)
        return None
    try:
        n = open_clip_file(path).metadata.num_rows
    except AdmemoError as e:
        logger.warning("%s; rebuilding the shard", e)
        return None
    if n != accepted:
        logger.warning("%s: has %d clips but its record says %d; rebuilding the shard", path, n, accepted)
        return None
    return accepted, skipped


def run_shard(recipe: Recipe, args, on_clip=None) -> tuple[int, int, dict]:
    """Build shard ``k`` (scenarios k*shard_size ...) unless it is already done; returns (k, accepted, skipped)."""
    k, cfg = args
    logger = logging.getLogger(recipe.logger)
    path = cfg.out / "shards" / f"shard-{k:05d}.parquet"
    info = path.with_suffix(".json")
    done = done_shard(path, info, logger)
    if done is not None:
        for _ in range(done[0]):
            _tick(True, on_clip)
        return k, done[0], done[1]
    info.unlink(missing_ok=True)
    skipped: Counter = Counter()
    try:
        with ClipWriter(path) as w:
            for i in range(k * cfg.shard_size, (k + 1) * cfg.shard_size):
                try:
                    clip = recipe.make_clip(cfg.seed, i, cfg)
                except recipe.skips as e:
                    skipped[e.reason] += 1
                    _tick(False, on_clip)
                    continue
                except (OSError, MemoryError, StopRun):  # the job stops (finished shards are kept)
                    raise
                except Exception as e:  # noqa: BLE001 - a bug or bad scenario must not lose the shard
                    skipped[f"error:{type(e).__name__}"] += 1
                    logger.warning("scenario %d (seed %d) failed: %s: %s", i, cfg.seed, type(e).__name__, e)
                    _tick(False, on_clip)
                    continue
                w.write(clip)
                _tick(True, on_clip)
        tmp = info.with_suffix(".json.tmp")
        tmp.write_text(json.dumps({"accepted": w.count, "skipped": dict(skipped)}))
        os.replace(tmp, info)  # the record appears only complete, after the shard itself
    except OSError as e:
        raise write_error(path, e) from e
    return k, w.count, dict(skipped)


def test_world_config(cfg):
    """The build config of the test world: ``cfg`` with ``seed = test_seed``, as many clips as the validation
    split, written under ``OUT/test_world`` (its own shards)."""
    return dataclasses.replace(cfg, out=cfg.out / "test_world", seed=test_seed_of(cfg),
                               clips=max(split_sizes(cfg.clips)["test"], 1), test_seed=None)


NO_CLIP_AFTER = 200
"""A build whose first this-many scenarios gave no clip stops with an error naming the skip reasons (the world
settings or the annotator make every scenario fail; a working build accepts most of its first shard)."""
IDENTITY_IGNORE = ("out", "workers", "clips", "endpoint")
"""Build fields that do not change which clips a shard holds (a resume may change them; see admemo.runid)."""


def build(recipe: Recipe, cfg) -> dict:
    """Build (or resume) the dataset: the development seed's shards, then the test world's; logs progress per clip
    and an end-of-job summary. Returns the manifest."""
    with runid.claim(cfg.out, recipe.name, cfg, IDENTITY_IGNORE):
        if recipe.preflight is not None:
            recipe.preflight(cfg)
        return _build(recipe, cfg)


def _build(recipe: Recipe, cfg) -> dict:
    tcfg = test_world_config(cfg)
    dev = build_shards(recipe, cfg)
    test = build_shards(recipe, tcfg, "test world: ")
    return finalise(recipe, cfg, *dev, tcfg, *test)


def build_shards(recipe: Recipe, cfg, label: str = "") -> tuple[list[int], dict]:
    """Build (or resume) shards of ``cfg.seed`` under ``cfg.out / "shards"`` until ``cfg.clips`` clips are accepted;
    returns (shard numbers, skip counts)."""
    cfg.out.mkdir(parents=True, exist_ok=True)
    (cfg.out / "shards").mkdir(exist_ok=True)
    accepted, skipped, done = 0, Counter(), []
    bar = tqdm(total=cfg.clips, desc=label + recipe.desc, unit="clip")
    tried = [0, 0]  # scenarios seen, skipped (for the bar)

    def on_clip(ok: bool) -> None:
        tried[0] += 1
        tried[1] += not ok
        if ok and bar.n < cfg.clips:
            bar.update(1)
        bar.set_postfix(scenarios=tried[0], skipped=tried[1], refresh=False)

    k_next = 0
    ctx = mp.get_context("fork") if cfg.workers > 1 and getattr(cfg, "ray", None) is None else None
    q = ctx.Queue() if ctx else None
    pool = ctx.Pool(cfg.workers, initializer=_init_worker, initargs=(q,)) if ctx else None
    job = functools.partial(run_shard, recipe)

    def drain() -> None:
        while q is not None:
            try:
                on_clip(bool(q.get_nowait()))
            except queue.Empty:
                return

    try:
        while accepted < cfg.clips:
            need = cfg.clips - accepted
            n_shards = max(cfg.workers, int(np.ceil(need / (cfg.shard_size * 0.8))))
            jobs = [(k, cfg) for k in range(k_next, k_next + n_shards)]
            k_next += n_shards
            if getattr(cfg, "ray", None) is not None:  # shards as Ray tasks (admemo.distributed.ray_tasks)
                from admemo.distributed.ray_tasks import ray_map
                results = ray_map(job, jobs, cfg.ray, on_done=lambda r: [on_clip(True) for _ in range(r[1])])
            elif pool:
                it = pool.imap(job, jobs)
                results = []
                while len(results) < len(jobs):
                    try:
                        results.append(it.next(timeout=0.2))
                    except mp.TimeoutError:
                        pass
                    drain()
            else:
                results = [run_shard(recipe, j, on_clip) for j in jobs]
            for k, n_ok, sk in results:
                done.append(k)
                accepted += n_ok
                skipped.update(sk)
            if accepted == 0 and k_next * cfg.shard_size >= NO_CLIP_AFTER:
                raise AdmemoError(f"{cfg.out}: none of the first {k_next * cfg.shard_size} scenarios gave a clip "
                                  f"(skipped: {_top(skipped)}); check the world settings (--world.*) and the annotator")
            if k_next > 100 * (cfg.clips // cfg.shard_size + 1):
                raise AdmemoError(f"{cfg.out}: accepted only {accepted} clips after {k_next} shards: {_top(skipped)}")
        drain()
    finally:
        bar.close()
        if pool:
            pool.close()
            pool.join()
    return sorted(done), dict(skipped)


def _top(skipped: Counter, n: int = 5) -> str:
    return ", ".join(f"{r} x{c}" for r, c in skipped.most_common(n)) or "nothing"


def read_shard(recipe: Recipe, cfg, k: int) -> list:
    """All clips of shard ``k``; a shard that turns out corrupt (checksums, truncation) is rebuilt once."""
    path = cfg.out / "shards" / f"shard-{k:05d}.parquet"
    try:
        return list(read_clips(path))
    except AdmemoError as e:
        logging.getLogger(recipe.logger).warning("%s; rebuilding the shard", e)
    path.unlink(missing_ok=True)
    path.with_suffix(".json").unlink(missing_ok=True)
    run_shard(recipe, (k, cfg))
    return list(read_clips(path))


def _first_clips(recipe: Recipe, cfg, shards: list[int], n: int):
    """The first ``n`` accepted clips of ``shards`` (seed order)."""
    i = 0
    for k in shards:
        if i >= n:
            return
        for clip in read_shard(recipe, cfg, k):
            if i >= n:
                return
            yield clip
            i += 1


def finalise(recipe: Recipe, cfg, shards: list[int], skipped: dict, tcfg, test_shards: list[int],
             test_skipped: dict) -> dict:
    """Write the first ``clips`` accepted clips (seed order) into the SFT / RL / validation splits (the seeded
    permutation of :func:`split_sizes`), the test world's first clips into the test split, the manifest and the
    card."""
    sizes = split_sizes(cfg.clips)
    split_of = dev_assignment(cfg.clips, cfg.seed)

    def assigned():
        for i, clip in enumerate(_first_clips(recipe, cfg, shards, cfg.clips)):
            yield split_of[i], clip
        for clip in _first_clips(recipe, tcfg, test_shards, sizes["test"]):
            yield "test", clip

    counts = write_splits(cfg.out, list(SPLIT_NAMES), assigned())
    manifest = {"clips": cfg.clips, "seed": cfg.seed, "test_seed": tcfg.seed, "splits": counts, "skipped": skipped,
                "attempted": len(shards) * cfg.shard_size, "test_skipped": test_skipped,
                "test_attempted": len(test_shards) * cfg.shard_size, **recipe.manifest(cfg)}
    write_json(cfg.out / "manifest.json", manifest)
    write_card(cfg.out, manifest)  # README.md: dataset card, so datasets.load_dataset(out) gives the four splits
    summary = JobSummary(recipe.name)
    for name in counts:
        summary.wrote(f"{name} clips", cfg.out / f"{name}.parquet", counts[name])
    summary.wrote("manifest", cfg.out / "manifest.json")
    summary.tried = (f"{manifest['attempted']} scenarios in {len(shards)} shards ({cfg.out / 'shards'}); test world "
                     f"(seed {tcfg.seed}): {manifest['test_attempted']} in {len(test_shards)} ({tcfg.out / 'shards'})")
    for reason, n in (Counter(skipped) + Counter(test_skipped)).items():
        summary.skip(reason, n)
    summary.log(logging.getLogger(recipe.logger))
    return manifest
