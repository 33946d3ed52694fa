"""The dataset card: ``datasets.load_dataset(data_dir)`` gives the three splits; images cast to datasets.Image."""

from __future__ import annotations

import json

import numpy as np
import pytest

from admemo.data.card import card_text, write_card
from admemo.schema import read_clips

datasets = pytest.importorskip("datasets")


@pytest.fixture(scope="module")
def ds(tiny_data, tmp_path_factory):
    return datasets.load_dataset(str(tiny_data), cache_dir=str(tmp_path_factory.mktemp("hf_cache")))


def test_load_dataset_gives_four_named_splits(tiny_data, ds):
    manifest = json.loads((tiny_data / "manifest.json").read_text())
    assert set(ds) == {"sft", "rl", "val", "test"}
    assert {k: v.num_rows for k, v in ds.items()} == manifest["splits"] == {"sft": 6, "rl": 2, "val": 2, "test": 2}
    for split in ds:  # same clips, same order as admemo's reader (no shard double-counted)
        assert ds[split]["clip_id"] == [c.clip_id for c in read_clips(tiny_data / f"{split}.parquet")]


def test_flat_arrays_reshape_as_documented(tiny_data, ds):
    row, clip = ds["test"][0], next(iter(read_clips(tiny_data / "test.parquet")))
    t, a = len(row["ego_t_s"]), len(row["agent_ids"])
    np.testing.assert_array_equal(np.reshape(row["ego_xyz_m"], (t, 3)), clip.ego.xyz_m)
    np.testing.assert_array_equal(np.reshape(row["agent_xyz_m"], (a, t, 3)), clip.agents.xyz_m)
    np.testing.assert_array_equal(np.reshape(row["keyframes"][0]["future_xy_m"], (-1, 2)), clip.keyframes[0].future_xy_m)


def test_images_cast_to_datasets_image(tiny_data, ds):
    from admemo.data.card import camera_frames, with_images
    from admemo.schema.images import decode_image

    clip = next(iter(read_clips(tiny_data / "test.parquet")))
    cast = with_images(ds)
    assert isinstance(cast["test"].features["cameras"].feature["images"].feature, datasets.Image)
    img = cast["test"][0]["cameras"][0]["images"][3]
    cam = clip.cameras[0]
    assert img.size == (cam.intrinsics.width, cam.intrinsics.height)
    np.testing.assert_array_equal(np.asarray(img.convert("RGB")), decode_image(cam.images[3]))

    frames = camera_frames(ds["test"])  # from the raw (binary) columns ...
    frames_cast = camera_frames(cast["test"])  # ... and from the cast ones: the same rows
    n = sum(len(cam.images) for c in read_clips(tiny_data / "test.parquet") for cam in c.cameras)
    assert frames.num_rows == frames_cast.num_rows == n
    assert isinstance(frames.features["image"], datasets.Image)
    assert frames[3]["clip_id"] == clip.clip_id and frames[3]["t_s"] == pytest.approx(cam.t_s[3])
    np.testing.assert_array_equal(np.asarray(frames_cast[3]["image"].convert("RGB")), decode_image(cam.images[3]))


def test_card_refuses_incomplete_inputs(tmp_path):
    with pytest.raises(ValueError, match="rl"):
        card_text({"splits": {"sft": 1, "test": 1}})
    (tmp_path / "sft.parquet").write_bytes(b"")
    with pytest.raises(FileNotFoundError, match="rl.parquet"):
        write_card(tmp_path, {"splits": {"sft": 1, "rl": 1, "val": 1, "test": 1}})
    assert not (tmp_path / "README.md").exists()


@pytest.mark.parametrize("lib", ["pandas", "duckdb"])
def test_format_doc_snippets_run(tiny_data, tmp_path, monkeypatch, lib):
    """The pandas / duckdb examples of docs/format.md run as written on a built data dir."""
    import re
    from pathlib import Path

    pytest.importorskip(lib)
    doc = (Path(__file__).parents[2] / "docs" / "format.md").read_text()
    blocks = [b for b in re.findall(r"```python\n(.*?)```", doc, re.S) if re.match(rf"import .*\b{lib}\b", b)]
    assert len(blocks) == 1, f"one {lib} example expected in docs/format.md"
    (tmp_path / "data").mkdir()
    (tmp_path / "data" / "allway").symlink_to(tiny_data)
    monkeypatch.chdir(tmp_path)
    exec(compile(blocks[0], f"docs/format.md[{lib}]", "exec"), {})
