import pytest

from admemo.sim.general.scenes import scene_of, simulate
from admemo.sim.general.world import SceneSkip, scenario_to_clip


def scenes(family, n=3, variant=None, max_seed=80):
    """The first ``n`` accepted scenarios (and their clips) of a family (and variant)."""
    out = []
    for seed in range(max_seed):
        try:
            sc = simulate(seed, family=family)
        except SceneSkip:
            continue
        if variant is None or sc.variant == variant:
            out.append((sc, scenario_to_clip(sc, f"t-{family}-{seed}", scene_of(family))))
        if len(out) == n:
            return out
    pytest.fail(f"only {len(out)} {family}/{variant} scenes in {max_seed} seeds")


@pytest.fixture(scope="module")
def get_scenes():
    return scenes
