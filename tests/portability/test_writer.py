"""`admemo memory write`: the same entries from a clip file, an image folder and an mp4; resume loses nothing."""

import json

import numpy as np
import pytest
from PIL import Image

from admemo.blocks import build
from admemo.errors import AdmemoError
from admemo.portability.frames import open_source, sample_times
from admemo.portability.writer import MemoryWriteCmd, MemoryWriter, read_memory_file, write_memory_file
from admemo.schema import write_clips
from tests.conftest import make_clip


def test_sample_times_latest_at_or_before():
    t = np.array([0.0, 0.1, 0.25, 0.5, 0.9])
    times, idx = sample_times(t, 2.5)  # 0, 0.4, 0.8
    np.testing.assert_allclose(times, [0.0, 0.4, 0.8])
    assert idx.tolist() == [0, 2, 3]  # 0.4 -> 0.25 (never the later 0.5); 0.8 -> 0.5
    with pytest.raises(AdmemoError, match="rate_hz"):
        sample_times(t, 0)


def _frames_clip(n=20):
    """A clip whose 8x16 frames differ (a moving bright column), so a model can tell them apart."""
    import io
    from dataclasses import replace
    c = make_clip()
    cam = c.cameras[0]
    imgs = []
    for i in range(n):
        a = np.zeros((16, 32, 3), np.uint8)
        a[:, i % 32] = (255, 40 * (i % 6), 10 * i)
        buf = io.BytesIO()
        Image.fromarray(a).save(buf, format="PNG")
        imgs.append(buf.getvalue())
    intr = replace(cam.intrinsics, width=32, height=16)
    return replace(c, cameras=(replace(cam, t_s=cam.t_s[:n], images=tuple(imgs), intrinsics=intr),), keyframes=(), mcq=None,
                   vqa_index=None)


def _mp4(path, frames, fps=10):
    import av
    with av.open(str(path), "w") as box:
        s = box.add_stream("libx264rgb", rate=fps, options={"crf": "0", "preset": "ultrafast"})
        s.width, s.height, s.pix_fmt = frames[0].shape[1], frames[0].shape[0], "rgb24"
        for f in frames:
            for p in s.encode(av.VideoFrame.from_ndarray(f, format="rgb24")):
                box.mux(p)
        for p in s.encode():
            box.mux(p)


@pytest.fixture
def inputs(tmp_path):
    from admemo.schema.images import decode_image
    clip = _frames_clip()
    write_clips(tmp_path / "c.parquet", [clip])
    frames = [decode_image(b) for b in clip.cameras[0].images]
    (tmp_path / "imgs").mkdir()
    for i, f in enumerate(frames):
        Image.fromarray(f).save(tmp_path / "imgs" / f"{i:04d}.png")
    pytest.importorskip("av")
    _mp4(tmp_path / "v.mp4", frames)
    return tmp_path, clip


def test_same_entries_from_clip_images_and_mp4(inputs, tiny_model_factory):
    tmp, clip = inputs
    srcs = [open_source(str(tmp / "c.parquet") + ":" + clip.clip_id), open_source(str(tmp / "imgs")), open_source(str(tmp / "v.mp4"))]
    for s in srcs[1:]:
        np.testing.assert_allclose(s.t_s, srcs[0].t_s, atol=1e-6)
        for i in range(len(s.t_s)):
            np.testing.assert_array_equal(s.load(i), srcs[0].load(i))  # lossless rgb mp4: identical pixels
    m = tiny_model_factory()
    seen = []  # what the model was given and the log-probs it returned, per source
    gen = m.generate

    def recording(prompts, *a, **kw):
        out = gen(prompts, *a, **kw)
        seen[-1].append((prompts[0].text, prompts[0].images.copy(), out[0].logps))
        return out
    m.generate = recording
    rows = []
    for k, s in enumerate(srcs):
        seen.append([])
        rows.append(write_memory_file(MemoryWriter(m, temperature=0.0, max_new_tokens=6), s, tmp / f"m{k}.jsonl", progress=False))
    assert len(rows[0]) == 5  # 2 s at 10 Hz, sampled at 2.5 Hz: t = 0, 0.4, ..., 1.6
    assert [r["t_s"] for r in rows[0]] == [0.0, 0.4, 0.8, 1.2, 1.6]
    strip = [[(r["t_s"], r["entry"], r["status"], r["raw"]) for r in rr] for rr in rows]
    assert strip[0] == strip[1] == strip[2]
    for k in (1, 2):
        for (t0, im0, lp0), (t1, im1, lp1) in zip(seen[0], seen[k]):
            assert t0 == t1
            np.testing.assert_array_equal(im0, im1)
            assert lp0 == lp1  # the same frames give the same model outputs, bit for bit
    np.testing.assert_array_equal(seen[0][1][1][0], srcs[0].load(4)[0])  # t = 0.4 s is frame 4
    assert len({round(lp[0], 6) for _, _, lp in seen[0]}) > 1  # the model does see the frames (outputs differ)


