"""The f-theta camera model in the schema: written and read back, validated; old files read as pinhole."""

from __future__ import annotations

import dataclasses

import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from admemo.schema.clip import ClipError
from admemo.schema.io import clip_to_row, read_clips, write_clips
from tests.conftest import make_clip

FW, BW = (0.0, 30.0, 0.0, -2.0, 0.0), (0.0, 0.0333, 0.0, 1e-5, 0.0)


def _ftheta(clip, **kw):
    cam = clip.cameras[0]
    fields = dict(model="ftheta", fw_poly=FW, bw_poly=BW, rig_quat_xyzw=(0.5, -0.5, 0.5, -0.5), rig_xyz_m=(1.7, 0.0, 1.4))
    k = dataclasses.replace(cam.intrinsics, **{**fields, **kw})
    return dataclasses.replace(clip, cameras=(dataclasses.replace(cam, intrinsics=k),))


def test_ftheta_round_trip(tmp_path):
    c = _ftheta(make_clip())
    write_clips(tmp_path / "a.parquet", [c])
    k = next(read_clips(tmp_path / "a.parquet")).cameras[0].intrinsics
    assert k == c.cameras[0].intrinsics
    p = make_clip("pin")
    write_clips(tmp_path / "b.parquet", [p])
    assert next(read_clips(tmp_path / "b.parquet")).cameras[0].intrinsics == p.cameras[0].intrinsics


def test_files_without_the_model_fields_read_as_pinhole(tmp_path):
    row = clip_to_row(make_clip())
    for cam in row["cameras"]:
        for key in ("model", "fw_poly", "bw_poly", "rig_quat_xyzw", "rig_xyz_m"):
            del cam[key]
    pq.write_table(pa.Table.from_pylist([row]), tmp_path / "old.parquet")
    k = next(read_clips(tmp_path / "old.parquet")).cameras[0].intrinsics
    assert k.model == "pinhole" and k.fw_poly == () and k.rig_quat_xyzw is None


@pytest.mark.parametrize("kw, field", [({"model": "fisheye"}, "intrinsics.model"), ({"fw_poly": (1.0,)}, "fw_poly"),
                                       ({"bw_poly": (float("nan"), 1.0)}, "bw_poly"),
                                       ({"rig_quat_xyzw": (0.0, 0.0, 0.0, 2.0)}, "rig_quat_xyzw"),
                                       ({"rig_xyz_m": None}, "rig_xyz_m")])
def test_bad_ftheta_fields_are_named(kw, field):
    with pytest.raises(ClipError, match=field):
        _ftheta(make_clip(), **kw).validate()
