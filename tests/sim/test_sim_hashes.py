"""Both worlds' output is pinned: the clips of a few seeds hash as they did when the pins were taken.

A change to the simulator that moves anything (a vehicle by a micrometre, a skip, an event, a text field)
changes a pin. Floats are rounded to 1e-6 before hashing, so that last-bit differences of transcendental
functions between machines do not; ``python benchmarks/sim_hashes.py --n 30 --out / --compare`` is the exact
(bit for bit) check of a refactor. Re-pin only for an intended change of the worlds' behaviour:
``python -m tests.sim.test_sim_hashes`` prints the current values.
"""

import dataclasses
import importlib.util
from pathlib import Path

from admemo.sim.general import scenes as general
from admemo.sim.general.world import SceneSkip
from admemo.sim.general.world import scenario_to_clip as general_clip
from admemo.sim.world import scenario_to_clip, simulate

_spec = importlib.util.spec_from_file_location("sim_hashes", Path(__file__).parents[2] / "benchmarks" / "sim_hashes.py")
sim_hashes = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(sim_hashes)

SEEDS = range(4)
PINS = {
    "allway/0": "a64dd513959c3fe1", "allway/1": "6a414f9dfab17456", "allway/2": "05e0df311b83084b",
    "allway/3": "8e9228715fb4a223",
    "general/0": "b25ad3a6fa639c4a", "general/1": "2c607ebd48400d1f", "general/2": "2cb89a24e531054b",
    "general/3": "31095f3200a91e9b",
}
"""Taken from the code before the worlds shared :mod:`admemo.sim.dynamics` (and unchanged by it)."""


def current() -> dict[str, str]:
    out = {}
    for seed in SEEDS:
        sc = simulate(seed)
        out[f"allway/{seed}"] = sim_hashes.digest([dataclasses.replace(sc, intersection=None), vars(sc.intersection),
                                                   scenario_to_clip(sc, "c")], decimals=6)[:16]
        try:
            g = general.simulate(seed)
        except SceneSkip as e:
            out[f"general/{seed}"] = "skip:" + e.reason
            continue
        out[f"general/{seed}"] = sim_hashes.digest([dataclasses.replace(g, map=None), g.map.to_meta(),
                                                    general_clip(g, "g", general.scene_of(g.family))], decimals=6)[:16]
    return out


def test_both_worlds_are_pinned():
    assert current() == PINS


if __name__ == "__main__":
    for k, v in current().items():
        print(f'    "{k}": "{v}",')
