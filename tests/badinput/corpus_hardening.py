"""Hardening cases of the bad-input corpus: paths from data, implausible values, runs that mix, endpoints that
fail, broken models and images, a full disk. Each is made here, in this repo's own words, and run the way a user
meets it (``main(argv)`` in-process; one case starts a second real process). Every case works against the code
before the hardening too (``PYTHONPATH=<old checkout>/src:. python -m tests.badinput.corpus``), so the corpus
counts of both can be compared; hangs there end at the case's time limit.

Groups: ``path-escape``, ``plausibility``, ``run-identity``, ``endpoint``, ``broken-input``, ``cli-args``.
"""

from __future__ import annotations

import dataclasses
import io
import json
import os
import shutil
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from tests.badinput.corpus import (_BASE, Case, Result, _cam, _clip, _ego, _kf, _model_copy, _model_dir, _rep,
                                   arg_case, base_clips, cli, clip_case, write_split_dir)

ENDPOINT_BOUND_S = 60.0
"""The documented bound (docs/robustness.md): a general-scene build against a failing endpoint ends within it."""
KEY = "sk-corpus-0123456789abcdef"
KEY_ENV = "ADMEMO_CORPUS_KEY"
TINY = ["--tiny", "hidden_size", "32", "num_layers", "1", "num_heads", "2", "intermediate_size", "64"]
SFT = ["train", "sft", "--preset", "tiny", "--batch-size", "4", "--max-clips", "2", "--warmup-steps", "1", *TINY]


# --- shared, made once per process -----------------------------------------------------------------

def _once(key: str, make):
    if key not in _BASE:
        _BASE[key] = make()
    return _BASE[key]


def _data(tmp: Path, bad: list | None = None, manifest: bool = False) -> Path:
    d = write_split_dir(tmp / "data", bad or [])
    if manifest:
        base_clips()
        shutil.copy(_BASE["dir"] / "manifest.json", d / "manifest.json")
    return d


def _shared_model() -> Path:
    """A tiny random-weight model (read-only: cases that damage a model copy it with ``_model_copy``)."""
    return _once("model", lambda: _model_dir(Path(tempfile.mkdtemp(prefix="badinput-model-"))))


def _finished_sft() -> tuple[Path, Path]:
    """(data, run dir) of a finished 1-step tiny SFT run with seed 0: the config ``SFT + --max-steps 1`` gives,
    trained with ``train_sft`` (the CLI's end-of-run decode check would add seconds and nothing to the cases)."""
    def make():
        from admemo.training.sft import SFTConfig, train_sft
        tmp = Path(tempfile.mkdtemp(prefix="badinput-sft-"))
        d = write_split_dir(tmp / "data", [])
        tiny = {k: int(v) for k, v in zip(TINY[1::2], TINY[2::2])}
        train_sft(SFTConfig.tiny_preset(data=d, out=tmp / "run", batch_size=4, max_clips=2, warmup_steps=1, tiny=tiny,
                                        max_steps=1))
        return d, tmp / "run"
    return _once("sft", make)


def _general_build() -> Path:
    """A finished uncurated general-scene dataset (2 clips)."""
    def make():
        out = Path(tempfile.mkdtemp(prefix="badinput-general-")) / "gen"
        r = cli(["data", "general", "--out", str(out), "--clips", "2", "--shard-size", "2", "--no-curate"])
        assert r.rc == 0, r.err[-2000:]
        return out
    return _once("general", make)


def _outside(tmp: Path, inside: Path, pattern: str) -> list[Path]:
    """Files matching ``pattern`` under ``tmp`` but not under ``inside``."""
    return [p for p in tmp.rglob(pattern) if inside.resolve() not in p.resolve().parents]


# --- path escapes ----------------------------------------------------------------------------------

def _closed_loop_escape(tmp: Path) -> Result:
    """A clip id ``../../escaped-cl``: eval-closed-loop must not write its episode outside --out."""
    d = _data(tmp, [_clip("../../escaped-cl")], manifest=True)
    out = tmp / "a" / "b" / "out"
    r = cli(["eval-closed-loop", "--driver", "expert", "--data", str(d), "--out", str(out), "--bootstrap", "0"])
    if _outside(tmp, out, "escaped-cl*"):
        r.ok = False
    return r


