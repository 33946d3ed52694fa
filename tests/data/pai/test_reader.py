"""Reading the synthetic PhysicalAI-AV copy back: tracks vs. the generating motions, frames, bad inputs."""

from __future__ import annotations

import io
import zipfile

import numpy as np
import pandas as pd
import pytest

from admemo.data.pai import PaiDataset, PaiLayoutError, PaiSkip, convert_clip, tracks_clip
from admemo.data.pai.egomotion import read_egomotion
from admemo.data.pai.obstacles import map_class
from admemo.errors import AdmemoError
from admemo.geometry.ftheta import project, rig_to_camera
from admemo.schema.images import decode_image
from admemo.trajectory.frames import wrap_angle

from . import fixture as fx


def _yaw_err(a, b):
    return np.abs(wrap_angle(np.asarray(a) - np.asarray(b))).max()


@pytest.mark.parametrize("cid", ["aws-a", "aws-b", "circle"])
def test_tracks_match_the_generating_motion(pai_root, cid):
    root, truth = pai_root
    clip = tracks_clip(PaiDataset(root), cid)
    syn = truth[cid]
    t = clip.ego.t_s
    assert len(t) == 200 and t[0] == 0.0 and np.allclose(np.diff(t), 0.1)
    assert clip.meta["t0_us"] == fx.T0_US and clip.meta["world_frame"] == "egomotion anchor"
    xy, yaw, v = syn.ego.at(t)
    assert np.abs(clip.ego.xyz_m[:, :2] - xy).max() < 0.01
    assert _yaw_err(clip.ego.yaw_rad, yaw) < 0.01
    assert np.abs(clip.ego.speed_mps - v).max() < 0.01
    a = clip.agents
    assert set(a.ids) == {ag.track_id for ag in syn.agents}
    for ag in syn.agents:
        j = a.ids.index(ag.track_id)
        m = a.valid[j]
        axy, ayaw, _ = ag.motion.at(t)
        assert np.abs(a.xyz_m[j, m, :2] - axy[m]).max() < 0.01
        assert np.abs(a.xyz_m[j, m, 2] - ag.motion.z).max() < 0.01
        assert _yaw_err(a.yaw_rad[j, m], ayaw[m]) < 0.01
        np.testing.assert_allclose(a.size_lwh_m[j], ag.lwh)
        # valid exactly where the truth was sampled on both sides (no extrapolation before/after the track)
        s = fx.OBS_OFFSET_US / 1e6 + 0.1 * np.arange(200)
        s = s[(s >= ag.t_range[0]) & (s <= ag.t_range[1])]
        assert not m[t < s.min() - 1e-9].any() and not m[t > s.max() + 1e-9].any()


def test_circle_drive_geometry(pai_root):
    """A known circle: ego 20 m from (3, 4) at 5 m/s, heading tangent; the bus 26 m from the same centre."""
    root, _ = pai_root
    c = tracks_clip(PaiDataset(root), "circle")
    r = np.hypot(c.ego.xyz_m[:, 0] - 3, c.ego.xyz_m[:, 1] - 4)
    assert np.abs(r - 20).max() < 0.01
    tangent = np.arctan2(c.ego.xyz_m[:, 1] - 4, c.ego.xyz_m[:, 0] - 3) + np.pi / 2
    assert _yaw_err(c.ego.yaw_rad, tangent) < 0.01
    m = c.agents.valid[0]
    rb = np.hypot(c.agents.xyz_m[0, m, 0] - 3, c.agents.xyz_m[0, m, 1] - 4)
    assert np.abs(rb - 26).max() < 0.01 and c.agents.classes == ("bus",)
    assert m.sum() == 59  # samples 8.037 .. 13.937 s cover the timeline points 8.1 .. 13.9 s


def test_gaps_stay_invalid(pai_root):
    root, _ = pai_root
    c = tracks_clip(PaiDataset(root), "aws-a")
    j = c.agents.ids.index("42")
    assert c.agents.classes[j] == "pedestrian"
    t = c.ego.t_s
    # samples at ..., 7.937 then 8.537 (gap 0.6 s > 0.25 s): 8.0 .. 8.5 invalid, 7.9 and 8.6 valid
    gap = (t > 7.94) & (t < 8.53)
    assert not c.agents.valid[j, gap].any() and c.agents.valid[j, (t > 0.04) & ~gap].all()
    # with a longer bridge the gap is interpolated
    c2 = tracks_clip(PaiDataset(root), "aws-a", max_gap_s=1.0)
    assert c2.agents.valid[j, gap].all()


