"""``admemo data pai``: convert a local PhysicalAI-AV copy into admemo clip files (resumable, parallel).

Clips are processed in shards of ``shard_size`` clip ids (sorted); each finished shard is written to
``OUT/shards/pai-NNNNN-HASH.parquet`` with a JSON record (accepted count, skips by reason, and the
reason and detail of every skipped clip); both appear atomically, so a killed job resumes with the
shards it finished. HASH covers the shard's clip ids and every setting that changes the output, so
a rerun with other settings never reuses a stale shard. One bad clip never stops the batch: its
problem is a counted skip (:class:`~admemo.data.pai.layout.PaiSkip` reasons, curation reasons, or
``error:<Type>`` for an unexpected exception, logged); only problems of the whole copy
(no ``features.csv``, ...) and write failures (out of disk space) stop the job.

Output (choice: the builder's layout, so ``admemo data stats`` / ``train`` / ``eval`` read it as is):
with ``--split auto`` the accepted clips go to ``sft.parquet`` / ``rl.parquet`` / ``test.parquet``
60/20/20 by a seeded permutation of the sorted accepted ids (with 2+ clips the test split gets at least
one); ``--split test`` (or ``sft`` / ``rl``) puts every clip in that one file. Also ``manifest.json``
and ``skipped.json`` (every skipped clip with its reason).
"""

from __future__ import annotations

import hashlib
import json
import logging
import multiprocessing as mp
import os
import queue
from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np
from tqdm import tqdm

from admemo import checks
from admemo.atomic import write_json
from admemo.data.allway import SPLITS, _done_shard, _write_error
from admemo.data.pai.convert import convert_clip
from admemo.data.pai.layout import PaiDataset, PaiSkip
from admemo.data.pai.obstacles import MAX_GAP_S
from admemo.data.pai.vlm_filter import make_filter
from admemo.data.splits import write_splits
from admemo.errors import AdmemoError, MissingFileError
from admemo.logs import JobSummary
from admemo.schema.io import ClipWriter, read_clips
from admemo.vlm.client import EndpointError

log = logging.getLogger("admemo.data.pai")
DEFAULT_CAMERAS = ("camera_front_wide_120fov",)


@dataclass
class PaiConfig:
    """``admemo data pai``: convert a local PhysicalAI-AV copy into admemo clips (curated all-way stops)."""

    root: Path
    """Root of the local PhysicalAI-AV copy (holds features.csv and clip_index.parquet)."""
    out: Path = Path("data/pai")
    """Output directory (sft/rl/test.parquet or one split file, manifest.json, skipped.json, shards/)."""
    clips: tuple[str, ...] = ()
    """Clip ids to convert (e.g. the all-way-stop clips you selected); default: every clip of the index."""
    clips_file: Path | None = None
    """A text file of clip ids, one per line ('#' starts a comment); combined with --clips."""
    limit: int | None = None
    """Convert at most this many of the selected clips (the first in sorted order; >= 1)."""
    cameras: tuple[str, ...] = DEFAULT_CAMERAS
    """Cameras to decode (PhysicalAI-AV names, e.g. camera_cross_left_120fov camera_front_wide_120fov)."""
    width: int = 0
    """Resize frames to this width in pixels, keeping the aspect ratio (0 = native; the tiny model wants ~160)."""
    curate: bool = True
    """Run the all-way-stop curation (App. D.1) and keep only the clips it accepts; off: tracks and 10 Hz frames only."""
    max_gap_s: float = MAX_GAP_S
    """Obstacle samples further apart than this (s) are not bridged: the gap stays invalid (in (0, 5])."""
    split: Literal["auto", "sft", "rl", "test"] = "auto"
    """auto: sft/rl/test 60/20/20 by a seeded permutation; a split name: every clip into that one file."""
    seed: int = 0
    """Seed of the split permutation and of the MCQ option order."""
    workers: int = 1
    """Worker processes (shards run in parallel; >= 1)."""
    shard_size: int = 16
    """Clips per shard, the unit of resume and of parallel work (>= 1)."""
    resume: bool = True
    """Reuse finished shards of an earlier run with the same settings (--no-resume rebuilds them)."""
    vlm_url: str | None = None
    """OpenAI-compatible base URL (e.g. http://localhost:8000/v1) of a VLM asked 'is the ego at an all-way stop?'
    on frames of the first camera before conversion; 'no' skips the clip (vlm_not_allway). Off by default."""
    vlm_model: str = ""
    """Model name sent to --vlm-url (required with it)."""
    vlm_key_env: str = "OPENAI_API_KEY"
    """Environment variable holding the VLM's API key (local servers accept any value, e.g. EMPTY)."""
    vlm_width: int = 448
    """Width (px) of the frames sent to the VLM (>= 16)."""
    ray: str | None = None
    """Run the shards as Ray tasks on this cluster (``--ray`` alone: Ray's default, a local cluster if none is
    running; ``--ray auto`` / ``--ray ray://HOST:10001``; :mod:`admemo.distributed.ray_tasks`): the same files as
    the local build. None: local processes (``--workers``)."""

    def __post_init__(self):
        self.root, self.out = Path(self.root), Path(self.out)
        checks.at_least(self, 1, "limit", "workers", "shard_size")
        checks.at_least(self, 0, "width")
        if not 0 < self.max_gap_s <= 5:
            checks.fail(self, "max_gap_s", "in (0, 5] seconds", self.max_gap_s)
        if not self.cameras:
            checks.fail(self, "cameras", "at least one camera name", self.cameras)
        if len(set(self.cameras)) != len(self.cameras):
            checks.fail(self, "cameras", "distinct names", self.cameras)
        checks.at_least(self, 16, "vlm_width")
        if self.vlm_url is not None and not self.vlm_model:
            checks.fail(self, "vlm_model", "a model name when --vlm-url is given", self.vlm_model)
        if self.split not in ("auto", "sft", "rl", "test"):
            checks.fail(self, "split", "one of auto, sft, rl, test", self.split)

    def run(self) -> dict:
        return build_pai(self)