def _show_escape(tmp: Path) -> Result:
    """data show's default output name DATA/show_<clip id>.png with the id ``x/../../escaped-show``."""
    d = _data(tmp, [_clip("x/../../escaped-show")])
    (d / "show_x").mkdir()
    r = cli(["data", "show", str(d), "x/../../escaped-show", "--split", "test"])
    if _outside(tmp, d, "escaped-show*"):
        r.ok = False
    return r


def _waymo(tmp: Path, tokens: list[str]) -> Path:
    q = dict(type="video", question="What does the ego do?", category="planning", options=["stop", "go", "turn"],
             answer_index=0)
    p = tmp / "waymo.jsonl"
    p.write_text("".join(json.dumps(dict(q, token=t)) + "\n" for t in tokens))
    return p


def _frames(d: Path, value: int = 60) -> None:
    from PIL import Image
    d.mkdir(parents=True)
    for i in range(2):
        Image.fromarray(np.full((32, 32, 3), value + i, np.uint8)).save(d / f"{i:03d}.png")


def _memory_file(p: Path, entries: list[str]) -> None:
    rows = [{"admemo_memory": 1}] + [{"i": i, "t_s": 0.4 * i, "entry": e, "status": "ok"} for i, e in enumerate(entries)]
    p.write_text("".join(json.dumps(r) + "\n" for r in rows))


def _bench(tmp: Path, server, memory: Path | None = None, key: str = KEY) -> Result:
    os.environ[KEY_ENV] = key
    argv = ["memory", "bench", "--benchmark", "waymoqa", "--data", str(tmp / "waymo.jsonl"), "--out", str(tmp / "out"),
            "--base-url", server.url, "--model", "replay-vlm", "--api-key-env", KEY_ENV, "--concurrency", "1",
            "--frames-root", str(tmp / "frames")]
    r = cli(argv + (["--memory-dir", str(memory)] if memory is not None else []))
    scores = tmp / "out" / "scores.json"
    if scores.exists():
        r.out += "\nskip reasons: " + json.dumps(json.loads(scores.read_text()).get("skip_reasons"))
    return r


def _bench_frames_escape(tmp: Path) -> Result:
    """A WaymoQA token ``../outside``: its frames, outside --frames-root, must not be read and sent."""
    from tests.vlm.replay_server import ReplayServer
    _frames(tmp / "frames" / "good")
    _frames(tmp / "outside", value=200)
    _waymo(tmp, ["good", "../outside"])
    with ReplayServer() as srv:
        r = _bench(tmp, srv)
        if len(srv.requests) > 1:  # the good question only
            r.ok = False
    return r


def _bench_memory_escape(tmp: Path) -> Result:
    """Token ``../frames/tok``: its frames stay in --frames-root (FRAMES/../frames/tok), but its memory file
    MEM/../frames/tok.jsonl lies outside --memory-dir: those entries must not reach the endpoint."""
    from tests.vlm.replay_server import ReplayServer
    mem = tmp / "x" / "mem"
    _frames(tmp / "frames" / "good")
    _frames(tmp / "frames" / "tok")
    mem.mkdir(parents=True)
    _memory_file(mem / "good.jsonl", ["ego waits"])
    (tmp / "x" / "frames").mkdir()
    _memory_file(tmp / "x" / "frames" / "tok.jsonl", ["SECRET-ENTRY"])
    _waymo(tmp, ["good", "../frames/tok"])
    with ReplayServer() as srv:
        r = _bench(tmp, srv, memory=mem)
        if any("SECRET-ENTRY" in t for t in srv.texts()):
            r.ok = False
    return r


