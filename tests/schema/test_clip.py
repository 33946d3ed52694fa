import dataclasses

import numpy as np
import pytest

from admemo.schema import ClipError, Keyframe, MCQ, read_clip, read_clips, write_clips
from tests.conftest import make_clip


def assert_clips_equal(a, b):
    assert a.clip_id == b.clip_id and a.meta == b.meta and a.vqa_index == b.vqa_index and a.mcq == b.mcq
    for f in ("t_s", "xyz_m", "yaw_rad", "speed_mps", "valid"):
        np.testing.assert_array_equal(getattr(a.ego, f), getattr(b.ego, f))
    for f in ("size_lwh_m", "xyz_m", "yaw_rad", "valid"):
        np.testing.assert_array_equal(getattr(a.agents, f), getattr(b.agents, f))
    assert a.agents.ids == b.agents.ids and a.agents.classes == b.agents.classes
    assert len(a.keyframes) == len(b.keyframes)
    for x, y in zip(a.keyframes, b.keyframes):
        assert (x.index, x.memory, x.cot) == (y.index, y.memory, y.cot)
        np.testing.assert_array_equal(x.future_xy_m, y.future_xy_m)
    for x, y in zip(a.cameras, b.cameras):
        assert x.name == y.name and x.images == y.images and x.intrinsics == y.intrinsics
        np.testing.assert_array_equal(x.t_s, y.t_s)


def test_roundtrip_exact(tmp_path, clip):
    clips = [clip, make_clip("clip-1", n_agents=0), make_clip("clip-2", n_t=104, n_agents=3)]
    assert write_clips(tmp_path / "a.parquet", clips) == 3
    back = list(read_clips(tmp_path / "a.parquet"))
    for a, b in zip(clips, back):
        assert_clips_equal(a, b)
    assert_clips_equal(read_clip(tmp_path / "a.parquet", "clip-2"), clips[2])
    with pytest.raises(KeyError):
        read_clip(tmp_path / "a.parquet", "nope")


def _replace_ego(clip, **kw):
    return dataclasses.replace(clip, ego=dataclasses.replace(clip.ego, **kw))


@pytest.mark.parametrize("mutate,field", [
    (lambda c: _replace_ego(c, xyz_m=np.where(np.arange(c.num_t)[:, None] == 37, np.nan, c.ego.xyz_m)), "ego.xyz_m[37]"),
    (lambda c: _replace_ego(c, yaw_rad=c.ego.yaw_rad[:-1]), "ego.yaw_rad"),
    (lambda c: _replace_ego(c, t_s=c.ego.t_s[::-1].copy()), "ego.t_s"),
    (lambda c: _replace_ego(c, speed_mps=-c.ego.speed_mps), "ego.speed_mps"),
    (lambda c: dataclasses.replace(c, keyframes=c.keyframes + (Keyframe(c.num_t - 10, "m", "c", np.zeros((64, 2))),)),
     "keyframes[7].index"),
    (lambda c: dataclasses.replace(c, keyframes=(dataclasses.replace(c.keyframes[0], future_xy_m=np.zeros((63, 2))),)),
     "keyframes[0].future_xy_m"),
    (lambda c: dataclasses.replace(c, mcq=MCQ("q", ("a", "b"), (2,))), "mcq.correct"),
    (lambda c: dataclasses.replace(c, agents=dataclasses.replace(c.agents, xyz_m=c.agents.xyz_m[:, :-1])), "agents.xyz_m"),
    (lambda c: dataclasses.replace(c, cameras=(dataclasses.replace(c.cameras[0], images=(b"notanimage",) * 40),)),
     "cameras['front'].images[0]"),
])
def test_bad_input_names_clip_and_field(clip, mutate, field):
    bad = mutate(clip)
    with pytest.raises(ClipError) as e:
        bad.validate()
    assert e.value.clip_id == "clip-0"
    assert e.value.field_name.startswith(field), e.value
    assert "clip 'clip-0'" in str(e.value)


def test_invalid_poses_are_masked_not_rejected(clip):
    xyz = clip.ego.xyz_m.copy()
    xyz[110] = np.nan  # after the last keyframe's future (39 + 64): no step reads it
    valid = clip.ego.valid.copy()
    valid[110] = False
    _replace_ego(clip, xyz_m=xyz, valid=valid).validate()  # no error: the NaN sample is marked invalid
    valid[2], xyz[2] = False, np.nan  # inside keyframe 0's 1.6 s history: the agent would read it
    with pytest.raises(ClipError, match=r"keyframes\[0\]\.index = 15 has invalid ego poses in its 1.6 s history"):
        _replace_ego(clip, xyz_m=xyz, valid=valid).validate()


def test_writer_rejects_bad_clip_and_keeps_file_absent(tmp_path, clip):
    bad = _replace_ego(clip, speed_mps=-clip.ego.speed_mps)
    with pytest.raises(ClipError):
        write_clips(tmp_path / "b.parquet", [clip, bad])
    assert not (tmp_path / "b.parquet").exists()


