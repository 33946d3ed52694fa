"""Reading clip files: every clip validated, errors name file / clip / field, skip mode counts."""

import dataclasses

import numpy as np
import pyarrow.parquet as pq
import pytest

from admemo.errors import AdmemoError
from admemo.schema import ClipError, ClipWriter, SkipReport, clip_ids, read_clip, read_clips, write_clips
from tests.conftest import make_clip


def write_raw(path, clips):
    with ClipWriter(path, validate=False) as w:
        for c in clips:
            w.write(c)
    return path


def nan_clip(cid):
    c = make_clip(cid)
    xyz = c.ego.xyz_m.copy()
    xyz[37, 1] = np.nan
    return dataclasses.replace(c, ego=dataclasses.replace(c.ego, xyz_m=xyz))


def test_read_refuses_invalid_clip_naming_file_clip_and_field(tmp_path):
    p = write_raw(tmp_path / "test.parquet", [make_clip("ok-1"), nan_clip("aws-000012"), make_clip("ok-2")])
    it = read_clips(p)
    assert next(it).clip_id == "ok-1"
    with pytest.raises(ClipError) as e:
        next(it)
    assert str(e.value) == f"{p}: clip 'aws-000012': ego.xyz_m[37] is NaN or infinite"
    assert isinstance(e.value, AdmemoError) and isinstance(e.value, ValueError) and e.value.path == str(p)


def test_skip_mode_counts_and_keeps_the_rest(tmp_path):
    bad_mem = make_clip("bad-mem")
    bad_mem = dataclasses.replace(bad_mem, keyframes=(dataclasses.replace(bad_mem.keyframes[0], memory="a\nb"),)
                                  + bad_mem.keyframes[1:])
    p = write_raw(tmp_path / "x.parquet", [make_clip("a"), nan_clip("b"), bad_mem, make_clip("c")])
    rep = SkipReport(keep=1)
    got = [c.clip_id for c in read_clips(p, on_invalid="skip", report=rep)]
    assert got == ["a", "c"]
    assert rep.count == 2 and len(rep.reasons) == 1 and "clip 'b': ego.xyz_m[37]" in rep.reasons[0]
    assert rep.summary().startswith("skipped 2 invalid clips; first reasons: ")
    assert rep.summary().endswith("(1 more)")
    assert SkipReport().summary() == "no invalid clips skipped"
    with pytest.raises(ValueError, match="on_invalid"):
        next(read_clips(p, on_invalid="ignore"))


def test_duplicate_clip_id_in_a_file(tmp_path):
    p = write_raw(tmp_path / "d.parquet", [make_clip("a"), make_clip("a")])
    with pytest.raises(ClipError, match=r"clip 'a': clip_id is a duplicate \(rows 0 and 1\)"):
        list(read_clips(p))


@pytest.mark.parametrize("make,expect", [
    (lambda p: None, "no such file"),
    (lambda p: p.mkdir(), "is a directory"),
    (lambda p: p.write_bytes(b"PNG not parquet" * 10), "not a readable Parquet file"),
    (lambda p: p.write_bytes(b""), "not a readable Parquet file"),
    (lambda p: pq.write_table(__import__("pyarrow").table({"x": [1]}), p), "not an admemo clip file (missing columns"),
])
def test_unreadable_files_are_named(tmp_path, make, expect):
    p = tmp_path / "f.parquet"
    make(p)
    for fn in (lambda: list(read_clips(p)), lambda: clip_ids(p), lambda: read_clip(p, "a")):
        with pytest.raises(AdmemoError) as e:
            fn()
        assert str(e.value).startswith(f"{p}: ") and expect in str(e.value)