def select_clips(cfg: PaiConfig, ds: PaiDataset) -> list[str]:
    """The sorted clip ids to convert (ids not in the index are kept: they end as ``not_in_index`` skips)."""
    ids = list(cfg.clips)
    if cfg.clips_file is not None:
        p = Path(cfg.clips_file)
        if not p.exists():
            raise MissingFileError(f"{p}: no such clip-id file (--clips-file)")
        ids += [ln.split("#")[0].strip() for ln in p.read_text().splitlines() if ln.split("#")[0].strip()]
    ids = sorted(set(ids)) if ids else ds.clip_ids
    return ids[:cfg.limit] if cfg.limit else ids


def _settings_key(cfg: PaiConfig, ids: list[str]) -> str:
    s = json.dumps([ids, list(cfg.cameras), cfg.width, cfg.curate, cfg.max_gap_s, cfg.seed]
                   + ([cfg.vlm_url, cfg.vlm_model, cfg.vlm_width] if cfg.vlm_url else []))
    return hashlib.sha1(s.encode()).hexdigest()[:10]


_PROGRESS = None


def _init_worker(q) -> None:
    global _PROGRESS
    _PROGRESS = q


def _tick(ok: bool, on_clip) -> None:
    if on_clip is not None:
        on_clip(ok)
    elif _PROGRESS is not None:
        _PROGRESS.put(int(ok))


def _shard(args, on_clip=None) -> tuple[int, int, dict, list]:
    """Convert shard ``k`` unless done; returns (k, accepted, skips by reason, [{clip_id, reason, detail}])."""
    k, ids, cfg = args
    path = cfg.out / "shards" / f"pai-{k:05d}-{_settings_key(cfg, ids)}.parquet"
    info = path.with_suffix(".json")
    done = _done_shard(path, info) if cfg.resume else None
    if done is not None:
        details = json.loads(info.read_text()).get("details", [])
        for ok, n in ((True, done[0]), (False, sum(done[1].values()))):
            for _ in range(n):
                _tick(ok, on_clip)
        return k, done[0], done[1], details
    info.unlink(missing_ok=True)
    ds = PaiDataset(cfg.root)
    filt = make_filter(cfg) if cfg.vlm_url else None
    skipped, details = Counter(), []
    try:
        with ClipWriter(path) as w:
            for cid in ids:
                try:
                    if filt is not None and not filt.keep(ds, cid):
                        raise PaiSkip(cid, "vlm_not_allway", "the VLM says the ego is not at an all-way stop")
                    clip = convert_clip(ds, cid, cfg.cameras, curate=cfg.curate, width=cfg.width,
                                        max_gap_s=cfg.max_gap_s, seed=cfg.seed)
                except PaiSkip as e:
                    skipped[e.reason] += 1
                    details.append({"clip_id": cid, "reason": e.reason, "detail": e.detail})
                    _tick(False, on_clip)
                    continue
                except (MemoryError, EndpointError):  # the endpoint is unusable: stop (finished shards stay)
                    raise
                except Exception as e:  # noqa: BLE001 - one bad clip must not stop the batch
                    reason = f"error:{type(e).__name__}"
                    skipped[reason] += 1
                    details.append({"clip_id": cid, "reason": reason, "detail": str(e)[:300]})
                    log.warning("clip %s failed: %s: %s", cid, type(e).__name__, e)
                    _tick(False, on_clip)
                    continue
                w.write(clip)
                _tick(True, on_clip)
        tmp = info.with_suffix(".json.tmp")
        tmp.write_text(json.dumps({"accepted": w.count, "skipped": dict(skipped), "details": details}))
        os.replace(tmp, info)
    except OSError as e:
        raise _write_error(path, e) from e
    return k, w.count, dict(skipped), details


