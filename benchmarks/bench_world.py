"""Embedded world throughput: renderer frames/s per rig camera (tiny and VLM sizes, one core) and builder clips/s.

    python benchmarks/bench_world.py [--clips 1000] [--workers 2]

The builder figure is the wall time of `admemo data allway` (simulate + curate + render + write) for
``--clips`` accepted clips; the goal is <= 2 minutes for 1,000 clips on 2 cores.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from admemo.data.allway import BuildConfig, build
from admemo.sim.camera import default_rig
from admemo.sim.render import TINY, VLM, make_intrinsics, render_frames
from admemo.sim.world import scenario_to_clip, simulate


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--clips", type=int, default=1000)
    ap.add_argument("--workers", type=int, default=2)
    a = ap.parse_args()
    scs = [simulate(s) for s in range(5)]
    sizes = (("one 90 deg front camera 128x64 (before issue 10)", make_intrinsics(128, 64, 90.0), 0.0),
             *((f"{c.name} {c.width}x{c.height}", c.intrinsics(), c.yaw_rad) for c in default_rig(*TINY)),
             ("front 448x256 (VLM)", default_rig(*VLM)[0].intrinsics(), 0.0))
    for name, intr, yaw in sizes:
        n, t = 0, time.perf_counter()
        for sc in scs:
            clip = scenario_to_clip(sc, "b")
            idx = list(range(0, sc.end_index + 1))
            render_frames(clip, sc.intersection, intr, idx, yaw)
            n += len(idx)
        print(f"renderer {name}: {n / (time.perf_counter() - t):.0f} frames/s (one core, PNG encoding included)")
    with tempfile.TemporaryDirectory() as d:
        t = time.perf_counter()
        man = build(BuildConfig(out=Path(d), clips=a.clips, workers=a.workers))
        dt = time.perf_counter() - t
    print(f"builder: {a.clips} clips in {dt:.1f} s with {a.workers} workers = {a.clips / dt:.1f} clips/s "
          f"({man['attempted']} scenarios tried, skipped {man['skipped']}; cameras {list(BuildConfig().world.cameras)}, "
          f"side frames per keyframe {BuildConfig().world.side_frames})")


if __name__ == "__main__":
    main()