def test_egomotion_interpolation_and_slerp():
    t = np.array([0, 100_000], np.int64)
    q = np.array([[0, 0, 0, 1.0], [0, 0, np.sin(0.5), np.cos(0.5)]])  # yaw 0 -> 1 rad
    df = pd.DataFrame({"timestamp": t, "x": [0.0, 2.0], "y": [0.0, 4.0], "z": [0.0, 0.0], "qx": q[:, 0], "qy": q[:, 1],
                       "qz": q[:, 2], "qw": q[:, 3], "vx": [1.0, 3.0], "vy": [0.0, 0.0], "vz": [0.0, 0.0]})
    b = io.BytesIO()
    df.to_parquet(b)
    ego = read_egomotion(b.getvalue(), "x")
    p, R = ego.pose_at([25_000, 50_000])
    np.testing.assert_allclose(p, [[0.5, 1.0, 0], [1.0, 2.0, 0]])
    np.testing.assert_allclose(np.arctan2(R[:, 1, 0], R[:, 0, 0]), [0.25, 0.5], atol=1e-12)
    np.testing.assert_allclose(ego.velocity_at([50_000])[0], [2.0, 0, 0])
    with pytest.raises(ValueError):
        ego.pose_at([100_001])


def test_frames_are_the_latest_at_or_before_each_time(pai_root):
    root, _ = pai_root
    clip = convert_clip(PaiDataset(root), "aws-a", (fx.CAM,))
    assert clip.mcq is not None and len(clip.keyframes) >= 2
    cam = clip.camera(fx.CAM)
    ts = (fx.camera_ts(20.0) - fx.T0_US) / 1e6
    steps = [k.index for k in clip.keyframes] + [clip.vqa_index]
    checked = 0
    for s in steps:
        for back in (0.3, 0.2, 0.1, 0.0):
            want_t = clip.ego.t_s[s] - back
            i = cam.indices_at_or_before([want_t])[0]
            k_true = int(np.flatnonzero(ts <= want_t + 1e-9)[-1])  # the latest frame at or before
            assert cam.t_s[i] == pytest.approx(ts[k_true]) and cam.t_s[i] <= want_t + 1e-9
            assert fx.read_frame_index(decode_image(cam.images[i])) == k_true  # the decoded pixels are that frame
            checked += 1
    assert checked == 4 * len(steps)
    k = cam.intrinsics
    assert k.model == "ftheta" and (k.width, k.height) == (fx.CAM_W, fx.CAM_H)
    np.testing.assert_allclose(k.fw_poly, fx.FW_POLY)
    assert k.pitch_rad == pytest.approx(0.0, abs=1e-9) and k.yaw_rad == pytest.approx(0.0, abs=1e-9)
    # a rig point 10 m straight ahead of the camera projects to the principal point
    uv = project(k, rig_to_camera([fx.CAM_XYZ[0] + 10, 0, fx.CAM_XYZ[2]], k.rig_quat_xyzw, k.rig_xyz_m))
    np.testing.assert_allclose(uv, [k.cx, k.cy], atol=1e-9)


def test_resized_frames_rescale_the_calibration(pai_root):
    root, _ = pai_root
    clip = convert_clip(PaiDataset(root), "aws-a", (fx.CAM,), width=32)
    k = clip.camera().intrinsics
    assert (k.width, k.height) == (32, 24)
    np.testing.assert_allclose(k.fw_poly, np.array(fx.FW_POLY) / 2)
    assert decode_image(clip.camera().images[0]).shape == (24, 32, 3)