def build_pai(cfg: PaiConfig) -> dict:
    """Convert (or resume); logs progress per clip and an end-of-job summary. Returns the manifest."""
    ds = PaiDataset(cfg.root)  # layout problems stop the job here, before any work
    ids = select_clips(cfg, ds)
    if not ids:
        raise AdmemoError(f"{cfg.root}: no clips selected")
    (cfg.out / "shards").mkdir(parents=True, exist_ok=True)
    jobs = [(k, ids[i:i + cfg.shard_size], cfg) for k, i in enumerate(range(0, len(ids), cfg.shard_size))]
    bar = tqdm(total=len(ids), desc="PhysicalAI-AV clips", unit="clip")
    n_skip = [0]

    def on_clip(ok: bool) -> None:
        n_skip[0] += not ok
        bar.update(1)
        bar.set_postfix(skipped=n_skip[0], refresh=False)

    results = []
    try:
        if cfg.ray is not None:  # shards as Ray tasks (admemo.distributed.ray_tasks): the same files
            from admemo.distributed.ray_tasks import ray_map
            def shard_done(r) -> None:
                for ok, n in ((True, r[1]), (False, sum(r[2].values()))):
                    for _ in range(n):
                        on_clip(ok)
            results = ray_map(_shard, jobs, cfg.ray, on_done=shard_done)
        elif cfg.workers > 1 and len(jobs) > 1:
            # spawn, not fork: a forked child can deadlock on locks that pyarrow's / PyAV's thread pools held in
            # the parent at fork time (seen in the test suite)
            ctx = mp.get_context("spawn")
            q = ctx.Queue()
            with ctx.Pool(min(cfg.workers, len(jobs)), initializer=_init_worker, initargs=(q,)) as pool:
                it = pool.imap(_shard, jobs)
                while len(results) < len(jobs):
                    try:
                        results.append(it.next(timeout=0.2))
                    except mp.TimeoutError:
                        pass
                    while True:
                        try:
                            on_clip(bool(q.get_nowait()))
                        except queue.Empty:
                            break
        else:
            results = [_shard(j, on_clip) for j in jobs]
    finally:
        bar.close()
    return _finalise(cfg, jobs, results)


def _split_of(n: int, seed: int, split: str) -> np.ndarray:
    if split != "auto":
        return np.array([split] * n, object)
    n_test = max(int(round(0.2 * n)), 1 if n >= 2 else 0)
    n_rl = min(int(round(0.2 * n)), n - n_test)
    out = np.empty(n, object)
    perm = np.random.default_rng(seed).permutation(n)
    out[perm[:n - n_rl - n_test]], out[perm[n - n_rl - n_test:n - n_test]], out[perm[n - n_test:]] = "sft", "rl", "test"
    return out


def _finalise(cfg: PaiConfig, jobs: list, results: list) -> dict:
    skipped, details, accepted = Counter(), [], 0
    for _, n_ok, sk, det in sorted(results, key=lambda r: r[0]):
        accepted += n_ok
        skipped.update(sk)
        details += det
    names = [name for name, _ in SPLITS] if cfg.split == "auto" else [cfg.split]
    split_of = _split_of(accepted, cfg.seed, cfg.split)
    def assigned():
        i = 0
        for k, ids, _ in jobs:
            for clip in read_clips(cfg.out / "shards" / f"pai-{k:05d}-{_settings_key(cfg, ids)}.parquet"):
                yield split_of[i], clip
                i += 1

    counts = write_splits(cfg.out, names, assigned())
    manifest = {"source": "PhysicalAI-Autonomous-Vehicles", "root": str(cfg.root), "clips_selected": sum(len(j[1]) for j in jobs),
                "clips": accepted, "splits": counts, "skipped": dict(skipped), "cameras": list(cfg.cameras),
                "width": cfg.width, "curate": cfg.curate, "max_gap_s": cfg.max_gap_s, "seed": cfg.seed,
                "vlm_model": cfg.vlm_model if cfg.vlm_url else None}
    for name, obj in (("manifest.json", manifest), ("skipped.json", details)):
        write_json(cfg.out / name, obj)
    summary = JobSummary("data pai")
    for name, n in counts.items():
        summary.wrote(f"{name} clips", cfg.out / f"{name}.parquet", n)
    summary.wrote("skipped clips (reasons)", cfg.out / "skipped.json", len(details))
    summary.tried = f"{manifest['clips_selected']} clips in {len(jobs)} shards ({cfg.out / 'shards'})"
    for reason, n in sorted(skipped.items()):
        summary.skip(reason, n)
    summary.log(log)
    if not accepted:
        log.warning("data pai: no clip was accepted (see %s for every reason)", cfg.out / "skipped.json")
    for d in details[:5]:
        log.info("  skipped %s: %s%s", d["clip_id"], d["reason"], f" ({d['detail'][:200]})" if d["detail"] else "")
    return manifest
