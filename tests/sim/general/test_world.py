"""The general world: every family, determinism, schema validity, kinematics, map and ground-truth helpers."""

import json

import numpy as np
import pytest

from admemo.geometry import track_speeds
from admemo.schema.clip import AGENT_STATES, FUTURE_STEPS, HISTORY_STEPS, KEYFRAME_STRIDE
from admemo.sim.general import groundtruth as gt
from admemo.sim.general.scenes import FAMILIES, FAMILY_SCENE, SCENE_CATEGORIES, GeneralWorldConfig, simulate
from admemo.sim.general.world import SceneSkip


@pytest.mark.parametrize("family", FAMILIES)
def test_family_clips_validate_and_have_realistic_kinematics(get_scenes, family):
    for sc, clip in get_scenes(family, 2):
        clip.validate()
        m = clip.meta
        assert m["family"] == family and m["scene"] == FAMILY_SCENE[family] in SCENE_CATEGORIES
        json.dumps(m)
        assert all(k.memory == "" and k.cot == "" for k in clip.keyframes) and clip.mcq is None
        idx = [k.index for k in clip.keyframes]
        assert idx[0] == HISTORY_STEPS - 1 and np.all(np.diff(idx) == KEYFRAME_STRIDE)
        assert clip.vqa_index == idx[-1] + KEYFRAME_STRIDE and clip.num_t == clip.vqa_index + FUTURE_STEPS + 1
        assert 18 <= len(idx) <= 30
        e = clip.ego
        v_fd = track_speeds(e.xyz_m[:, :2])
        assert np.abs(v_fd[1:] - 0.5 * (e.speed_mps[1:] + e.speed_mps[:-1])).max() < 0.15  # speeds match positions
        acc = np.diff(e.speed_mps) / 0.1
        assert acc.max() < 3.1 and acc.min() > -8.1
        move = v_fd[1:] > 1.0
        yaw_rate = np.abs(np.diff(np.unwrap(e.yaw_rad)))[move] / 0.1
        curv = yaw_rate / v_fd[1:][move]
        assert curv.max() < 0.2  # radius >= 5 m
        lat = yaw_rate * v_fd[1:][move]
        assert lat.max() < 4.0  # m/s^2
        for j in range(clip.agents.num):  # no overlap of the ego with any agent (2D boxes, 0.1 m slack)
            if clip.agents.classes[j] == "traffic_light":
                continue
            v = clip.agents.valid[j]
            d = np.linalg.norm(clip.agents.xyz_m[j, v, :2] - e.xyz_m[v, :2], axis=1)
            assert d.min() > (clip.agents.size_lwh_m[j, 1] + 2.0) / 2 - 0.1, clip.agents.ids[j]


def test_deterministic_per_seed_and_families_differ():
    a, b = simulate(11), simulate(11)
    assert a.family == b.family and np.array_equal(a.xyz_m, b.xyz_m) and a.events == b.events
    fams = set()
    for s in range(40):
        try:
            fams.add(simulate(s).family)
        except SceneSkip:
            pass
    assert fams == set(FAMILIES)


def test_light_states_and_classes(get_scenes):
    sc, clip = get_scenes("signal_change", 1)[0]
    a = clip.agents
    lights = [j for j, c in enumerate(a.classes) if c == "traffic_light"]
    assert len(lights) == 4 and a.states.dtype == np.int8
    others = [j for j in range(a.num) if j not in lights]
    assert (a.states[others] == 0).all() and (a.states[lights] > 0).all()
    # ego's and cross lights are never green at the same time
    ns, ew = a.state_names(a.ids.index("light0")), a.state_names(a.ids.index("light1"))
    assert not any(x == "green" and y == "green" for x, y in zip(ns, ew))
    assert gt.light_state(clip, "light0", 0) in AGENT_STATES[1:] and gt.ego_light(clip) == "light0"


def test_groundtruth_helpers(get_scenes):
    sc, clip = get_scenes("cut_in", 1)[0]
    aid = next(e["agent"] for e in clip.meta["events"] if e["kind"] == "cut_in_starts")
    k_in = int(round(next(e["t_s"] for e in clip.meta["events"] if e["kind"] == "cut_in_enters_ego_lane") / 0.1))
    assert gt.agent_lane(clip, aid, 0) == "left" and gt.agent_lane(clip, aid, k_in + 25) == "ego"
    assert gt.lane_at(clip, clip.ego.xyz_m[0]) == "ego"
    assert gt.in_ego_path(clip, aid, k_in + 10) and not gt.in_ego_path(clip, aid, 0, horizon_s=0.5)
    sc, clip = get_scenes("unprotected_left", 1)[0]
    assert gt.in_conflict_zone(clip, clip.agents.ids[0], 0) is None
    with pytest.raises(KeyError, match="no agent"):
        gt.agent_lane(clip, "nobody", 0)


def test_config_rejects_unknown_family():
    from admemo.errors import AdmemoError
    with pytest.raises(AdmemoError, match="unknown scene families"):
        GeneralWorldConfig(families=("flying",))
