"""ClipFrames: prompt frames by timestamp (never from the future), several cameras, named errors."""

import dataclasses

import numpy as np
import pytest

from admemo.agent.grammar import IMAGE
from admemo.agent.memory import prompt_memory
from admemo.agent.prompts import ClipFrames, driving_prompt, memwrite_prompt
from admemo.agent.spec import AgentSpec
from admemo.schema import CameraFrames, CameraIntrinsics, ClipError
from tests.conftest import make_clip, png_bytes

K = 0  # keyframe 0 of make_clip: timeline index 15


def camera(name, stamps, values, w=8, h=4):
    return CameraFrames(name, np.asarray(stamps, float), tuple(png_bytes(int(v) % 256, w, h) for v in values),
                        CameraIntrinsics(w, h, 4.0, 4.0, 4.0, 2.0))


def with_cameras(*cams, ego_offset_s=0.0):
    c = make_clip()
    ego = dataclasses.replace(c.ego, t_s=c.ego.t_s + ego_offset_s)
    return dataclasses.replace(c, ego=ego, cameras=tuple(cams))


def values(frames):
    return frames[:, 0, 0, 0].tolist()  # png_bytes(v) is a constant image of value v


def spec(**kw):
    return AgentSpec.for_bins(128, 8, 5, "none", **kw)


def test_offset_ego_timeline_gets_no_future_frame():
    # the case: t0 = 1.55 s against a 10 Hz camera at k * 0.1 s; the old round(t * 10) lookup gave 1.6 s
    clip = with_cameras(camera("front", np.arange(40) * 0.1, range(40)), ego_offset_s=0.05)
    t0 = clip.ego.t_s[clip.keyframes[K].index]
    assert t0 == pytest.approx(1.55)
    p = driving_prompt(spec(), clip, ClipFrames(clip), K, [])
    assert values(p.images) == [12, 13, 14, 15]  # 1.2, 1.3, 1.4, 1.5 s: the latest at or before each time
    assert p.text.startswith(IMAGE * 4)


def test_offset_camera_timeline():
    clip = with_cameras(camera("front", 0.05 + np.arange(40) * 0.1, range(40)))
    # t0 = 1.5 s: frames stamped 1.15, 1.25, 1.35, 1.45 s (0.05 s older than requested, within tolerance)
    assert values(ClipFrames(clip).at(15)) == [11, 12, 13, 14]


def test_jittered_timeline_never_later_than_requested():
    rng = np.random.default_rng(3)
    stamps = np.arange(40) * 0.1 + rng.uniform(-0.03, 0.03, 40)
    clip = with_cameras(camera("front", stamps, range(40)))
    fr = ClipFrames(clip, tol_s=0.15)
    for idx in range(15, 40):
        got = stamps[values(fr.at(idx))]
        want = clip.ego.t_s[idx] - 0.1 * np.arange(3, -1, -1)
        assert (got <= want + 1e-6).all() and (got >= want - 0.15).all()
        # the latest qualifying frame: no frame lies in (got, want]
        for g, w in zip(got, want):
            assert not ((stamps > g + 1e-9) & (stamps <= w + 1e-6)).any()


def test_20hz_camera():
    clip = with_cameras(camera("front", np.arange(80) * 0.05, range(80)))
    assert values(ClipFrames(clip).at(15)) == [24, 26, 28, 30]  # 1.2 ... 1.5 s
    clip = with_cameras(camera("front", 0.025 + np.arange(80) * 0.05, range(80)))
    assert values(ClipFrames(clip).at(15)) == [23, 25, 27, 29]  # 1.175 ... 1.475 s, never 1.525 s


def test_several_cameras_are_camera_major():
    front = camera("camera_front_wide_120fov", np.arange(40) * 0.1, range(40))
    left = camera("camera_cross_left_120fov", np.arange(40) * 0.1, range(100, 140))
    right = camera("camera_cross_right_120fov", np.arange(15, 40, 4) * 0.1, range(200, 207))  # keyframe times only
    clip = with_cameras(front, left, right)
    s = spec(cameras=("camera_cross_left_120fov", "camera_front_wide_120fov", "camera_cross_right_120fov"),
             frames_per_camera=(2, 4, 1))
    p = driving_prompt(s, clip, ClipFrames(clip), K, [])
    assert values(p.images) == [114, 115, 12, 13, 14, 15, 200]
    assert p.text.startswith(IMAGE * 7 + "<|traj_history_start|>")
    m = memwrite_prompt(s, clip, ClipFrames(clip), 1, prompt_memory(s, clip, 1))
    assert values(m.images) == [119, 19, 201] and m.text.startswith(IMAGE * 3 + "\n")  # the t0 frame of each camera
    one = spec(cameras=("camera_front_wide_120fov", "camera_cross_left_120fov"), frames_per_camera=2)
    assert values(ClipFrames(clip).for_spec(one, 15)) == [14, 15, 114, 115]
    # spec.cameras None: the clip's first camera, as with a one-camera clip
    assert values(ClipFrames(clip).for_spec(spec(), 15)) == [12, 13, 14, 15]


def test_uncovered_or_missing_camera_is_a_named_error():
    clip = with_cameras(camera("front", np.arange(14, 40) * 0.1, range(14, 40)))  # starts at 1.4 s, t0 - 0.3 = 1.2 s
    with pytest.raises(ClipError, match=r"clip 'clip-0'.*front.*1\.200"):
        driving_prompt(spec(), clip, ClipFrames(clip), K, [])
    gap = np.r_[np.arange(13) * 0.1, np.arange(14, 40) * 0.1]  # the 1.3 s frame dropped: 1.2 s is too old for it
    clip = with_cameras(camera("front", gap, range(39)))
    with pytest.raises(ClipError, match="within"):
        ClipFrames(clip).at(15)
    with pytest.raises(ClipError, match="no camera 'rear'"):
        ClipFrames(clip).for_spec(spec(cameras=("rear",)), 15)


def test_cameras_of_different_sizes_are_refused():
    a = camera("a", np.arange(40) * 0.1, range(40))
    b = camera("b", np.arange(40) * 0.1, range(40), w=16, h=8)
    clip = with_cameras(a, b)
    with pytest.raises(ClipError, match="different frame sizes"):
        ClipFrames(clip).for_spec(spec(cameras=("a", "b")), 15)
