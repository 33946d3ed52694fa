"""Dataset builder for the embedded all-way-stop world: simulate -> curate (from tracks) -> render.

Work is done in shards of ``shard_size`` scenario seeds; each shard is written to
``OUT/shards/`` as soon as it is finished (Parquet + a JSON of skip reasons), so a killed build
resumes where it stopped. The final step assigns the first ``clips`` accepted clips (in seed
order) to the SFT / RL / test splits 60/20/20 by a seeded permutation (no clip in two splits).
"""

from __future__ import annotations

import dataclasses
import json
import multiprocessing as mp
import os
import sys
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from tqdm import tqdm

from admemo.curation.allway import CurationSkip, curate_allway
from admemo.schema.clip import CameraFrames, FRAMES_PER_KEYFRAME
from admemo.schema.io import ClipWriter, read_clips
from admemo.sim.render import TINY, make_intrinsics, render_frames
from admemo.sim.world import WorldConfig, scenario_to_clip, simulate

SPLITS = (("sft", 0.6), ("rl", 0.2), ("test", 0.2))


@dataclass
class BuildConfig:
    """``admemo data allway``: build the all-way-stop dataset."""

    out: Path = Path("data/allway")
    """Output directory (sft.parquet, rl.parquet, test.parquet, manifest.json)."""
    clips: int = 1000
    """Number of accepted clips to keep."""
    seed: int = 0
    workers: int = 1
    """Worker processes (shards run in parallel)."""
    width: int = TINY[0]
    height: int = TINY[1]
    hfov_deg: float = 90.0
    shard_size: int = 50
    world: WorldConfig = field(default_factory=WorldConfig)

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
    clip = curate_allway(scenario_to_clip(sc, f"aws-{seed}-{i:06d}"), seed)
    first = clip.keyframes[0].index - (FRAMES_PER_KEYFRAME - 1)
    idx = list(range(max(0, first), clip.vqa_index + 1))
    intr = make_intrinsics(cfg.width, cfg.height, cfg.hfov_deg)
    cam = CameraFrames("front", clip.ego.t_s[idx], tuple(render_frames(clip, sc.intersection, intr, idx)), intr)
    return dataclasses.replace(clip, cameras=(cam,)).validate()


def _shard(args) -> tuple[int, int, dict]:
    k, cfg = args
    path = cfg.out / "shards" / f"shard-{k:05d}.parquet"
    info = path.with_suffix(".json")
    if info.exists() and path.exists():
        d = json.loads(info.read_text())
        return k, d["accepted"], d["skipped"]
    skipped: Counter = Counter()
    with ClipWriter(path) as w:
        for i in range(k * cfg.shard_size, (k + 1) * cfg.shard_size):
            try:
                w.write(make_clip(cfg.seed, i, cfg))
            except CurationSkip as e:
                skipped[e.reason] += 1
            except Exception as e:  # a bug or bad scenario must not lose the shard: count it and go on
                skipped[f"error:{type(e).__name__}"] += 1
                print(f"scenario {i} (seed {cfg.seed}) failed: {type(e).__name__}: {e}", file=sys.stderr)
    info.write_text(json.dumps({"accepted": w.count, "skipped": dict(skipped)}))
    return k, w.count, dict(skipped)


def build(cfg: BuildConfig) -> dict:
    cfg.out.mkdir(parents=True, exist_ok=True)
    (cfg.out / "shards").mkdir(exist_ok=True)
    accepted, skipped, done = 0, Counter(), []
    bar = tqdm(total=cfg.clips, desc="all-way-stop clips", unit="clip")
    k_next = 0
    ctx = mp.get_context("fork") if cfg.workers > 1 else None
    pool = ctx.Pool(cfg.workers) if ctx else None
    try:
        while accepted < cfg.clips:
            need = cfg.clips - accepted
            n_shards = max(cfg.workers, int(np.ceil(need / (cfg.shard_size * 0.8))))
            jobs = [(k, cfg) for k in range(k_next, k_next + n_shards)]
            k_next += n_shards
            it = pool.imap(_shard, jobs) if pool else map(_shard, jobs)
            for k, n_ok, sk in it:
                done.append(k)
                accepted += n_ok
                skipped.update(sk)
                bar.update(min(n_ok, max(0, cfg.clips - bar.n)))
            if k_next > 100 * (cfg.clips // cfg.shard_size + 1):
                raise RuntimeError(f"accepted only {accepted} clips after {k_next} shards: {dict(skipped)}")
    finally:
        bar.close()
        if pool:
            pool.close()
            pool.join()
    return _finalise(cfg, sorted(done), dict(skipped))


def _finalise(cfg: BuildConfig, shards: list[int], skipped: dict) -> dict:
    """Write the first ``clips`` accepted clips (seed order) into the three splits."""
    rng = np.random.default_rng(cfg.seed)
    perm = rng.permutation(cfg.clips)
    n_sft, n_rl = int(round(0.6 * cfg.clips)), int(round(0.2 * cfg.clips))
    split_of = np.empty(cfg.clips, object)
    split_of[perm[:n_sft]], split_of[perm[n_sft:n_sft + n_rl]], split_of[perm[n_sft + n_rl:]] = "sft", "rl", "test"
    writers = {name: ClipWriter(cfg.out / f"{name}.parquet", validate=False) for name, _ in SPLITS}
    i = 0
    for k in shards:
        for clip in read_clips(cfg.out / "shards" / f"shard-{k:05d}.parquet"):
            if i >= cfg.clips:
                break
            writers[split_of[i]].write(clip)
            i += 1
    counts = {}
    for name, w in writers.items():
        w.close()
        counts[name] = w.count
    manifest = {"clips": cfg.clips, "seed": cfg.seed, "splits": counts, "skipped": skipped,
                "attempted": len(shards) * cfg.shard_size, "frame_size": [cfg.width, cfg.height],
                "world": dataclasses.asdict(cfg.world)}
    tmp = cfg.out / "manifest.json.tmp"
    tmp.write_text(json.dumps(manifest, indent=2))
    os.replace(tmp, cfg.out / "manifest.json")
    return manifest
