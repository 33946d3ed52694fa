"""Dataset builder for the embedded all-way-stop world: simulate -> curate (from tracks) -> render.

Work is done in shards of ``shard_size`` scenario seeds; each shard is written to
``OUT/shards/`` as soon as it is finished (Parquet, then a JSON record of accepted / skipped
counts; both atomic), so a killed build resumes where it stopped. A shard whose record or file is
unreadable (truncated, checksum failure) is rebuilt, with a warning naming it (scenarios are
seeded, so the rebuild is identical). Curation skips are counted by reason; an OSError (out of
disk space) is an error naming the shard, never a skip. Progress is per clip; the end-of-job
summary (what was written where, scenarios tried, skips by reason) goes to ``logging``.
The final step assigns the first ``clips`` accepted clips (in seed order) to the SFT / RL / test
splits 60/20/20 by a seeded permutation (no clip in two splits).
"""

from __future__ import annotations

import dataclasses
import errno
import json
import logging
import multiprocessing as mp
import os
import queue
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from tqdm import tqdm

from admemo.curation.allway import CurationSkip, curate_allway
from admemo.data.card import write_card
from admemo.data.splits import write_splits
from admemo.errors import AdmemoError
from admemo.logs import JobSummary
from admemo.schema.io import ClipWriter, open_clip_file, read_clips
from admemo.sim.camera import default_rig
from admemo.sim.render import TINY, render_rig
from admemo.sim.world import WorldConfig, scenario_to_clip, simulate

SPLITS = (("sft", 0.6), ("rl", 0.2), ("test", 0.2))
log = logging.getLogger("admemo.data.allway")


@dataclass
class BuildConfig:
    """``admemo data allway``: build the all-way-stop dataset."""

    out: Path = Path("data/allway")
    """Output directory (sft.parquet, rl.parquet, test.parquet, manifest.json)."""
    clips: int = 1000
    """Number of accepted clips to keep."""
    seed: int = 0
    """Seed of the scenario seeds (scenario i simulates with SeedSequence([seed, i]))."""
    workers: int = 1
    """Worker processes (shards run in parallel)."""
    width: int = TINY[0]
    """Rendered frame width (pixels)."""
    height: int = TINY[1]
    """Rendered frame height (pixels)."""
    hfov_deg: float = 90.0
    """Horizontal field of view of the camera (degrees, in (0, 180))."""
    shard_size: int = 50
    """Scenario seeds per shard (the unit of resume and of parallel work)."""
    world: WorldConfig = field(default_factory=WorldConfig)
    """The simulated world (intersection, traffic, cameras)."""

    def __post_init__(self):
        from admemo.cli import checks
        checks.at_least(self, 1, "clips", "workers", "width", "height", "shard_size")
        if not 0 < self.hfov_deg < 180:
            checks.fail("hfov_deg", "in (0, 180) degrees", self.hfov_deg)

    def run(self) -> dict:
        return build(self)


def scenario_seed(seed: int, i: int) -> int:
    return int(np.random.SeedSequence([seed, i]).generate_state(1)[0])


def make_clip(seed: int, i: int, cfg: BuildConfig):
    """Simulate, curate and render scenario ``i``; returns the clip or raises CurationSkip."""
    s = scenario_seed(seed, i)
    try:
        sc = simulate(s, cfg.world)
    except RuntimeError as e:
        raise CurationSkip(f"aws-{seed}-{i:06d}", "sim_failed", str(e)) from e
    rig = default_rig(cfg.width, cfg.height, cfg.world.cameras, cfg.world.side_frames)
    clip = curate_allway(scenario_to_clip(sc, f"aws-{seed}-{i:06d}"), seed, rig)
    cams, fpc = render_rig(clip, sc.intersection, rig)
    return dataclasses.replace(clip, cameras=cams, meta=dict(clip.meta, frames_per_camera=fpc)).validate()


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


def _write_error(path: Path, e: OSError) -> AdmemoError:
    why = "out of disk space" if getattr(e, "errno", None) == errno.ENOSPC or "No space left" in str(e) else "write failed"
    return AdmemoError(f"{path}: {why} while writing the shard ({e}); finished shards are kept, "
                       f"rerun the same command to resume")


def _done_shard(path: Path, info: Path) -> tuple[int, dict] | None:
    """(accepted, skipped) of a finished shard, or None (with a warning) if it must be rebuilt."""
    if not (info.exists() and path.exists()):
        return None
    try:
        d = json.loads(info.read_text())
        accepted, skipped = int(d["accepted"]), {str(k): int(v) for k, v in d["skipped"].items()}
    except (OSError, ValueError, KeyError, TypeError, AttributeError) as e:
        log.warning("%s: unreadable shard record (%s); rebuilding the shard", info, e)
        return None
    try:
        n = open_clip_file(path).metadata.num_rows
    except AdmemoError as e:
        log.warning("%s; rebuilding the shard", e)
        return None
    if n != accepted:
        log.warning("%s: has %d clips but its record says %d; rebuilding the shard", path, n, accepted)
        return None
    return accepted, skipped