def test_curation_runs_on_real_tracks(pai_root):
    root, _ = pai_root
    ds = PaiDataset(root)
    for cid in ("aws-a", "aws-b", "aws-c"):
        c = convert_clip(ds, cid, (fx.CAM,))
        assert abs(c.meta["arrivals"]["ego"] - 6.0) < 0.15 and c.mcq.options[c.mcq.correct[0]] == "ego arrives earlier"
    with pytest.raises(PaiSkip) as e:
        convert_clip(ds, "circle", (fx.CAM,))
    assert e.value.reason == "ego_never_stops"
    c = convert_clip(ds, "circle", (fx.CAM,), curate=False)  # uncurated: frames at every covered 10 Hz sample
    assert not c.keyframes and len(c.camera().images) == 200


def test_class_table():
    assert [map_class(x) for x in ("automobile", "Heavy_Truck", "bus", "person", "rider", "weird")] == \
        ["car", "truck", "bus", "pedestrian", "cyclist", "other"]


# ---- bad inputs: named errors (whole copy) or PaiSkip with a reason (one clip) ----

def _one(tmp_path, clip_id="bad", **kw):
    return write_and_open(tmp_path, [fx.allway_clip(clip_id)], **kw)


def write_and_open(tmp_path, clips, **kw):
    return PaiDataset(fx.write_fixture(tmp_path / "root", clips, **kw))


def _reason(ds, cid="bad"):
    with pytest.raises(PaiSkip) as e:
        convert_clip(ds, cid, (fx.CAM,))
    assert cid in str(e.value)
    return e.value.reason, e.value.detail


def test_missing_feature_from_presence_table(tmp_path):
    ds = _one(tmp_path, presence={"bad": {fx.CAM: False}}, presence_name="feature_presence.parquet")
    r, d = _reason(ds)
    assert r == "missing_feature" and fx.CAM in d


def test_missing_member(tmp_path):
    ds = _one(tmp_path, members={("bad", "obstacle.offline.obstacle.offline.parquet"): None})
    r, d = _reason(ds)
    assert r == "missing_feature" and "obstacle.offline" in d and "bad.obstacle.offline.parquet" in d


