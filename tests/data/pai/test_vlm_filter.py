"""The VLM all-way-stop pre-filter against a local chat-completions server: decisions, cache, resume, failures."""

from __future__ import annotations

import json

import pytest

pytest.importorskip("openai")

from admemo.blocks import build
from admemo.data.pai.build import PaiConfig, build_pai  # noqa: E402
from admemo.errors import AdmemoError  # noqa: E402
from admemo.vlm import EndpointError  # noqa: E402
from tests.portability.test_openai_answerer import Server, reply  # noqa: E402


@pytest.fixture
def server():
    s = Server()
    yield s
    s.close()


def _cfg(root, out, server, **kw):
    return PaiConfig(root=root, out=out, vlm_url=server.url, vlm_model="vlm", vlm_key_env="ADMEMO_TEST_KEY", vlm_width=32,
                     split="test", **kw)


def test_no_skips_yes_keeps_and_decisions_resume(pai_batch_root, tmp_path, server, monkeypatch):
    monkeypatch.setenv("ADMEMO_TEST_KEY", "test-key")
    server.script = [(200, reply("A"), 0), (200, reply("B. No stop signs."), 0)]  # aws-a yes, circle no (its frames differ: slowest at t=0)
    out = tmp_path / "o"
    m = build_pai(_cfg(pai_batch_root, out, server, clips=("aws-a", "circle")))
    assert m["clips"] == 1 and m["skipped"] == {"vlm_not_allway": 1}
    assert len(server.requests) == 2
    body = server.requests[0]["body"]
    parts = body["messages"][0]["content"]
    assert "all-way stop" in parts[0]["text"] and "A. yes B. no" in parts[0]["text"]
    assert sum(p["type"] == "image_url" for p in parts) == 4  # four frames around the ego's stop
    lines = [json.loads(x) for x in (out / "vlm_decisions.jsonl").read_text().splitlines()]
    assert [(d["clip_id"], d["keep"]) for d in lines] == [("aws-a", True), ("circle", False)]
    # a fresh run (shards removed) asks nothing again: decisions file first, then the reply cache
    build_pai(_cfg(pai_batch_root, out, server, clips=("aws-a", "circle"), resume=False))
    (out / "vlm_decisions.jsonl").unlink()
    build_pai(_cfg(pai_batch_root, out, server, clips=("aws-a", "circle"), resume=False))
    assert len(server.requests) == 2


def test_unparseable_reply_is_a_counted_skip(pai_batch_root, tmp_path, server, monkeypatch):
    monkeypatch.setenv("ADMEMO_TEST_KEY", "test-key")
    server.script = [(200, reply("I cannot tell."), 0)]
    m = build_pai(_cfg(pai_batch_root, tmp_path / "o", server, clips=("aws-a",)))
    assert m["skipped"] == {"vlm_no_answer": 1}


def test_a_dead_endpoint_stops_the_job(pai_batch_root, tmp_path, server, monkeypatch):
    monkeypatch.setenv("ADMEMO_TEST_KEY", "test-key")
    server.script = [(401, json.dumps({"error": {"message": "bad key"}}), 0)]
    with pytest.raises(EndpointError, match="HTTP 401"):
        build_pai(_cfg(pai_batch_root, tmp_path / "o", server, clips=("aws-a",)))


def test_vlm_url_needs_a_model(tmp_path):
    with pytest.raises(AdmemoError, match="PaiConfig.vlm_model"):
        PaiConfig(root=tmp_path, vlm_url="http://x/v1")


def test_requests_are_the_answerers_so_an_earlier_runs_cache_still_answers(tmp_path, monkeypatch):
    """The filter asks through admemo.vlm itself; its request (and so its cache key) is the one the portability
    answerer sent for the same question, so replies cached by an earlier run are found."""
    import numpy as np

    from admemo.data.pai.vlm_filter import OPTIONS, QUESTION, make_filter
    from admemo.portability.openai_answerer import OpenAIAnswerer, OpenAIConfig
    monkeypatch.setenv("ADMEMO_TEST_KEY", "test-key")
    cfg = PaiConfig(root=tmp_path, out=tmp_path / "o", vlm_url="http://127.0.0.1:9/v1", vlm_model="vlm",
                    vlm_key_env="ADMEMO_TEST_KEY", vlm_width=32)
    filt = make_filter(cfg)
    old = OpenAIAnswerer(build(OpenAIConfig, base_url=cfg.vlm_url, model=cfg.vlm_model, api_key_env=cfg.vlm_key_env,
                                      cache_dir=cfg.out / "vlm_cache", concurrency=1, max_tokens=64))
    frames = np.random.default_rng(0).integers(0, 255, (4, 8, 16, 3), dtype=np.uint8)
    body = filt.request_body(frames)
    assert body == old.request_body(frames, None, QUESTION, OPTIONS)
    assert filt.client.key(body) == old.cache_key(old.request_body(frames, None, QUESTION, OPTIONS))