def test_resume_after_kill_loses_nothing(inputs, tiny_model_factory):
    tmp, clip = inputs
    src = open_source(str(tmp / "imgs"), fps=10)
    m = tiny_model_factory(seed=3)
    full = write_memory_file(MemoryWriter(m, temperature=1.0, seed=7, max_new_tokens=6), src, tmp / "full.jsonl",
                             rate_hz=5.0, progress=False)
    out = tmp / "part.jsonl"
    write_memory_file(MemoryWriter(m, temperature=1.0, seed=7, max_new_tokens=6), src, out, rate_hz=5.0, progress=False,
                      stop_after=4)
    with open(out, "a") as f:
        f.write('{"i": 4, "t_s": 0.8, "ent')  # killed in the middle of a row
    with pytest.raises(AdmemoError, match="--resume"):
        write_memory_file(MemoryWriter(m), src, out, rate_hz=5.0, progress=False)
    with pytest.raises(AdmemoError, match="different run.*rate_hz"):
        write_memory_file(MemoryWriter(m, temperature=1.0, seed=7, max_new_tokens=6), src, out, rate_hz=2.5, resume=True,
                          progress=False)
    w = MemoryWriter(m, temperature=1.0, seed=7, max_new_tokens=6)
    rows = write_memory_file(w, src, out, rate_hz=5.0, resume=True, progress=False)
    assert rows == full
    header, back = read_memory_file(out)
    assert back == full and header["rate_hz"] == 5.0
    assert out.read_text().count("\n") == len(full) + 1  # the torn line is gone, nothing duplicated
    assert [e for _, e in w.entries] == [r["entry"] for r in full]


def test_memory_file_errors(tmp_path):
    p = tmp_path / "m.jsonl"
    p.write_text('{"admemo_memory": 1}\n{"i": 0, "t_s": 0.0, "entry": null, "status": "ok"}\nnot json\n')
    with pytest.raises(AdmemoError, match="line 3 is not JSON"):
        read_memory_file(p)
    p.write_text('{"admemo_memory": 1}\n{"i": 1, "t_s": 0.0, "entry": null, "status": "ok"}\n')
    with pytest.raises(AdmemoError, match="line 2: expected row i=0"):
        read_memory_file(p)
    with pytest.raises(AdmemoError, match="not a clip file"):
        open_source(str(tmp_path / "x.txt"))
    (tmp_path / "bad.mp4").write_bytes(b"garbage" * 10)
    pytest.importorskip("av")
    with pytest.raises(AdmemoError, match="bad.mp4: not a readable video"):
        open_source(str(tmp_path / "bad.mp4"))
    (tmp_path / "empty").mkdir()
    with pytest.raises(AdmemoError, match="no images"):
        open_source(str(tmp_path / "empty"))
    with pytest.raises(AdmemoError, match="no such clip file"):
        open_source(str(tmp_path / "none.parquet") + ":c1")


def test_cli_command(inputs, tiny_model_factory, capsys):
    tmp, clip = inputs
    m = tiny_model_factory()
    m.save_pretrained(tmp / "model")
    build(MemoryWriteCmd, model=tmp / "model", input=str(tmp / "imgs"), out=tmp / "cli.jsonl", temperature=0.0,
          max_new_tokens=4, progress=False).run()
    header, rows = read_memory_file(tmp / "cli.jsonl")
    assert len(rows) == 5 and header["input"]["kind"] == "images" and header["model"] == str(tmp / "model")
    assert "5 entries" in capsys.readouterr().out
    assert json.loads((tmp / "cli.jsonl").read_text().splitlines()[1])["i"] == 0
    from admemo.cli import main as cli
    argv = ["memory", "write", "--model", str(tmp / "model"), "--input", str(tmp / "v.mp4"), "--out", str(tmp / "cli.jsonl"),
            "--temperature", "0", "--max-new-tokens", "4", "--no-progress"]
    assert cli.main(argv) == 2  # exists, no --resume: a one-line error
    assert "--resume" in capsys.readouterr().err
    assert cli.main(argv[:7] + [str(tmp / "cli2.jsonl")] + argv[8:]) == 0
    assert len(read_memory_file(tmp / "cli2.jsonl")[1]) == 5