def _kf0(c, **kw):
    return dataclasses.replace(c, keyframes=(dataclasses.replace(c.keyframes[0], **kw),) + c.keyframes[1:])


def _cam0(c, **kw):
    return dataclasses.replace(c, cameras=(dataclasses.replace(c.cameras[0], **kw),))


def _jpeg(w, h):
    import io

    from PIL import Image
    buf = io.BytesIO()
    Image.fromarray(np.zeros((h, w, 3), np.uint8)).save(buf, format="JPEG")
    return buf.getvalue()


@pytest.mark.parametrize("mutate,field,problem", [
    (lambda c: _kf0(c, memory=b"bytes memory"), "keyframes[0].memory", "must be a str, got bytes"),
    (lambda c: _kf0(c, memory="two\rlines"), "keyframes[0].memory", "one line"),
    (lambda c: _kf0(c, memory="para\u2029graph"), "keyframes[0].memory", "one line"),
    (lambda c: _kf0(c, cot=None), "keyframes[0].cot", "must be a str"),
    (lambda c: _kf0(c, index=15.0), "keyframes[0].index", "must be an int"),
    (lambda c: dataclasses.replace(c, mcq=MCQ("", ("a", "b"), (0,))), "mcq.question", "non-empty"),
    (lambda c: dataclasses.replace(c, mcq=MCQ("q", ("a", ""), (0,))), "mcq.options[1]", "non-empty"),
    (lambda c: dataclasses.replace(c, mcq=MCQ("q", ("a", "a"), (0,))), "mcq.options", "not unique"),
    (lambda c: dataclasses.replace(c, mcq=MCQ("q", tuple(f"o{i}" for i in range(27)), (0,))), "mcq.options", "27 options"),
    (lambda c: dataclasses.replace(c, mcq=MCQ("q", ("a", "b"), (0, 0))), "mcq.correct", "duplicate"),
    (lambda c: dataclasses.replace(c, mcq=MCQ("q", ("a", "b"), (True,))), "mcq.correct", "must hold ints"),
    (lambda c: dataclasses.replace(c, mcq=MCQ("q", ("a", "b"), (-1,))), "mcq.correct", "outside"),
    (lambda c: dataclasses.replace(c, vqa_index=35), "vqa_index", "before the last keyframe (index 39)"),
    (lambda c: dataclasses.replace(c, vqa_index=None), "vqa_index", "is missing but the clip has an MCQ"),
    (lambda c: dataclasses.replace(c, meta={"x": object()}), "meta", "JSON-serialisable"),
    (lambda c: dataclasses.replace(c, meta={"x": np.int64(3)}), "meta", "JSON-serialisable"),
    (lambda c: dataclasses.replace(c, agents=dataclasses.replace(c.agents, classes=("car", ""))), "agents.classes[1]", "non-empty"),
    (lambda c: dataclasses.replace(c, agents=dataclasses.replace(c.agents, classes=("car", None))), "agents.classes[1]", "non-empty"),
    (lambda c: _cam0(c, intrinsics=dataclasses.replace(c.cameras[0].intrinsics, width=16)), "cameras['front'].images[0]",
     "is 8x4 px but the intrinsics say 16x4"),
    (lambda c: _cam0(c, images=(_jpeg(8, 5),) * 40), "cameras['front'].images[0]", "is 8x5 px but the intrinsics say 8x4"),
    (lambda c: _cam0(c, images=(c.cameras[0].images[0][:20],) * 40), "cameras['front'].images[0]", "truncated"),
    (lambda c: _cam0(c, intrinsics=dataclasses.replace(c.cameras[0].intrinsics, cx=float("nan"))), "cameras['front'].intrinsics", "NaN"),
    (lambda c: _cam0(c, intrinsics=dataclasses.replace(c.cameras[0].intrinsics, width=None)), "cameras['front'].intrinsics", "positive ints"),
    (lambda c: _cam0(c, name=""), "cameras.name", "non-empty"),
    (lambda c: _cam0(c, t_s=c.cameras[0].t_s + 1.3), "cameras['front']", "no frame at or before t=1.200s (first frame at 1.300s)"),
])
def test_extended_checks_name_clip_field_and_problem(clip, mutate, field, problem):
    with pytest.raises(ClipError) as e:
        mutate(clip).validate()
    assert e.value.clip_id == "clip-0" and e.value.field_name == field, e.value
    assert problem in e.value.problem, e.value


def test_jpeg_header_size_matches(clip):
    from admemo.schema.validate import image_size
    assert image_size(_jpeg(8, 4)) == (8, 4) and image_size(clip.cameras[0].images[0]) == (8, 4)
    _cam0(clip, images=(_jpeg(8, 4),) * 40).validate()  # a right-size JPEG is fine
    dataclasses.replace(clip, cameras=()).validate()  # tracks-only clip (before rendering) is valid