def test_truncated_file_is_named(tmp_path):
    p = tmp_path / "t.parquet"
    write_clips(p, [make_clip("a"), make_clip("b")])
    data = p.read_bytes()
    p.write_bytes(data[: len(data) // 2])
    with pytest.raises(AdmemoError, match=f"^{p}: not a readable Parquet file"):
        list(read_clips(p, on_invalid="skip"))  # a broken file is an error even in skip mode


def flip_data_page_byte(path):
    """Flip one byte inside the first data page of ego_xyz_m (row group 0)."""
    col = pq.ParquetFile(path).metadata.row_group(0).column(2)
    assert col.path_in_schema == "ego_xyz_m.list.element"
    end = (col.dictionary_page_offset or col.data_page_offset) + col.total_compressed_size
    data = bytearray(path.read_bytes())
    data[end - 10] ^= 0xFF
    path.write_bytes(bytes(data))


def test_page_checksum_catches_a_flipped_byte(tmp_path):
    p = tmp_path / "c.parquet"
    write_clips(p, [make_clip("a"), make_clip("b")])
    assert pq.ParquetFile(p).metadata.row_group(0).column(2).total_compressed_size > 0
    flip_data_page_byte(p)
    with pytest.raises(AdmemoError, match=rf"^{p}: row group 0 \(rows 0..1\) is unreadable: .*CRC checksum"):
        list(read_clips(p))
    rep = SkipReport()
    assert list(read_clips(p, on_invalid="skip", report=rep)) == [] and rep.count == 2


def test_read_clip_and_clip_ids(tmp_path):
    p = write_raw(tmp_path / "r.parquet", [make_clip("a"), nan_clip("b")])
    assert clip_ids(p) == ["a", "b"]
    assert read_clip(p, "a").clip_id == "a"
    assert read_clip(p, "a", columns_without_frames=True).cameras == ()
    with pytest.raises(ClipError, match=rf"^{p}: clip 'b': ego.xyz_m\[37\]"):
        read_clip(p, "b")
    with pytest.raises(KeyError) as e:  # also an AdmemoError, message unquoted
        read_clip(p, "zz")
    assert isinstance(e.value, AdmemoError) and str(e.value) == f"{p}: no clip 'zz'"


def test_without_frames_skips_camera_checks_only(tmp_path):
    c = make_clip("a")
    bad_cam = dataclasses.replace(c, cameras=(dataclasses.replace(c.cameras[0], images=(b"junk",) * 40),))
    p = write_raw(tmp_path / "w.parquet", [bad_cam, nan_clip("b")])
    it = read_clips(p, columns_without_frames=True)
    assert next(it).clip_id == "a"
    with pytest.raises(ClipError, match="clip 'b'"):
        next(it)


def test_writer_names_file(tmp_path):
    with pytest.raises(ClipError, match=rf"^{tmp_path / 'o.parquet'}: clip 'b': ego.xyz_m\[37\]"):
        write_clips(tmp_path / "o.parquet", [make_clip("a"), nan_clip("b")])
    assert not (tmp_path / "o.parquet").exists() and not (tmp_path / "o.parquet.tmp").exists()


def test_written_with_page_checksums(tmp_path):
    p = tmp_path / "k.parquet"
    write_clips(p, [make_clip("a")])
    flip_data_page_byte(p)
    with pytest.raises(OSError, match="CRC"):  # any checksum-verifying reader detects it
        pq.read_table(p, page_checksum_verification=True)


def test_file_from_before_camera_yaw_reads_as_zero(tmp_path):
    import pyarrow as pa

    from admemo.schema.io import SCHEMA, clip_to_row
    cams = SCHEMA.field("cameras").type.value_type
    old_cam = pa.struct([f for f in cams if f.name != "yaw_rad"])
    old = pa.schema([pa.field("cameras", pa.list_(old_cam)) if f.name == "cameras" else f for f in SCHEMA])
    row = clip_to_row(make_clip("a"))
    for c in row["cameras"]:
        del c["yaw_rad"]
    pq.write_table(pa.Table.from_pylist([row], schema=old), tmp_path / "old.parquet")
    (clip,) = read_clips(tmp_path / "old.parquet")
    assert clip.cameras[0].intrinsics.yaw_rad == 0.0
    c = make_clip("b")
    yawed = dataclasses.replace(c, cameras=(dataclasses.replace(
        c.cameras[0], intrinsics=dataclasses.replace(c.cameras[0].intrinsics, yaw_rad=1.2)),))
    write_clips(tmp_path / "new.parquet", [yawed])
    assert next(read_clips(tmp_path / "new.parquet")).cameras[0].intrinsics.yaw_rad == 1.2


def test_clip_error_pickles():
    import pickle
    e = pickle.loads(pickle.dumps(ClipError("c", "f", "is bad", "x.parquet")))
    assert str(e) == "x.parquet: clip 'c': f is bad" and e.field_name == "f"