def _shard(args, on_clip=None) -> tuple[int, int, dict]:
    """Build shard ``k`` (scenarios k*shard_size ...) unless it is already done; returns (k, accepted, skipped).

    Curation skips are counted by reason; a scenario that fails with an unexpected exception is logged
    and counted as ``error:<Type>`` (a bug must not lose the shard). An OSError / MemoryError (e.g. out
    of disk space) is never a skip: it raises :class:`AdmemoError` naming the shard, and no partial
    shard is left (finished shards stay, so a rerun resumes).
    """
    k, cfg = args
    path = cfg.out / "shards" / f"shard-{k:05d}.parquet"
    info = path.with_suffix(".json")
    done = _done_shard(path, info)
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
                    clip = make_clip(cfg.seed, i, cfg)
                except CurationSkip as e:
                    skipped[e.reason] += 1
                    _tick(False, on_clip)
                    continue
                except (OSError, MemoryError):
                    raise
                except Exception as e:  # noqa: BLE001 - a bug or bad scenario must not lose the shard
                    skipped[f"error:{type(e).__name__}"] += 1
                    log.warning("scenario %d (seed %d) failed: %s: %s", i, cfg.seed, type(e).__name__, e)
                    _tick(False, on_clip)
                    continue
                w.write(clip)
                _tick(True, on_clip)
        tmp = info.with_suffix(".json.tmp")
        tmp.write_text(json.dumps({"accepted": w.count, "skipped": dict(skipped)}))
        os.replace(tmp, info)  # the record appears only complete, after the shard itself
    except OSError as e:
        raise _write_error(path, e) from e
    return k, w.count, dict(skipped)


def build(cfg: BuildConfig) -> dict:
    """Build (or resume) the dataset; logs progress per clip and an end-of-job summary. Returns the manifest."""
    cfg.out.mkdir(parents=True, exist_ok=True)
    (cfg.out / "shards").mkdir(exist_ok=True)
    accepted, skipped, done = 0, Counter(), []
    bar = tqdm(total=cfg.clips, desc="all-way-stop clips", unit="clip")
    tried = [0, 0]  # scenarios seen, skipped (for the bar)

    def on_clip(ok: bool) -> None:
        tried[0] += 1
        tried[1] += not ok
        if ok and bar.n < cfg.clips:
            bar.update(1)
        bar.set_postfix(scenarios=tried[0], skipped=tried[1], refresh=False)

    k_next = 0
    ctx = mp.get_context("fork") if cfg.workers > 1 else None
    q = ctx.Queue() if ctx else None
    pool = ctx.Pool(cfg.workers, initializer=_init_worker, initargs=(q,)) if ctx else None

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
            if pool:
                it = pool.imap(_shard, jobs)
                results = []
                while len(results) < len(jobs):
                    try:
                        results.append(it.next(timeout=0.2))
                    except mp.TimeoutError:
                        pass
                    drain()
            else:
                results = [_shard(j, on_clip) for j in jobs]
            for k, n_ok, sk in results:
                done.append(k)
                accepted += n_ok
                skipped.update(sk)
            if k_next > 100 * (cfg.clips // cfg.shard_size + 1):
                raise AdmemoError(f"{cfg.out}: accepted only {accepted} clips after {k_next} shards: {dict(skipped)}")
        drain()
    finally:
        bar.close()
        if pool:
            pool.close()
            pool.join()
    return _finalise(cfg, sorted(done), dict(skipped))


def _read_shard(cfg: BuildConfig, k: int) -> list:
    """All clips of shard ``k``; a shard that turns out corrupt (checksums, truncation) is rebuilt once."""
    path = cfg.out / "shards" / f"shard-{k:05d}.parquet"
    try:
        return list(read_clips(path))
    except AdmemoError as e:
        log.warning("%s; rebuilding the shard", e)
    path.unlink(missing_ok=True)
    path.with_suffix(".json").unlink(missing_ok=True)
    _shard((k, cfg))
    return list(read_clips(path))


def _finalise(cfg: BuildConfig, shards: list[int], skipped: dict) -> dict:
    """Write the first ``clips`` accepted clips (seed order) into the three splits."""
    rng = np.random.default_rng(cfg.seed)
    perm = rng.permutation(cfg.clips)
    n_sft, n_rl = int(round(0.6 * cfg.clips)), int(round(0.2 * cfg.clips))
    split_of = np.empty(cfg.clips, object)
    split_of[perm[:n_sft]], split_of[perm[n_sft:n_sft + n_rl]], split_of[perm[n_sft + n_rl:]] = "sft", "rl", "test"
    def assigned():
        i = 0
        for k in shards:
            if i >= cfg.clips:
                return
            for clip in _read_shard(cfg, k):
                if i >= cfg.clips:
                    return
                yield split_of[i], clip
                i += 1

    counts = write_splits(cfg.out, [name for name, _ in SPLITS], assigned())
    manifest = {"clips": cfg.clips, "seed": cfg.seed, "splits": counts, "skipped": skipped,
                "attempted": len(shards) * cfg.shard_size, "frame_size": [cfg.width, cfg.height],
                "world": dataclasses.asdict(cfg.world)}
    tmp = cfg.out / "manifest.json.tmp"
    tmp.write_text(json.dumps(manifest, indent=2))
    os.replace(tmp, cfg.out / "manifest.json")
    write_card(cfg.out, manifest)  # README.md: dataset card, so datasets.load_dataset(out) gives sft / rl / test
    summary = JobSummary("data allway")
    for name in counts:
        summary.wrote(f"{name} clips", cfg.out / f"{name}.parquet", counts[name])
    summary.wrote("manifest", cfg.out / "manifest.json")
    summary.tried = f"{manifest['attempted']} scenarios in {len(shards)} shards ({cfg.out / 'shards'})"
    for reason, n in skipped.items():
        summary.skip(reason, n)
    summary.log(log)
    return manifest