def test_clip_with_all_cameras_is_sampled_at_its_keyframes(tiny_data):
    from admemo.schema import read_clips
    clip = next(read_clips(tiny_data / "test.parquet"))
    names = [c.name for c in clip.cameras]
    src = open_source(str(tiny_data / "test.parquet") + ":" + clip.clip_id, cameras=names)
    got = list(src.resample(2.5))
    kf_t = [round(float(clip.ego.t_s[k.index]), 6) for k in clip.keyframes]
    assert [t for t, _ in got][:len(kf_t)] == kf_t  # the 2.5 Hz grid starts at the first keyframe: every keyframe is a sample
    assert got[0][1].shape[0] == len(names) >= 3  # one frame per camera


@pytest.mark.slow
def test_resume_after_a_real_kill_9(tmp_path, tiny_model_factory):
    """`admemo memory write` in a subprocess, SIGKILLed mid-run; --resume then gives the uninterrupted file."""
    import os
    import signal
    import subprocess
    import sys
    import time
    (tmp_path / "imgs").mkdir()
    for i in range(60):
        a = np.zeros((16, 32, 3), np.uint8)
        a[:, i % 32] = 255
        Image.fromarray(a).save(tmp_path / "imgs" / f"{i:04d}.png")
    m = tiny_model_factory()
    m.save_pretrained(tmp_path / "model")
    args = ["--model", str(tmp_path / "model"), "--input", str(tmp_path / "imgs"), "--rate-hz", "10", "--temperature", "0.8",
            "--seed", "3", "--max-new-tokens", "16", "--no-progress"]
    out = tmp_path / "mem.jsonl"
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    p = subprocess.Popen([sys.executable, "-m", "admemo.cli.main", "memory", "write", *args, "--out", str(out)], env=env,
                         stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    t0 = time.time()
    while time.time() - t0 < 60 and (not out.exists() or out.read_text().count("\n") < 6):
        time.sleep(0.05)
    os.kill(p.pid, signal.SIGKILL)
    p.wait()
    n_before = out.read_text().count("\n") - 1
    assert 5 <= n_before < 60, n_before  # killed mid-run
    from admemo.cli import main as cli
    assert cli.main(["memory", "write", *args, "--out", str(out), "--resume"]) == 0
    assert cli.main(["memory", "write", *args, "--out", str(tmp_path / "full.jsonl")]) == 0
    strip = lambda rows: [(r["i"], r["t_s"], r["entry"], r["raw"]) for r in rows]  # noqa: E731
    assert strip(read_memory_file(out)[1]) == strip(read_memory_file(tmp_path / "full.jsonl")[1])
    assert len(read_memory_file(out)[1]) == 60


def test_waymoqa_mosaics_are_a_frame_source(tmp_path):
    """DIR:TOKEN reads WaymoQA's flat mosaics {token}_{idx:03d}.jpg in index order, frame idx at idx / 10 s."""
    from PIL import Image
    for i, v in ((20, 200), (0, 0), (5, 100)):
        Image.fromarray(np.full((6, 9, 3), v, np.uint8)).save(tmp_path / f"tok_{i:03d}.jpg", quality=100)
    src = open_source(f"{tmp_path}:tok")
    np.testing.assert_allclose(src.t_s, [0.0, 0.5, 2.0])
    assert [int(src.load(i)[0].mean()) // 50 for i in range(3)] == [0, 2, 4] and src.load(0).shape == (1, 6, 9, 3)
    times = [t for t, _ in src.resample(2.5)]
    assert times == pytest.approx([0.0, 0.4, 0.8, 1.2, 1.6, 2.0])
    with pytest.raises(AdmemoError, match="no WaymoQA mosaics"):
        open_source(f"{tmp_path}:other")
