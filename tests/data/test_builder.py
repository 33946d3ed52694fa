import hashlib
import json

from admemo.cli.main import main
from admemo.schema import clip_ids, read_clips


def _digest(d):
    return {s: hashlib.sha256((d / f"{s}.parquet").read_bytes()).hexdigest() for s in ("sft", "rl", "test")}


def test_build_resume_determinism_stats_show(tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    args = ["--clips", "10", "--seed", "3", "--shard-size", "4"]
    assert main(["data", "allway", "--out", str(a), *args, "--workers", "2"]) == 0
    man = json.loads((a / "manifest.json").read_text())
    assert man["splits"] == {"sft": 6, "rl": 2, "test": 2}
    ids = [set(clip_ids(a / f"{s}.parquet")) for s in ("sft", "rl", "test")]
    assert not (ids[0] & ids[1] or ids[0] & ids[2] or ids[1] & ids[2])
    assert main(["data", "allway", "--out", str(b), *args]) == 0  # one worker, same seed: same bytes
    assert _digest(a) == _digest(b)
    # resume: drop the splits and one shard; the rebuild reuses the rest and gives the same bytes
    for s in ("sft", "rl", "test"):
        (b / f"{s}.parquet").unlink()
    shard = sorted((b / "shards").glob("*.parquet"))[-1]
    shard.unlink()
    assert main(["data", "allway", "--out", str(b), *args]) == 0
    assert _digest(a) == _digest(b)
    clip = next(read_clips(a / "test.parquet"))
    assert clip.cameras[0].intrinsics.width == 128 and clip.mcq is not None
    cam = clip.cameras[0]
    assert cam.index_at(clip.ego.t_s[clip.keyframes[0].index] - 0.3) == 0  # 4 frames per keyframe exist
    assert main(["data", "stats", str(a)]) == 0
    assert (a / "stats_keyframes_cowait.png").stat().st_size > 1000
    assert main(["data", "show", str(a), clip.clip_id]) == 0
    assert (a / f"show_{clip.clip_id}.png").stat().st_size > 1000