def _key_in_files(key: str, refused: bool = False):
    def run(tmp: Path) -> Result:
        """A server that echoes the key in its reply: the key must reach no file, whatever its length."""
        from tests.vlm.replay_server import ReplayServer, ok
        _frames(tmp / "frames" / "good")
        _waymo(tmp, ["good"])
        with ReplayServer(default=ok("Answer A. (your key is {KEY})"), echo_key=True) as srv:
            r = _bench(tmp, srv, key=key)
        out = tmp / "out"
        leaked = [p for p in out.rglob("*") if p.is_file() and key.encode() in p.read_bytes()] if out.exists() else []
        r.ok = False if leaked else (None if refused else r.rc == 0)
        if leaked:
            r.err += f"\nthe key is in {[str(p.relative_to(tmp)) for p in leaked]}"
        return r
    return run


PATH_CASES: list[Case] = [
    Case("path:closed_loop_episode_clip_id", "path-escape", _closed_loop_escape, "error", ("clip_id", "path separator")),
    Case("path:show_default_name_clip_id", "path-escape", _show_escape, "error", ("clip_id", "path separator")),
    Case("path:bench_waymoqa_token_frames", "path-escape", _bench_frames_escape, "skip", ("would leave",)),
    Case("path:bench_memory_file_outside", "path-escape", _bench_memory_escape, "skip", ("would leave",)),
    Case("path:api_key_6_chars_never_in_files", "path-escape", _key_in_files("sk-abc"), "recovered"),
    Case("path:api_key_2_chars_refused", "path-escape", _key_in_files("ab", refused=True), "error", ("characters",)),
]


# --- plausibility, history, strings, cross-file checks ---------------------------------------------

def _set(a, idx, v):
    a = np.array(a, float)
    a[idx] = v
    return a


def _sft_bad(mutate):
    """train sft on an sft.parquet that holds the bad clip: refused before training."""
    def run(tmp: Path) -> Result:
        from admemo.schema.io import ClipWriter
        d = write_split_dir(tmp / "data", [])
        base = base_clips()
        with ClipWriter(d / "sft.parquet", validate=False) as w:
            w.write(base[0])
            w.write(mutate(_rep(base[1], clip_id="sft-bad")))
        return cli([*SFT, "--data", str(d), "--out", str(tmp / "run"), "--max-steps", "1"])
    return run


def _symlink(kind: str):
    def run(tmp: Path) -> Result:
        d = _data(tmp)
        p = d / "test.parquet"
        p.unlink()
        if kind == "dangling":
            p.symlink_to(d / "nowhere.parquet")
        else:
            p.symlink_to(p)
        return cli(["data", "stats", str(d)])
    return run


def _leak(tmp: Path) -> Result:
    from admemo.schema.io import ClipWriter
    d = _data(tmp)
    base = base_clips()
    with ClipWriter(d / "test.parquet", validate=False) as w:
        w.write(base[4])
        w.write(base[0])  # also in sft.parquet
    return cli(["data", "stats", str(d)])


def _newer_format(tmp: Path) -> Result:
    import pyarrow.parquet as pq
    d = _data(tmp)
    t = pq.read_table(d / "test.parquet")
    pq.write_table(t.replace_schema_metadata({**(t.schema.metadata or {}), b"admemo_format_version": b"99"}),
                   d / "test.parquet")
    return cli(["data", "stats", str(d)])


def _float_column_string(tmp: Path) -> Result:
    import pyarrow as pa
    import pyarrow.parquet as pq

    from admemo.schema.io import SCHEMA, clip_to_row
    d = _data(tmp)
    row = clip_to_row(_clip("test-bad"))
    row["ego_speed_mps"] = ["fast"] * len(row["ego_speed_mps"])
    schema = SCHEMA.set(SCHEMA.get_field_index("ego_speed_mps"), pa.field("ego_speed_mps", pa.list_(pa.string())))
    pq.write_table(pa.Table.from_pylist([row], schema=schema), d / "test.parquet")
    return cli(["data", "stats", str(d)])


def _no_mcq(tmp: Path) -> Result:
    """A valid clip without a question: data stats must count it, not crash."""
    d = _data(tmp, [_rep(_clip("test-noq"), mcq=None, vqa_index=None)])
    r = cli(["data", "stats", str(d)])
    r.ok = r.rc == 0 and '"no question": 1' in r.out
    return r


