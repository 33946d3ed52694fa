"""`admemo memory bench` end to end: WaymoQA and LingoQA files, frames, memory files, the openai answerer on a local server."""

import json

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from PIL import Image

pytest.importorskip("openai")

from admemo.blocks import build
from admemo.errors import AdmemoError  # noqa: E402
from admemo.portability.bench import BenchCmd  # noqa: E402
from tests.portability.test_openai_answerer import KEY, Server, reply  # noqa: E402


@pytest.fixture
def server():
    s = Server()
    yield s
    s.close()


def frames_dir(d, n=3, v=50):
    d.mkdir(parents=True)
    for i in range(n):
        Image.fromarray(np.full((8, 8, 3), v + i, np.uint8)).save(d / f"{i:03d}.png")


def memory_file(p, entries):
    rows = [{"admemo_memory": 1}] + [{"i": i, "t_s": 0.4 * i, "entry": e, "status": "ok" if e else "no_memory"}
                                     for i, e in enumerate(entries)]
    p.write_text("".join(json.dumps(r) + "\n" for r in rows))


def test_waymoqa_bench_with_memory(server, tmp_path, monkeypatch):
    monkeypatch.setenv("OPENAI_API_KEY", KEY)
    q = dict(type="video", question="What does the ego do?", category="planning", options=["stop", "go", "turn"])
    lines = [dict(q, token="tA", answer_index=2), dict(q, token="tB", answer_index=0, category="prediction"),
             dict(q, token="tC", answer_index=0), dict(q, token="tA", type="image", answer_index=0)]
    (tmp_path / "w.jsonl").write_text("\n".join(json.dumps(x) for x in lines) + "\n{broken\n")
    (tmp_path / "frames").mkdir()
    for tok in ("tA", "tB"):  # the official flat mosaics frames/{token}_{idx:03d}.jpg; tC has none: skipped, counted
        for i in (12, 0, 6):
            Image.fromarray(np.full((8, 8, 3), 40 + i, np.uint8)).save(tmp_path / "frames" / f"{tok}_{i:03d}.jpg")
    (tmp_path / "mem").mkdir()
    memory_file(tmp_path / "mem" / "tA.jsonl", ["ego waits", None, "bus passes"])
    memory_file(tmp_path / "mem" / "tB.jsonl", ["ego approaches"])
    server.script = [(200, reply("The answer is C."), 0), (200, reply("B"), 0)]
    cmd = build(BenchCmd, benchmark="waymoqa", data=tmp_path / "w.jsonl", out=tmp_path / "out", base_url=server.url,
                model="vlm", concurrency=1, memory_dir=tmp_path / "mem", frames_root=tmp_path / "frames", final_frames=2)
    s = cmd.run()
    assert s["n"] == 2 and s["correct"] == 1 and s["per_category"]["planning"]["accuracy"] == 1.0
    assert s["skipped_at_load"] == 1 and s["skipped_inputs"] == 1 and s["image_questions_left_out"] == 1
    assert any("tC" in r for r in s["skip_reasons"])
    system, user = server.requests[0]["body"]["messages"]
    assert system["role"] == "system" and "3x3 multi-view mosaic" in system["content"]  # the official system prompt
    body = user["content"]  # the 2 last mosaics (index 6, 12), then memory and the official question text
    assert [p["type"] for p in body] == ["image_url", "image_url", "text"]
    assert "[-0.4s] bus passes\n[-1.2s] ego waits" in body[2]["text"]
    assert body[2]["text"].endswith("Question:\nWhat does the ego do?\n\nOptions:\nA. stop\nB. go\nC. turn\n\n"
                                    "Answer with A/B/C/D only.")
    assert server.requests[0]["body"]["max_tokens"] == 5 and server.requests[0]["body"]["temperature"] == 0.0
    rows = [json.loads(x) for x in (tmp_path / "out" / "answers.jsonl").read_text().splitlines()]
    assert [r["letter"] for r in rows] == ["C", "B"]
    assert KEY not in (tmp_path / "out" / "scores.json").read_text()


def test_lingoqa_bench_without_memory(server, tmp_path, monkeypatch, judge_dir):
    monkeypatch.setenv("OPENAI_API_KEY", KEY)
    imgs = [f"images/seg1/{i:03d}.png" for i in range(3)]
    frames_dir(tmp_path / "images" / "seg1")
    pq.write_table(pa.table({"question_id": ["q1", "q1"], "segment_id": ["seg1", "seg1"],
                             "question": ["Is it safe to go?"] * 2, "answer": ["No.", "No, a car is crossing."],
                             "images": [imgs, imgs]}), tmp_path / "val.parquet")
    server.script = [(200, reply("No, a car is crossing."), 0)]
    s = build(BenchCmd, benchmark="lingoqa", data=tmp_path / "val.parquet", out=tmp_path / "out", base_url=server.url,
              model="vlm", judge=judge_dir).run()
    assert s["n"] == 1 and s["memory"] is None and s["correct"] in (0, 1)
    assert "Memory" not in server.requests[0]["body"]["messages"][0]["content"][0]["text"]


def test_bench_flags_are_checked(tmp_path):
    with pytest.raises(AdmemoError, match="--base-url and --model"):
        BenchCmd("waymoqa", tmp_path / "w.jsonl", tmp_path / "o", frames_root=tmp_path)
    with pytest.raises(AdmemoError, match="--judge"):
        build(BenchCmd, benchmark="lingoqa", data=tmp_path / "v.parquet", out=tmp_path / "o", base_url="http://x/v1",
              model="m")