def test_truncated_zip(tmp_path):
    ds = _one(tmp_path)
    p = ds.chunk_file("bad", "egomotion")
    p.write_bytes(p.read_bytes()[: p.stat().st_size // 2])
    r, d = _reason(PaiDataset(ds.root))
    assert r == "corrupt_chunk" and str(p) in d


def test_corrupt_member_crc(tmp_path):
    ds = _one(tmp_path)
    p = ds.chunk_file("bad", "egomotion")
    with zipfile.ZipFile(p) as z:
        info = z.infolist()[0]
    raw = bytearray(p.read_bytes())
    start = info.header_offset + 30 + len(info.filename) + len(info.extra)
    raw[start + 40] ^= 0xFF  # flip bits inside the compressed data
    p.write_bytes(bytes(raw))
    assert _reason(PaiDataset(ds.root))[0] == "corrupt_chunk"


def test_wrong_columns(tmp_path):
    df = fx.obstacles_df(fx.allway_clip("bad")).drop(columns=["label_class"])
    ds = _one(tmp_path, members={("bad", "obstacle.offline.obstacle.offline.parquet"): fx._parquet_bytes(df)})
    r, d = _reason(ds)
    assert r == "bad_columns" and "label_class" in d


@pytest.mark.parametrize("what", ["egomotion", "camera"])
def test_unsorted_timestamps(tmp_path, what):
    if what == "egomotion":
        df = fx.egomotion_df(fx.allway_clip("bad"))
        df.loc[[10, 11], "timestamp"] = df.loc[[11, 10], "timestamp"].to_numpy()
        key, b = ("bad", "egomotion.egomotion.parquet"), fx._parquet_bytes(df)
    else:
        ts = fx.camera_ts(20.0)
        ts[[100, 101]] = ts[[101, 100]]
        key, b = ("bad", f"{fx.CAM}.{fx.CAM}.timestamps.parquet"), fx._parquet_bytes(pd.DataFrame({"timestamp": ts}))
    r, d = _reason(_one(tmp_path, members={key: b}))
    assert r == "bad_timestamps" and ("[11]" in d or "[101]" in d)


def test_too_short_and_not_in_index(tmp_path):
    short = fx.allway_clip("bad")
    short.duration = 5.0
    ds = write_and_open(tmp_path, [short])
    assert _reason(ds)[0] == "too_short"
    assert _reason(ds, "nope")[0] == "not_in_index"


def test_layout_errors(tmp_path):
    with pytest.raises(AdmemoError, match="no such dataset directory"):
        PaiDataset(tmp_path / "none")
    (tmp_path / "empty").mkdir()
    with pytest.raises(PaiLayoutError, match="features.csv"):
        PaiDataset(tmp_path / "empty")
    ds = _one(tmp_path)
    pd.DataFrame({"feature": ["egomotion"]}).to_csv(ds.root / "features.csv", index=False)
    with pytest.raises(PaiLayoutError, match="chunk_path"):
        PaiDataset(ds.root)


@pytest.mark.parametrize("order", [("blurred_boxes", "frame_timestamps", "video"),
                                   ("video", "blurred_boxes", "frame_timestamps")])
def test_camera_members_are_read_by_role_in_any_order(tmp_path, order):
    """A real camera zip holds two Parquet members (frame_timestamps, blurred_boxes); the devkit reads each by its
    role in clip_files_in_zip, and so do we, whatever order features.csv and the zip list them in."""
    from admemo.data.pai.cameras import camera_frames
    c = fx.allway_clip("bad", short=True)
    ds = write_and_open(tmp_path, [c], camera_roles=order)
    assert list(ds.features[fx.CAM][1]) == list(order)
    with zipfile.ZipFile(ds.chunk_file("bad", fx.CAM)) as z:  # both Parquet members are there
        assert sum(n.endswith(".parquet") for n in z.namelist()) == 2
    times = np.array([0.0, 1.05, 3.3])
    cam = camera_frames(ds, "bad", fx.CAM, fx.T0_US, times)
    ts = fx.camera_ts(c.duration)
    want = [int(np.searchsorted(ts, fx.T0_US + t * 1e6, side="right") - 1) for t in times]
    assert [fx.read_frame_index(decode_image(b)) for b in cam.images] == want
    np.testing.assert_allclose(cam.t_s, (ts[want] - fx.T0_US) / 1e6)


def test_a_feature_without_the_role_is_a_layout_error(tmp_path):
    ds = write_and_open(tmp_path, [fx.allway_clip("bad", short=True)], camera_roles=("video", "blurred_boxes"))
    with pytest.raises(PaiLayoutError, match=r"no member role 'frame_timestamps'.*roles: \['blurred_boxes', 'video'\]"):
        ds.read_member("bad", fx.CAM, "frame_timestamps")


def test_an_egomotion_hole_is_masked_never_interpolated(tmp_path):
    c = fx.allway_clip("bad", short=True)  # the ego brakes from 8 m/s to a stop between 1.0 and 3.5 s
    ds = write_and_open(tmp_path, [c], ego_holes={"bad": [(1.5, 3.0), (6.0, 6.15)]})
    clip = tracks_clip(ds, "bad")
    t = clip.ego.t_s + (clip.meta["t0_us"] - fx.T0_US) / 1e6
    (h0, h1), = clip.meta["pai_egomotion_holes_s"]  # the last sample before, the first after (9.7 ms grid)
    assert h0 == pytest.approx(1.494, abs=1e-3) and h1 == pytest.approx(3.007, abs=1e-3)
    hole = (t > h0) & (t < h1)
    assert hole.sum() == 16 and not clip.ego.valid[hole].any() and clip.ego.valid[~hole].all()  # 0.15 s: bridged
    assert np.isnan(clip.ego.xyz_m[hole]).all()
    xy, _, v = c.ego.at(t[~hole])
    assert np.abs(clip.ego.xyz_m[~hole, :2] - xy).max() < 0.01 and np.abs(clip.ego.speed_mps[~hole] - v).max() < 0.05
    assert clip.meta["pai_obstacle_rows_in_egomotion_holes"] > 0  # their rig pose is unknown: dropped
    j = clip.agents.ids.index("17")
    assert not clip.agents.valid[j, (t > 1.65) & (t < 2.85)].any()
    r, d = _reason(ds)
    assert r == "ego_gap" and "not interpolated" in d
    ego = read_egomotion(ds.read_member("bad", "egomotion", "egomotion"), "bad")
    with pytest.raises(ValueError, match="inside an egomotion hole"):
        ego.pose_at([fx.T0_US + 2_000_000])
