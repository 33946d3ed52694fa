import json

import pytest

from admemo import defaults
from admemo.agent.prompts import AgentSpec as ReExported
from admemo.agent.spec import AgentSpec


def test_round_trip_through_json_keeps_every_field():
    spec = AgentSpec.for_bins(128, 8, 5, "reference", 7, "cot", ("camera_front_wide_120fov", "camera_cross_left_120fov"), 2)
    d = json.loads(json.dumps(spec.to_dict()))  # plain JSON types only
    assert d == {"version": 1, "memory_mode": "reference", "window": 7, "reference_kind": "cot", "n_bins": 128,
                 "traj_stride": 8, "hist_stride": 5, "cameras": ["camera_front_wide_120fov", "camera_cross_left_120fov"],
                 "frames_per_camera": 2, "response_order": "cot-mem-traj"}
    back = AgentSpec.from_dict(d)
    assert back == spec and back.action_space.n_tokens == spec.action_space.n_tokens
    assert back.cameras == ("camera_front_wide_120fov", "camera_cross_left_120fov")


def test_defaults_come_from_one_place():
    spec = AgentSpec.for_bins(64)
    assert ReExported is AgentSpec
    assert spec.window == defaults.WINDOW == 50 and spec.cameras is None and spec.frames_per_camera == 4
    assert AgentSpec.from_dict({"n_bins": 64, "traj_stride": 1, "hist_stride": 1}) == spec
    assert (defaults.TEMPERATURE, defaults.TOP_P, defaults.ROLLOUTS) == (0.6, 0.98, 6)
    assert spec.replace(window=3).window == 3 and spec.replace(window=3).memory_mode == "ours"


@pytest.mark.parametrize("d, word", [
    ({"n_bins": 64, "traj_stride": 1, "hist_stride": 1, "mode": "ours"}, "unknown keys"),
    ({"traj_stride": 1, "hist_stride": 1}, "n_bins"),
    ({"n_bins": "64", "traj_stride": 1, "hist_stride": 1}, "n_bins"),
    ({"n_bins": 64, "traj_stride": 1, "hist_stride": 1, "memory_mode": "mine"}, "memory_mode"),
    ({"n_bins": 64, "traj_stride": 1, "hist_stride": 1, "reference_kind": "both"}, "reference_kind"),
    ({"n_bins": 64, "traj_stride": 1, "hist_stride": 1, "window": "30"}, "window"),
    ({"n_bins": 64, "traj_stride": 1, "hist_stride": 1, "frames_per_camera": 0}, "frames_per_camera"),
    ({"n_bins": 64, "traj_stride": 1, "hist_stride": 1, "cameras": ["a", "a"]}, "cameras"),
    ({"n_bins": 64, "traj_stride": 1, "hist_stride": 1, "cameras": "a"}, "cameras"),
    ({"n_bins": 64, "traj_stride": 1, "hist_stride": 1, "version": 2}, "version"),
    ({"n_bins": 64, "traj_stride": 1, "hist_stride": 1, "response_order": "traj-first"}, "response_order"),
])
def test_bad_dicts_are_refused_naming_the_key(d, word):
    with pytest.raises(ValueError, match=word):
        AgentSpec.from_dict(d)


def test_a_spec_that_n_bins_cannot_describe_is_not_saved_lossily():
    import dataclasses
    spec = AgentSpec.for_bins(64)
    odd = dataclasses.replace(spec, action_space=dataclasses.replace(spec.action_space, accel_range=(-3.0, 3.0)))
    with pytest.raises(ValueError, match="for_bins"):
        odd.to_dict()


def test_per_camera_frame_counts_round_trip():
    cams = ("camera_front_wide_120fov", "camera_cross_left_120fov", "camera_cross_right_120fov")
    spec = AgentSpec.for_bins(64, cameras=cams, frames_per_camera=(4, 1, 1))
    d = json.loads(json.dumps(spec.to_dict()))
    assert d["frames_per_camera"] == [4, 1, 1] and AgentSpec.from_dict(d) == spec
    assert spec.camera_counts() == (4, 1, 1) and AgentSpec.for_bins(64).camera_counts() == (4,)
    with pytest.raises(ValueError, match="one count per camera"):
        AgentSpec.for_bins(64, cameras=cams[:2], frames_per_camera=(4, 1, 1))
    with pytest.raises(ValueError, match="one count per camera"):
        AgentSpec.for_bins(64, frames_per_camera=(4,))


def test_response_order_round_trips_and_defaults_to_the_papers():
    spec = AgentSpec.for_bins(64)
    assert spec.response_order == "cot-mem-traj"
    after = spec.replace(response_order="cot-traj-mem")
    assert AgentSpec.from_dict(json.loads(json.dumps(after.to_dict()))) == after
    assert after.replace(window=3).response_order == "cot-traj-mem"  # replace keeps it
    with pytest.raises(ValueError, match="response_order"):
        AgentSpec.for_bins(64, response_order="mem-first")
