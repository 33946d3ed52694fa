"""Fingerprints of both simulated worlds' output, to show that a refactor of the simulator changes no bit.

    python benchmarks/sim_hashes.py [--n 30] [--out hashes.json]
    python benchmarks/sim_hashes.py --n 30 --compare before.json

For seeds 0..n-1 it hashes (sha256 of every array's dtype, shape and bytes; floats by ``repr``, exact):

- the all-way-stop world: ``sim.world.simulate(seed)`` (the Scenario, simulator truth included), its
  ``scenario_to_clip`` and the rule-curated clip; the closed-loop world of that scenario (reactive, the
  ego handed over at the first keyframe and then held where it is for 20 steps);
- the general world: ``sim.general.scenes.simulate(seed)`` (family drawn by the seed; a skip is hashed
  as its reason), its ``scenario_to_clip`` and the IDM baseline of ``eval.general.driving`` on it.

Prints one line per world with the number of items hashed and a digest of all of them; ``--compare``
lists the items whose hash differs from a saved run (exit 1 if any).
"""

from __future__ import annotations

import argparse
import dataclasses
import hashlib
import json
import sys

import numpy as np


def fingerprint(x, h=None, decimals: int | None = None):
    """Feed ``x`` (dataclasses, arrays, mappings, sequences, scalars) into a sha256, exactly; with ``decimals``,
    floats are rounded to that many decimals first (a pin that survives last-bit differences of libm / SIMD
    transcendental functions between machines, as tests/sim/test_sim_hashes.py needs)."""
    h = h or hashlib.sha256()
    if dataclasses.is_dataclass(x) and not isinstance(x, type):
        h.update(f"<{type(x).__name__}>".encode())
        for f in dataclasses.fields(x):
            h.update(f.name.encode())
            fingerprint(getattr(x, f.name), h, decimals)
    elif isinstance(x, np.ndarray):
        a = np.ascontiguousarray(x)
        if decimals is not None and a.dtype.kind == "f":
            a = np.round(a, decimals) + 0.0  # + 0.0: -0.0 -> 0.0
        h.update(f"nd{a.dtype.str}{a.shape}".encode())
        h.update(a.tobytes() if a.dtype != object else repr(a.tolist()).encode())
    elif isinstance(x, dict):
        h.update(b"{")
        for k in sorted(x, key=str):
            h.update(repr(k).encode())
            fingerprint(x[k], h, decimals)
        h.update(b"}")
    elif isinstance(x, (list, tuple)):
        h.update(f"[{len(x)}".encode())
        for v in x:
            fingerprint(v, h, decimals)
        h.update(b"]")
    elif isinstance(x, (float, np.floating)):
        x = float(x) if decimals is None else round(float(x), decimals) + 0.0
        h.update(("f" + repr(x)).encode())
    else:
        h.update((type(x).__name__ + repr(x)).encode())
    return h


def digest(x, decimals: int | None = None) -> str:
    return fingerprint(x, decimals=decimals).hexdigest()


def allway_items(n: int) -> dict[str, str]:
    from admemo.closedloop.world import ClosedLoopWorld
    from admemo.curation.allway import CurationSkip, curate_allway
    from admemo.schema.clip import HISTORY_STEPS
    from admemo.sim.world import WorldConfig, scenario_to_clip, simulate
    out, cfg = {}, WorldConfig()
    for seed in range(n):
        sc = simulate(seed, cfg)
        out[f"allway/{seed}/scenario"] = digest(dataclasses.replace(sc, intersection=None))
        out[f"allway/{seed}/intersection"] = digest(vars(sc.intersection))
        clip = scenario_to_clip(sc, f"c{seed}")
        out[f"allway/{seed}/clip"] = digest(clip)
        try:
            out[f"allway/{seed}/curated"] = digest(curate_allway(clip, seed, None))
        except CurationSkip as e:
            out[f"allway/{seed}/curated"] = "skip:" + str(e)
        w = ClosedLoopWorld(sc, cfg, HISTORY_STEPS - 1)
        xy, yaw, v = w.ego_state
        for _ in range(20):
            w.advance(xy, yaw, 0.0)
        out[f"allway/{seed}/closedloop"] = digest(w.arrays())
    return out


def general_items(n: int) -> dict[str, str]:
    from admemo.eval.general.driving import idm_along_lane
    from admemo.sim.general.scenes import scene_of, simulate
    from admemo.sim.general.world import SceneSkip, scenario_to_clip
    out = {}
    for seed in range(n):
        try:
            sc = simulate(seed)
        except SceneSkip as e:
            out[f"general/{seed}/scenario"] = "skip:" + str(e)
            continue
        out[f"general/{seed}/scenario"] = digest(dataclasses.replace(sc, map=None))
        out[f"general/{seed}/map"] = digest(sc.map.to_meta())
        clip = scenario_to_clip(sc, f"g{seed}", scene_of(sc.family))
        out[f"general/{seed}/clip"] = digest(clip)
        out[f"general/{seed}/idm_baseline"] = digest(idm_along_lane(clip))
    return out


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=30)
    ap.add_argument("--out", default=None, help="write the item hashes here (json)")
    ap.add_argument("--compare", default=None, help="compare with a json written by --out")
    a = ap.parse_args()
    items = {**allway_items(a.n), **general_items(a.n)}
    for world in ("allway", "general"):
        sub = {k: v for k, v in items.items() if k.startswith(world + "/")}
        skips = sum(v.startswith("skip:") for v in sub.values())
        print(f"{world}: {len(sub)} items ({skips} skips), digest {digest(sorted(sub.items()))[:16]}")
    if a.out:
        with open(a.out, "w") as f:
            json.dump(items, f, indent=0, sort_keys=True)
    if a.compare:
        with open(a.compare) as f:
            ref = json.load(f)
        diff = sorted(k for k in set(ref) | set(items) if ref.get(k) != items.get(k))
        print(f"compared {len(set(ref) | set(items))} items with {a.compare}: {len(diff)} differ")
        for k in diff[:50]:
            print("  differs:", k)
        return 1 if diff else 0
    return 0


if __name__ == "__main__":
    sys.exit(main())
