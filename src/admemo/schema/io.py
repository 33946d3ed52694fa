"""Clips on disk: one Parquet file, one row per clip (format in ``docs/format.md``).

Arrays are stored flattened in float64 (bools as bool) with their shape implied by ``T`` (the
length of ``ego_t_s``) and ``A`` (the number of agent ids), so a read gives back the exact
arrays that were written. Camera frames are the encoded PNG/JPEG bytes themselves.

>>> with ClipWriter("train.parquet") as w:     # doctest: +SKIP
...     w.write(clip)
>>> clips = list(read_clips("train.parquet"))  # doctest: +SKIP
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Iterable, Iterator

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from admemo.schema.clip import (MCQ, AgentTracks, CameraFrames, CameraIntrinsics, Clip, ClipError,
                                EgoTrack, Keyframe)

FORMAT_VERSION = 1

_f64 = pa.list_(pa.float64())
SCHEMA = pa.schema([
    ("clip_id", pa.string()),
    ("ego_t_s", _f64), ("ego_xyz_m", _f64), ("ego_yaw_rad", _f64), ("ego_speed_mps", _f64),
    ("ego_valid", pa.list_(pa.bool_())),
    ("agent_ids", pa.list_(pa.string())), ("agent_classes", pa.list_(pa.string())),
    ("agent_size_lwh_m", _f64), ("agent_xyz_m", _f64), ("agent_yaw_rad", _f64),
    ("agent_valid", pa.list_(pa.bool_())),
    ("keyframes", pa.list_(pa.struct([("index", pa.int32()), ("memory", pa.string()),
                                      ("cot", pa.string()), ("future_xy_m", _f64)]))),
    ("mcq", pa.struct([("question", pa.string()), ("options", pa.list_(pa.string())),
                       ("correct", pa.list_(pa.int32())), ("rationale", pa.string())])),
    ("vqa_index", pa.int32()),
    ("cameras", pa.list_(pa.struct([
        ("name", pa.string()), ("t_s", _f64), ("width", pa.int32()), ("height", pa.int32()),
        ("fx", pa.float64()), ("fy", pa.float64()), ("cx", pa.float64()), ("cy", pa.float64()),
        ("mount_xyz_m", _f64), ("pitch_rad", pa.float64()), ("images", pa.list_(pa.binary()))]))),
    ("meta_json", pa.string()),
], metadata={b"admemo_format_version": str(FORMAT_VERSION).encode()})


def _flat(a) -> list:
    return np.asarray(a, dtype=np.float64).ravel().tolist()


def clip_to_row(c: Clip) -> dict:
    a = c.agents
    return {
        "clip_id": c.clip_id,
        "ego_t_s": _flat(c.ego.t_s), "ego_xyz_m": _flat(c.ego.xyz_m), "ego_yaw_rad": _flat(c.ego.yaw_rad),
        "ego_speed_mps": _flat(c.ego.speed_mps), "ego_valid": np.asarray(c.ego.valid, bool).tolist(),
        "agent_ids": list(a.ids), "agent_classes": list(a.classes),
        "agent_size_lwh_m": _flat(a.size_lwh_m), "agent_xyz_m": _flat(a.xyz_m),
        "agent_yaw_rad": _flat(a.yaw_rad), "agent_valid": np.asarray(a.valid, bool).ravel().tolist(),
        "keyframes": [{"index": int(k.index), "memory": k.memory, "cot": k.cot,
                       "future_xy_m": _flat(k.future_xy_m)} for k in c.keyframes],
        "mcq": None if c.mcq is None else {"question": c.mcq.question, "options": list(c.mcq.options),
                                          "correct": [int(i) for i in c.mcq.correct],
                                          "rationale": c.mcq.rationale},
        "vqa_index": c.vqa_index,
        "cameras": [{"name": cam.name, "t_s": _flat(cam.t_s), "width": cam.intrinsics.width,
                     "height": cam.intrinsics.height, "fx": cam.intrinsics.fx, "fy": cam.intrinsics.fy,
                     "cx": cam.intrinsics.cx, "cy": cam.intrinsics.cy,
                     "mount_xyz_m": list(cam.intrinsics.mount_xyz_m), "pitch_rad": cam.intrinsics.pitch_rad,
                     "images": list(cam.images)} for cam in c.cameras],
        "meta_json": json.dumps(c.meta, sort_keys=True),
    }


def row_to_clip(r: dict) -> Clip:
    cid = r["clip_id"]
    try:
        t = np.asarray(r["ego_t_s"], np.float64)
        n, na = len(t), len(r["agent_ids"])
        ego = EgoTrack(t, np.asarray(r["ego_xyz_m"]).reshape(n, 3), np.asarray(r["ego_yaw_rad"]),
                       np.asarray(r["ego_speed_mps"]), np.asarray(r["ego_valid"], bool))
        agents = AgentTracks(tuple(r["agent_ids"]), tuple(r["agent_classes"]),
                             np.asarray(r["agent_size_lwh_m"], np.float64).reshape(na, 3),
                             np.asarray(r["agent_xyz_m"], np.float64).reshape(na, n, 3),
                             np.asarray(r["agent_yaw_rad"], np.float64).reshape(na, n),
                             np.asarray(r["agent_valid"], bool).reshape(na, n))
        kfs = tuple(Keyframe(int(k["index"]), k["memory"], k["cot"],
                             np.asarray(k["future_xy_m"], np.float64).reshape(-1, 2)) for k in r["keyframes"])
    except ValueError as err:  # reshape of a malformed row
        raise ClipError(cid, "arrays", f"do not match T/A: {err}") from err
    q = r["mcq"]
    mcq = None if q is None else MCQ(q["question"], tuple(q["options"]), tuple(q["correct"]), q["rationale"] or "")
    cams = tuple(CameraFrames(c["name"], np.asarray(c["t_s"], np.float64), tuple(c["images"]),
                              CameraIntrinsics(c["width"], c["height"], c["fx"], c["fy"], c["cx"], c["cy"],
                                               tuple(c["mount_xyz_m"]), c["pitch_rad"]))
                 for c in r["cameras"])
    return Clip(cid, ego, agents, cams, kfs, mcq, r["vqa_index"], json.loads(r["meta_json"] or "{}"))


class ClipWriter:
    """Streams clips to a Parquet file in row groups of ``batch`` clips; atomic on close."""

    def __init__(self, path: str | os.PathLike, batch: int = 32, validate: bool = True):
        self.path, self.batch, self.validate = Path(path), batch, validate
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._tmp = self.path.with_suffix(self.path.suffix + ".tmp")
        self._writer = pq.ParquetWriter(self._tmp, SCHEMA, compression="zstd")
        self._rows: list[dict] = []
        self.count = 0

    def write(self, clip: Clip) -> None:
        if self.validate:
            clip.validate()
        self._rows.append(clip_to_row(clip))
        self.count += 1
        if len(self._rows) >= self.batch:
            self._flush()

    def _flush(self) -> None:
        if self._rows:
            self._writer.write_table(pa.Table.from_pylist(self._rows, schema=SCHEMA))
            self._rows = []

    def close(self) -> None:
        self._flush()
        self._writer.close()
        os.replace(self._tmp, self.path)

    def __enter__(self) -> "ClipWriter":
        return self

    def __exit__(self, exc_type, *_) -> None:
        if exc_type is None:
            self.close()
        else:
            self._writer.close()
            self._tmp.unlink(missing_ok=True)


def write_clips(path: str | os.PathLike, clips: Iterable[Clip]) -> int:
    with ClipWriter(path) as w:
        for c in clips:
            w.write(c)
    return w.count


def read_clips(path: str | os.PathLike, columns_without_frames: bool = False) -> Iterator[Clip]:
    """Yield the clips of a file in order. ``columns_without_frames`` skips image bytes (fast stats)."""
    f = pq.ParquetFile(path)
    for g in range(f.num_row_groups):
        tbl = f.read_row_group(g)
        if columns_without_frames:
            tbl = tbl.drop_columns(["cameras"]).append_column(
                "cameras", pa.array([[]] * tbl.num_rows, SCHEMA.field("cameras").type))
        for r in tbl.to_pylist():
            yield row_to_clip(r)


def clip_ids(path: str | os.PathLike) -> list[str]:
    return pq.read_table(path, columns=["clip_id"]).column(0).to_pylist()


def read_clip(path: str | os.PathLike, clip_id: str) -> Clip:
    tbl = pq.read_table(path, filters=[("clip_id", "==", clip_id)])
    if tbl.num_rows == 0:
        raise KeyError(f"no clip {clip_id!r} in {path}")
    return row_to_clip(tbl.to_pylist()[0])
