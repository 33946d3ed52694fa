"""General-scene world throughput next to the all-way-stop world's, in one run on one core.

    python benchmarks/general_world.py [--scenarios 200] [--render-clips 6]

Prints (1) clips/s per core without frames: simulate + clip (tracks, light states, keyframes and
futures; skipped scenarios count in the time, not in the clips) for both worlds (the all-way figure
includes its rule curation, which builds its keyframes); (2) renderer frames/s per rig camera at the
tiny size (160 x 80, PNG encoding included) for both worlds, and their ratio. Goals (issue 11):
>= 10 clips/s per core without frames, >= 300 frames/s.
"""

from __future__ import annotations

import argparse
import time

from admemo.curation.allway import CurationSkip, curate_allway
from admemo.data.builder import scenario_seed
from admemo.data.general import GeneralBuildConfig, tracks_clip
from admemo.sim.camera import default_rig
from admemo.sim.general.render import render_frames as general_frames
from admemo.sim.general.world import SceneSkip
from admemo.sim.render import TINY
from admemo.sim.render import render_frames as allway_frames
from admemo.sim.world import scenario_to_clip, simulate


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--scenarios", type=int, default=200)
    ap.add_argument("--render-clips", type=int, default=6)
    a = ap.parse_args()
    cfg = GeneralBuildConfig()
    gen, t = [], time.perf_counter()
    for i in range(a.scenarios):
        try:
            gen.append(tracks_clip(0, i, cfg))
        except SceneSkip:
            pass
    dt_gen = time.perf_counter() - t
    aw, t = [], time.perf_counter()
    for i in range(a.scenarios):
        try:
            sc = simulate(scenario_seed(0, i))
            aw.append((sc, curate_allway(scenario_to_clip(sc, f"b{i}"), 0)))
        except (CurationSkip, RuntimeError):
            pass
    dt_aw = time.perf_counter() - t
    print(f"general world: {len(gen)} clips from {a.scenarios} scenarios in {dt_gen:.2f} s = "
          f"{len(gen) / dt_gen:.1f} clips/s per core without frames")
    print(f"all-way world: {len(aw)} clips from {a.scenarios} scenarios in {dt_aw:.2f} s = "
          f"{len(aw) / dt_aw:.1f} clips/s per core without frames (simulate + rule curation)")
    for spec in default_rig(*TINY):
        intr = spec.intrinsics()
        n, t = 0, time.perf_counter()
        for clip in gen[:a.render_clips]:
            idx = list(range(clip.vqa_index + 1))
            general_frames(clip, intr, idx, spec.yaw_rad)
            n += len(idx)
        fps_g = n / (time.perf_counter() - t)
        n, t = 0, time.perf_counter()
        for sc, clip in aw[:a.render_clips]:
            idx = list(range(clip.vqa_index + 1))
            allway_frames(clip, sc.intersection, intr, idx, spec.yaw_rad)
            n += len(idx)
        fps_a = n / (time.perf_counter() - t)
        print(f"renderer {spec.name} {spec.width}x{spec.height}: general {fps_g:.0f} frames/s, all-way {fps_a:.0f} "
              f"frames/s, ratio {fps_g / fps_a:.2f} (one core, PNG encoding included)")


if __name__ == "__main__":
    main()