PLAUSIBILITY_CASES: list[Case] = [
    *clip_case("ego_position_1e30", lambda c: _ego(c, xyz_m=_set(c.ego.xyz_m, (40, 0), 1e30)),
               ("ego.xyz_m[40]", "MAX_ABS_POSITION_M")),
    *clip_case("ego_speed_1e30", lambda c: _ego(c, speed_mps=_set(c.ego.speed_mps, 40, 1e30)),
               ("ego.speed_mps[40]", "MAX_SPEED_MPS")),
    *clip_case("future_waypoint_1e30", lambda c: _kf(c, 1, future_xy_m=_set(c.keyframes[1].future_xy_m, (20, 0), 1e30)),
               ("keyframes[1].future_xy_m[20]", "MAX_SPEED_MPS")),
    *clip_case("keyframe_without_history", lambda c: _rep(c, keyframes=(_rep(c.keyframes[0], index=3),) + c.keyframes[1:]),
               ("keyframes[0].index", "1.6 s history")),
    *clip_case("memory_100k_chars", lambda c: _kf(c, 0, memory="x" * 100_000), ("keyframes[0].memory", "characters")),
    *clip_case("clip_id_5000_chars", lambda c: _rep(c, clip_id="i" * 5000), ("clip_id", "characters"), cmd="stats"),
]
# clip_case names its clip 'test-bad' in the needle; the 5000-character id is shown shortened, so fix that needle
PLAUSIBILITY_CASES = [dataclasses.replace(c, needle=tuple(n for n in c.needle if n != "clip 'test-bad'"))
                      if c.name.startswith("clip:clip_id_5000") else c for c in PLAUSIBILITY_CASES]
PLAUSIBILITY_CASES += [
    Case("clip:sft_trains_on_speed_1e30", "plausibility",
         _sft_bad(lambda c: _ego(c, speed_mps=_set(c.ego.speed_mps, 40, 1e30))), "error",
         ("sft.parquet", "MAX_SPEED_MPS")),
    Case("clip:sft_memory_100k_chars", "plausibility", _sft_bad(lambda c: _kf(c, 0, memory="m" * 100_000)), "error",
         ("sft.parquet", "characters")),
    Case("file:same_clip_in_sft_and_test", "plausibility", _leak, "error", ("in both", "sft.parquet", "test.parquet")),
    Case("file:format_version_99", "plausibility", _newer_format, "error", ("test.parquet", "format version 99")),
    Case("file:split_dangling_symlink", "plausibility", _symlink("dangling"), "error", ("test.parquet", "broken")),
    Case("file:split_symlink_loop", "plausibility", _symlink("loop"), "error", ("test.parquet", "loops")),
    Case("file:string_in_float_column", "plausibility", _float_column_string, "error", ("ego.speed_mps", "non-numeric")),
    Case("clip:mcq_null_in_stats", "plausibility", _no_mcq, "recovered"),
]


# --- run identity ----------------------------------------------------------------------------------

def _copy_run(tmp: Path) -> tuple[Path, Path]:
    d, run = _finished_sft()
    return d, Path(shutil.copytree(run, tmp / "run"))


def _resume_other(*flags: str):
    def run(tmp: Path) -> Result:
        d, out = _copy_run(tmp)
        return cli([*SFT, "--data", str(d), "--out", str(out), "--max-steps", "1", "--resume", *flags])
    return run


def _fresh_then_resume(tmp: Path) -> Result:
    """A seed-1 run in a finished seed-0 run's dir, killed before its first checkpoint, then --resume --seed 1."""
    from tests.badinput.corpus import Killed
    import admemo.training.sft as sft
    d, out = _copy_run(tmp)
    real = sft.save_checkpoint

    def killed(*a, **k):
        raise Killed()
    sft.save_checkpoint = killed
    try:
        r = cli([*SFT, "--data", str(d), "--out", str(out), "--max-steps", "1", "--seed", "1"])
    finally:
        sft.save_checkpoint = real
    if r.rc == 2:  # refused before it touched the dir
        return r
    return cli([*SFT, "--data", str(d), "--out", str(out), "--max-steps", "1", "--seed", "1", "--resume"])


