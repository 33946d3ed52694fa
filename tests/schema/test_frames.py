"""Frame lookup by timestamp: latest frame at or before t, within tolerance, never a future frame."""

import dataclasses

import numpy as np
import pytest

from admemo.schema import DT_S, FRAME_TOL_S, CameraFrames, CameraIntrinsics, ClipError
from tests.conftest import make_clip, png_bytes


def cam(t_s, name="front"):
    t_s = np.asarray(t_s, float)
    return CameraFrames(name, t_s, (b"",) * len(t_s), CameraIntrinsics(8, 4, 4.0, 4.0, 4.0, 2.0))


def window(t0, n=4):
    return t0 - DT_S * np.arange(n - 1, -1, -1)


def test_offset_timeline_never_returns_future_frame():
    # the case: frames at 0.05 + k*0.1; old code (int(round(t*10))) handed 1.65 s at t0 = 1.55 s
    c = cam(0.05 + np.arange(40) * 0.1)
    old = {int(round(t * 10)): i for i, t in enumerate(c.t_s)}
    assert c.t_s[old[int(round(1.55 * 10))]] > 1.55 + 1e-9  # the bug this replaces: a frame from the future
    got = c.t_s[c.indices_at_or_before(window(1.55))]
    np.testing.assert_allclose(got, [1.25, 1.35, 1.45, 1.55])
    assert (got <= 1.55 + 1e-6).all()
    # a 10 Hz ego timeline against the +0.05 s camera: latest frame is 0.05 s older, within tolerance
    got = c.t_s[c.indices_at_or_before(window(1.6))]
    np.testing.assert_allclose(got, [1.25, 1.35, 1.45, 1.55])


def test_every_time_on_a_grid_gets_latest_not_later_frame():
    rng = np.random.default_rng(0)
    stamps = np.arange(50) * 0.1 + rng.uniform(-0.02, 0.02, 50)  # jittered 10 Hz
    c = cam(np.sort(stamps))
    for t in np.linspace(0.1, 4.8, 200):
        i = int(c.indices_at_or_before(t, tol_s=0.2)[0])
        assert c.t_s[i] <= t + 1e-6
        assert i == len(c.t_s) - 1 or c.t_s[i + 1] > t + 1e-6  # it is the latest such frame


def test_jittered_timeline():
    t = np.arange(40) * 0.1
    early = cam(t + np.tile([0.0, -0.01, -0.03, -0.02], 10))  # stamps up to 30 ms early
    np.testing.assert_array_equal(early.indices_at_or_before(window(1.5)), [12, 13, 14, 15])
    late = cam(t + np.tile([0.0, -0.01, 0.02, -0.03], 10))  # frame 14 stamped 1.42 s: 20 ms late
    np.testing.assert_array_equal(late.indices_at_or_before([1.2, 1.3, 1.45]), [12, 13, 14])
    # at 1.4 s the late frame may not be used, and the one before (1.29 s) is older than the tolerance
    with pytest.raises(ClipError, match=r"no frame within 0.055s at or before t=1.400s \(latest is at 1.290s\)"):
        late.indices_at_or_before(1.4)


def test_20hz_timeline_picks_the_frame_at_t_not_the_one_after():
    c = cam(np.arange(80) * 0.05)
    idx = c.indices_at_or_before(window(1.55))
    np.testing.assert_allclose(c.t_s[idx], [1.25, 1.35, 1.45, 1.55])
    idx = c.indices_at_or_before(window(1.57))  # between frames: the earlier one (1.55), not 1.60
    np.testing.assert_allclose(c.t_s[idx], [1.25, 1.35, 1.45, 1.55])


def test_float_rounding_slack():
    c = cam([0.1 * 3 + 1e-9])  # 0.30000000100 counts as "at 0.3"
    assert c.indices_at_or_before(0.3)[0] == 0


def test_no_frame_before_first_or_after_gap_is_named():
    c = cam(np.arange(10) * 0.1 + 1.0)
    with pytest.raises(ClipError) as e:
        c.indices_at_or_before([0.95], clip_id="clip-7")
    assert e.value.clip_id == "clip-7" and e.value.field_name == "cameras['front']"
    assert "t=0.950s" in str(e.value) and "first frame at 1.000s" in str(e.value)
    gap = cam(np.r_[np.arange(5) * 0.1, 0.8, 0.9])  # frames 0.5..0.7 dropped
    with pytest.raises(ClipError, match="t=0.700s"):
        gap.indices_at_or_before(0.7)
    assert FRAME_TOL_S < DT_S  # a dropped 10 Hz frame is never silently replaced by an older one


def test_clip_with_uncovered_keyframe_is_invalid():
    clip = make_clip()
    c = clip.cameras[0]
    # drop the frames at 1.2 .. 1.4 s: keyframe 0 (index 15, t0 = 1.5 s) needs 1.2 .. 1.5
    keep = [i for i in range(len(c.t_s)) if not 12 <= i <= 14]
    bad = dataclasses.replace(c, t_s=c.t_s[keep], images=tuple(c.images[i] for i in keep))
    with pytest.raises(ClipError, match=r"cameras\['front'\] has no frame within .* t=1.200s.*needed by keyframes\[0\] \(index 15\)"):
        dataclasses.replace(clip, cameras=(bad,)).validate()
    # cut before the VQA frame (index 39; the last keyframe, 39, dropped so only the VQA step needs it)
    short = dataclasses.replace(c, t_s=c.t_s[:39], images=c.images[:39])
    with pytest.raises(ClipError, match=r"t=3.900s.*needed by the VQA frame \(index 39\)"):
        dataclasses.replace(clip, cameras=(short,), keyframes=clip.keyframes[:-1]).validate()


def test_clip_with_offset_and_20hz_cameras_is_valid():
    clip = make_clip()
    t20 = np.arange(80) * 0.05
    cam20 = CameraFrames("front20", t20, tuple(png_bytes(i % 250) for i in range(80)), clip.cameras[0].intrinsics)
    t_off = 0.05 + np.arange(40) * 0.1 - 0.1
    cam_off = CameraFrames("offset", t_off, tuple(png_bytes(i) for i in range(40)), clip.cameras[0].intrinsics)
    dataclasses.replace(clip, cameras=(clip.cameras[0], cam20, cam_off)).validate()


def test_sparse_camera_declared_in_meta():
    clip = make_clip()
    steps = [k.index for k in clip.keyframes] + [clip.vqa_index]
    t0s = clip.ego.t_s[sorted(set(steps))]
    cross = CameraFrames("cross", t0s, tuple(png_bytes(1) for _ in t0s), clip.cameras[0].intrinsics)
    sparse = dataclasses.replace(clip, cameras=(clip.cameras[0], cross))
    with pytest.raises(ClipError, match=r"cameras\['cross'\] has no frame at or before t=1.200s"):
        sparse.validate()  # 4 frames per step expected by default
    dataclasses.replace(sparse, meta={"frames_per_camera": {"cross": 1}}).validate()
    with pytest.raises(ClipError, match=r"meta.frames_per_camera\['cross'\]"):
        dataclasses.replace(sparse, meta={"frames_per_camera": {"cross": 0}}).validate()