def _two_writers(tmp: Path) -> Result:
    """A second `train sft` into the out dir of one that is running (a real second process)."""
    d, _ = _finished_sft()
    out = tmp / "run"
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(p for p in sys.path if p), "OMP_NUM_THREADS": "1"}
    p = subprocess.Popen([sys.executable, "-m", "admemo.cli.main", *SFT, "--data", str(d), "--out", str(out),
                          "--max-steps", "100000", "--save-every", "100000"], env=env,
                         stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        t_end = time.time() + 100
        while not ((out / "run.json").exists() or (out / "metrics.csv").exists()) and p.poll() is None \
                and time.time() < t_end:
            time.sleep(0.05)
        return cli([*SFT, "--data", str(d), "--out", str(out), "--max-steps", "1"])
    finally:
        p.kill()
        p.wait()


def _rebuild_other_seed(tmp: Path) -> Result:
    base_clips()
    out = Path(shutil.copytree(_BASE["dir"], tmp / "aw"))  # a finished seed-5 build
    return cli(["data", "allway", "--out", str(out), "--clips", "5", "--seed", "6", "--shard-size", "5"])


def _allway_into_general(tmp: Path) -> Result:
    out = Path(shutil.copytree(_general_build(), tmp / "gen"))
    return cli(["data", "allway", "--out", str(out), "--clips", "2", "--seed", "0", "--shard-size", "2"])


def _nan_loss(tmp: Path) -> Result:
    """A learning rate that makes the loss diverge: a named error, the last good checkpoint kept."""
    d, _ = _finished_sft()
    out = tmp / "run"
    r = cli([*SFT, "--data", str(d), "--out", str(out), "--max-steps", "4", "--save-every", "1", "--lr", "1e30",
             "--lr-vision", "1e30", "--warmup-steps", "0"])
    from safetensors.torch import load_file
    ck = out / "checkpoint" / "model.safetensors"
    finite = ck.exists() and all(bool(np.isfinite(v.float().numpy()).all()) for v in load_file(str(ck)).values())
    model = out / "model" / "model.safetensors"
    if not finite or model.exists():  # a NaN checkpoint, or a "final" model out of a diverged run
        r.ok = False
    return r


IDENTITY_CASES: list[Case] = [
    Case("run:resume_with_another_seed", "run-identity", _resume_other("--seed", "1"), "error", ("seed=0", "seed=1")),
    Case("run:resume_with_another_lr", "run-identity", _resume_other("--lr", "0.003"), "error", ("lr=",)),
    Case("run:seed1_killed_then_resumed_in_seed0_dir", "run-identity", _fresh_then_resume, "error", ("seed=0",)),
    Case("run:two_writers_one_out_dir", "run-identity", _two_writers, "error", ("is being written by",)),
    Case("run:allway_seed6_into_seed5_build", "run-identity", _rebuild_other_seed, "error", ("seed=5", "seed=6")),
    Case("run:allway_into_general_dataset", "run-identity", _allway_into_general, "error", ("data general",)),
    Case("run:loss_turns_nan", "run-identity", _nan_loss, "error", ("not finite", "checkpoint")),
]


# --- bounded endpoints -----------------------------------------------------------------------------

SMALL_BOUNDS = dict(timeout_s=0.5, max_retries=1, backoff_s=0.01, max_backoff_s=0.05, max_retry_after_s=1.0,
                    max_consecutive_failures=3)
"""The endpoint cases' client settings (the defaults' bounds are measured in docs/robustness.md)."""


def _closed_port_url() -> str:
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return f"http://127.0.0.1:{port}/v1"


def _general_openai(reply=None, models=("replay-vlm",), down: bool = False, endpoint: bool = True,
                    bounds: dict | None = None):
    def run(tmp: Path) -> Result:
        from admemo.curation.graph.annotators import make_annotator
        from admemo.data import general
        from admemo.blocks import leaf_names
        from admemo.vlm.client import VLMConfig
        from tests.vlm.replay_server import ReplayServer
        os.environ[KEY_ENV] = os.environ["OPENAI_API_KEY"] = KEY
        out = tmp / "gen"
        srv = None if down or not endpoint else ReplayServer(default=reply, models=list(models) if models else None)
        url = _closed_port_url() if down else (srv.url if srv else None)
        try:
            argv = ["data", "general", "--out", str(out), "--clips", "2", "--shard-size", "2", "--annotator", "openai"]
            if endpoint:
                known = set(leaf_names(VLMConfig))  # its own fields and its endpoint block's
                kw = {k: v for k, v in (SMALL_BOUNDS if bounds is None else bounds).items() if k in known}
                general._ANNOTATOR.clear()
                general._ANNOTATOR[("openai", url, "replay-vlm")] = make_annotator(
                    "openai", endpoint=url, model="replay-vlm", api_key_env=KEY_ENV, cache_dir=out / "vlm_cache", **kw)
                argv += ["--endpoint", url, "--model", "replay-vlm"]
            r = cli(argv)
        finally:
            general._ANNOTATOR.clear()
            if srv is not None:
                srv.close()
        broken = []
        for p in (out / "vlm_cache").glob("*") if (out / "vlm_cache").exists() else []:
            try:
                json.loads(p.read_text())["reply"]
            except (ValueError, KeyError, TypeError):
                broken.append(p.name)
        if broken:
            r.ok = False
            r.err += f"\nbroken cache files: {broken[:3]}"
        return r
    return run


def _replies():
    from tests.vlm.replay_server import Reply, malformed, ok, rate_limited, server_error
    return {"500": server_error(500), "429": rate_limited(100000), "not_json_body": malformed("<html>busy</html>"),
            "content_not_json": ok("I think the scene shows two cars."),
            "wrong_schema": ok({"objects": [{"name": "car"}]}), "slow": Reply({"x": 1}, delay_s=1.0)}


def _endpoint_case(name: str, needle: tuple[str, ...], **kw) -> Case:
    def run(tmp: Path) -> Result:
        reply = _replies()[name] if name in _replies() else None
        return _general_openai(reply, **kw)(tmp)
    return Case(f"endpoint:general_{name}", "endpoint", run, "error", needle, bound_s=ENDPOINT_BOUND_S)


ENDPOINT_CASES: list[Case] = [
    _endpoint_case("no_endpoint", ("--endpoint",), endpoint=False),
    _endpoint_case("unreachable", ("cannot connect",), down=True),
    _endpoint_case("model_not_served", ("does not serve model",), models=("another-model",)),
    _endpoint_case("500", ("calls in a row failed", "HTTP 500")),
    _endpoint_case("429", ("calls in a row failed", "100000")),
    _endpoint_case("not_json_body", ("calls in a row failed", "malformed")),
    _endpoint_case("content_not_json", ("calls in a row failed", "not JSON")),
    _endpoint_case("wrong_schema", ("calls in a row failed", "no valid output")),
    _endpoint_case("slow", ("calls in a row failed", "timeout")),
]


# --- broken models, images, a full disk ------------------------------------------------------------

def _corrupt_png(img: bytes) -> bytes:
    """The PNG's signature and IHDR (so its header says the right size) over bytes that do not decode."""
    return img[:33] + b"\x00\x00\x00\x10IDAT" + os.urandom(16) + b"\x00\x00\x00\x00" + b"\x00" * 40


def _corrupt_frames(c):
    cam = c.cameras[0]
    return _cam(c, images=tuple(_corrupt_png(b) for b in cam.images))


def _damaged_model(damage, argv_of):
    def run(tmp: Path) -> Result:
        m = _model_copy(tmp)
        damage(m)
        d = _data(tmp)
        return cli([a.format(model=m, data=d, tmp=tmp) for a in argv_of])
    return run


EVAL = ["eval", "--model", "{model}", "--data", "{data}", "--out", "{tmp}/ev", "--max-clips", "1", "--bootstrap", "0",
        "--rollouts", "1", "--max-new-tokens", "4"]


def _truncate(p: Path) -> None:
    p.write_bytes(p.read_bytes()[: p.stat().st_size // 2])


def _image_dir_case(size: tuple[int, int] | None, bomb: bool = False):
    def run(tmp: Path) -> Result:
        from PIL import Image
        frames = tmp / "frames"
        frames.mkdir()
        for i in range(2):
            if bomb:  # a PNG whose header says 30000 x 30000 px (900 MP) over a few bytes
                buf = io.BytesIO()
                Image.fromarray(np.zeros((32, 32, 3), np.uint8)).save(buf, format="PNG")
                png = bytearray(buf.getvalue())
                png[16:24] = (30000).to_bytes(4, "big") * 2
                import zlib
                png[29:33] = zlib.crc32(bytes(png[12:29])).to_bytes(4, "big")
                (frames / f"{i:03d}.png").write_bytes(bytes(png))
            else:
                Image.fromarray(np.zeros((size[1], size[0], 3), np.uint8)).save(frames / f"{i:03d}.png")
        return cli(["memory", "write", "--model", str(_shared_model()), "--input", str(frames), "--out",
                    str(tmp / "mem.jsonl"), "--max-new-tokens", "4", "--no-progress"])
    return run


def _memory_write_corrupt_clip(tmp: Path) -> Result:
    d = _data(tmp, [_corrupt_frames(_clip("test-bad"))])
    return cli(["memory", "write", "--model", str(_shared_model()), "--input", f"{d / 'test.parquet'}:test-bad", "--out",
                str(tmp / "mem.jsonl"), "--max-new-tokens", "4", "--no-progress"])


def _disk_full_stats(tmp: Path) -> Result:
    """Every output file of data stats fails with ENOSPC on its first write: named, nothing partial left."""
    import builtins
    d = _data(tmp)
    real_open, real_io_open = builtins.open, io.open

    class Full(io.RawIOBase):
        def __init__(self, f):
            self.f = f

        def writable(self):
            return True

        def write(self, b):
            raise OSError(28, "No space left on device")

        def close(self):
            self.f.close()
            super().close()

    def full_open(file, mode="r", *a, **k):
        f = real_open(file, mode, *a, **k)
        name = str(file)
        if any(m in mode for m in "wax") and name.startswith(str(d)) and name.endswith((".json", ".png")):
            return io.TextIOWrapper(io.BufferedWriter(Full(f))) if "b" not in mode else io.BufferedWriter(Full(f))
        return f
    builtins.open = io.open = full_open
    try:
        r = cli(["data", "stats", str(d)])
    finally:
        builtins.open, io.open = real_open, real_io_open
    left = [p.name for p in d.iterdir() if p.suffix in (".json", ".png") or ".tmp" in p.name]
    if left:
        r.ok = False
        r.err += f"\nleft behind: {left}"
    return r


BROKEN_CASES: list[Case] = [
    Case("model:truncated_safetensors_eval", "broken-input",
         _damaged_model(lambda m: _truncate(m / "model.safetensors"), EVAL), "error", ("model.safetensors", "readable")),
    Case("model:zero_byte_safetensors_eval", "broken-input",
         _damaged_model(lambda m: (m / "model.safetensors").write_bytes(b""), EVAL), "error", ("model.safetensors",)),
    Case("model:garbage_config_json_init", "broken-input",
         _damaged_model(lambda m: (m / "config.json").write_text("{garbage"),
                        [*SFT, "--data", "{data}", "--out", "{tmp}/run", "--init", "{model}", "--max-steps", "1"]),
         "error", ("config.json", "JSON")),
    Case("model:garbage_tokenizer_eval", "broken-input",
         _damaged_model(lambda m: (m / "tokenizer.json").write_text("not a tokenizer"), EVAL), "error",
         ("tokenizer.json",)),
    *clip_case("png_corrupt_data_show", _corrupt_frames, ("images[", "decodable"), cmd="show"),
    Case("clip:png_corrupt_data_train_sft", "broken-input", _sft_bad(_corrupt_frames), "error",
         ("clip 'sft-bad'", "images[", "decodable")),
    Case("clip:png_corrupt_data_memory_write", "broken-input", _memory_write_corrupt_clip, "error",
         ("clip 'test-bad'", "images[", "decodable")),
    Case("image:memory_write_1x1", "broken-input", _image_dir_case((1, 1)), "error", ("1x1 px", "smaller")),
    Case("image:memory_write_decompression_bomb", "broken-input", _image_dir_case(None, bomb=True), "error",
         ("30000x30000 px",)),
    *clip_case("clip_without_camera_show", lambda c: _rep(c, cameras=(), meta={**c.meta, "frames_per_camera": {}}),
               ("no camera",), cmd="show"),
    Case("fault:disk_full_data_stats", "broken-input", _disk_full_stats, "error", ("stats", "out of disk space")),
]


# --- arguments that make a run meaningless (checked before any work, naming the flag) ---------------

SFT_ARGS = ["train", "sft", "--preset", "tiny", "--data", "{data}", "--out", "{tmp}/sft"]
RL_ARGS = ["train", "rl", "--data", "{data}", "--init", "{model}", "--out", "{tmp}/rl", "--preset", "tiny", "--steps", "1",
           "--clips-per-step", "1", "--max-new-tokens", "4", "--accum-rows", "64", "--micro-batch", "64"]
ARG_CASES: list[Case] = [
    arg_case("sft_window_0", SFT_ARGS + ["--window", "0"], ("--window", ">= 1")),
    arg_case("sft_epochs_inf", SFT_ARGS + ["--epochs", "inf"], ("--epochs", "finite")),
    arg_case("sft_lr_inf", SFT_ARGS + ["--lr", "inf"], ("--lr", "finite")),
    arg_case("sft_out_is_a_file", ["train", "sft", "--preset", "tiny", "--data", "{data}", "--out", "{data}/sft.parquet"],
             ("--out", "existing file")),
    arg_case("rl_k_1", RL_ARGS + ["--k", "1"], ("--k", ">= 2"), model=True),
    arg_case("rl_eps_low_2", RL_ARGS + ["--eps-low", "2"], ("--eps-low", "(0, 1)"), model=True),
    arg_case("allway_seed_2_pow_70", ["data", "allway", "--out", "{tmp}/aw", "--clips", "2", "--seed", str(2 ** 70)],
             ("--seed",)),
    arg_case("allway_n_asked_probs_0", ["data", "allway", "--out", "{tmp}/aw", "--clips", "2", "--world.n-asked-probs",
                                        "0", "0", "0"], ("--world.n-asked-probs",)),
    arg_case("allway_cruise_mps_12_7", ["data", "allway", "--out", "{tmp}/aw", "--clips", "2", "--world.cruise-mps",
                                        "12", "7"], ("--world.cruise-mps",)),
    arg_case("general_keyframes_5_2", ["data", "general", "--out", "{tmp}/gw", "--clips", "2", "--world.keyframes",
                                       "5", "2"], ("--world.keyframes",)),
    arg_case("eval_reference_kind_cot_without_reference", ["eval", "--model", "{model}", "--data", "{data}", "--out",
                                                           "{tmp}/ev", "--memory-mode", "ours", "--reference-kind", "cot",
                                                           "--max-clips", "1", "--bootstrap", "0", "--rollouts", "1",
                                                           "--horizon", "4", "--max-new-tokens", "4"],
             ("--reference-kind",), "accepted-without-effect", model=True),
    arg_case("memory_write_top_p_0", ["memory", "write", "--model", "{model}", "--input", "{data}/test.parquet",
                                      "--out", "{tmp}/m.jsonl", "--top-p", "0", "--no-progress"], ("--top-p",),
             model=True),
]
ARG_CASES = [dataclasses.replace(c, group="cli-args") for c in ARG_CASES]

HARDENING_CASES: list[Case] = PATH_CASES + PLAUSIBILITY_CASES + IDENTITY_CASES + ENDPOINT_CASES + BROKEN_CASES + ARG_CASES
