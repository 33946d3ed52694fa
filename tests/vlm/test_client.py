"""The shared VLM client against a real local HTTP server (tests/vlm/replay_server.py)."""

import doctest
import json
import logging
import sys
import threading
import time

import numpy as np
import pytest

pytest.importorskip("openai")

import admemo.vlm.accounting  # noqa: E402
import admemo.vlm.messages  # noqa: E402
import admemo.vlm.structured  # noqa: E402
from admemo.errors import AdmemoError  # noqa: E402
from admemo.vlm import EndpointError, MalformedReply, VLMClient, user_message  # noqa: E402
from tests.vlm.conftest import KEY, KEY_ENV  # noqa: E402
from tests.vlm.replay_server import Reply, malformed, ok, rate_limited, server_error, slow  # noqa: E402

FRAMES = np.stack([np.full((4, 6, 3), v, np.uint8) for v in (10, 200)])


def ask(client, text="hello", **kw):
    return client.complete(client.body([user_message(text, FRAMES)], **kw), label=text)


@pytest.mark.parametrize("mod", [admemo.vlm.accounting, admemo.vlm.messages, admemo.vlm.structured])
def test_doctests(mod):
    assert doctest.testmod(mod).failed == 0


def test_request_shape_images_schema_and_sampling(server, vlm_cfg):
    c = VLMClient(vlm_cfg(seed=7, top_p=0.9))
    schema = {"type": "object", "properties": {"x": {"type": "integer"}}, "required": ["x"]}
    comp = ask(c, schema=schema, schema_name="stage_x", temperature=0.3)
    assert comp.content == "The answer is B." and not comp.cached and comp.usage.prompt_tokens == 10
    r = server.requests[0]
    assert r["path"] == "/v1/chat/completions" and r["auth"] == f"Bearer {KEY}"
    b = r["body"]
    assert b["model"] == "replay-vlm" and b["temperature"] == 0.3 and b["top_p"] == 0.9 and b["seed"] == 7
    assert b["max_tokens"] == 64
    parts = b["messages"][0]["content"]
    assert [p["type"] for p in parts] == ["text", "image_url", "image_url"]
    assert all(p["image_url"]["url"].startswith("data:image/png;base64,") for p in parts[1:])
    assert parts[1]["image_url"]["url"] != parts[2]["image_url"]["url"]
    assert b["response_format"] == {"type": "json_schema",
                                    "json_schema": {"name": "stage_x", "schema": schema, "strict": True}}
    # a None override drops the field; encoded image bytes are sent as they are
    from tests.conftest import png_bytes
    body = c.body([user_message("x", png_bytes(3))], temperature=None)
    assert "temperature" not in body and body["messages"][0]["content"][1]["image_url"]["url"].startswith("data:image/png")


def test_rerun_is_served_from_the_cache_with_zero_requests(server, vlm_cfg, tmp_path):
    cfg = vlm_cfg(price_prompt_per_mtok=1000.0, price_completion_per_mtok=2000.0)
    a = VLMClient(cfg)
    first = a.map(lambda t: ask(a, t).content, [f"q{i}" for i in range(5)])
    assert len(server.requests) == 5 and a.stats["requests"] == 5
    t = a.accounting.totals()
    assert (t["requests"], t["prompt_tokens"], t["completion_tokens"]) == (5, 50, 25)
    assert t["cost_usd"] == pytest.approx((50 * 1000 + 25 * 2000) / 1e6)
    b = VLMClient(cfg)  # a re-run (a new process would read the same files)
    assert b.map(lambda t: ask(b, t).content, [f"q{i}" for i in range(5)]) == first
    assert len(server.requests) == 5 and b.stats["requests"] == 0 and b.stats["cache_hits"] == 5
    t = b.accounting.totals()
    assert t["requests"] == 0 and t["cost_usd"] == 0 and t["replayed"] == 5 and t["saved_usd"] == pytest.approx(0.1)
    assert all(c.cached for c in b.accounting.calls) and b.accounting.calls[0].label.startswith("q")
    assert "5 answered from the cache" in b.accounting.lines()[1]


def test_cache_key_is_the_whole_request_but_not_the_api_key(server, vlm_cfg, monkeypatch):
    c = VLMClient(vlm_cfg())
    base = c.body([user_message("q", FRAMES)])
    keys = {c.key(base)}
    for changed in (c.body([user_message("q", FRAMES[:1])]), c.body([user_message("q2", FRAMES)]),
                    c.body([user_message("q", FRAMES)], schema={"type": "object"}),
                    c.body([user_message("q", FRAMES)], temperature=0.7), c.body([user_message("q", FRAMES)], seed=1),
                    dict(base, model="other")):
        keys.add(c.key(changed))
    assert len(keys) == 7
    monkeypatch.setenv(KEY_ENV, "sk-a-completely-different-key-000")
    assert VLMClient(vlm_cfg()).key(base) == c.key(base)


def test_retries_on_429_with_retry_after_and_on_500(server, vlm_cfg, caplog):
    caplog.set_level(logging.INFO, logger="admemo")
    server.script = [rate_limited(0.3), server_error(500), server_error(503)]
    c = VLMClient(vlm_cfg(max_retries=3))
    t0 = time.monotonic()
    assert ask(c).content == "The answer is B."
    assert time.monotonic() - t0 >= 0.3  # Retry-After honoured (the backoff alone is 0.01-0.04 s)
    assert c.stats["requests"] == 4 and c.stats["retries"] == 3 and len(server.requests) == 4
    assert "HTTP 429; retry 1/3" in caplog.text and "HTTP 503; retry 3/3" in caplog.text


def test_retries_exhausted_timeouts_and_refusals_raise_endpoint_errors(server, vlm_cfg):
    server.script = [server_error(502)] * 3
    c = VLMClient(vlm_cfg())
    with pytest.raises(EndpointError, match="HTTP 502, still failing after 2 retries"):
        ask(c)
    assert c.stats["failures"] == 1 and len(server.requests) == 3
    server.script = [slow("late", 1.0), ok("in time")]  # one timeout, then a reply
    c = VLMClient(vlm_cfg(timeout_s=0.2))
    assert ask(c, "t").content == "in time" and c.stats["retries"] == 1
    server.script = [slow("late", 1.0)] * 2
    c = VLMClient(vlm_cfg(timeout_s=0.2, max_retries=1))
    t0 = time.monotonic()
    with pytest.raises(EndpointError, match="timeout after 0.2 s, still failing after 1 retries"):
        ask(c, "t2")
    assert time.monotonic() - t0 < 0.9 and c.stats["requests"] == 2
    n = len(server.requests)
    server.script = [Reply({"error": {"message": "no such model"}}, 404)]
    with pytest.raises(EndpointError, match="HTTP 404"):
        ask(c, "t3")
    assert len(server.requests) == n + 1  # a 4xx other than 429 is not retried


def test_malformed_body_is_counted_and_not_cached(server, vlm_cfg):
    server.script = [malformed("<html>oops</html>"), Reply({"choices": []}),
                     Reply({"choices": [{"message": {"content": None, "refusal": "I can't"}}]})]
    c = VLMClient(vlm_cfg())
    for pat in ("not JSON", r"no choices\[0\]", "refusal: \"I can't\""):
        with pytest.raises(MalformedReply, match=pat):
            ask(c)
    assert c.stats["malformed"] == 3 and len(c.cache) == 0
    assert ask(c).content == "The answer is B." and len(c.cache) == 1


def test_concurrency_limit_is_respected(server, vlm_cfg):
    server.default = slow("ok", 0.15)
    c = VLMClient(vlm_cfg(concurrency=2, cache_dir=None))
    threads = [threading.Thread(target=ask, args=(c, f"q{i}")) for i in range(8)]  # more callers than slots
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert len(server.requests) == 8 and server.max_in_flight == 2
    server.max_in_flight = 0
    c3 = VLMClient(vlm_cfg(concurrency=3, cache_dir=None))
    c3.map(lambda t: ask(c3, t), [f"r{i}" for i in range(9)])
    assert server.max_in_flight == 3


def test_api_key_never_leaks(server, vlm_cfg, tmp_path, caplog):
    """Even a server that echoes the Authorization header in replies and errors does not make us write the key."""
    caplog.set_level(logging.DEBUG)  # every logger: admemo, openai, httpx
    server.default = lambda body: ok(f"echo {server.requests[-1]['auth']}")
    echo_err = Reply({"error": {"message": f"bad key {KEY}"}}, 401)
    c = VLMClient(vlm_cfg(max_retries=1))
    comp = ask(c, "echo")
    assert KEY not in comp.content and "***" in comp.content
    server.script = [rate_limited(0.01), echo_err, malformed(f"garbage {KEY}"), server_error(), server_error()]
    errors = []
    for _ in range(3):
        with pytest.raises(AdmemoError) as e:
            ask(c, "boom")
        errors.append(e.value)
    assert [type(e) for e in errors] == [EndpointError, MalformedReply, EndpointError]
    assert all(KEY not in str(e) and KEY not in repr(e) for e in errors)
    acc = tmp_path / "usage.json"
    c.accounting.write(acc)
    files = [p for p in tmp_path.rglob("*") if p.is_file()]
    assert len(files) == 2 and all(KEY not in p.read_text() for p in files)
    assert json.loads(acc.read_text())["totals"]["requests"] == 1
    assert "HTTP 429; retry 1/1" in caplog.text and any(r.name.startswith(("openai", "httpx")) for r in caplog.records)
    assert KEY not in caplog.text


def test_missing_key_and_missing_openai_are_named_errors(vlm_cfg, monkeypatch):
    monkeypatch.delenv("ADMEMO_NO_SUCH_KEY", raising=False)
    with pytest.raises(AdmemoError, match="ADMEMO_NO_SUCH_KEY"):
        VLMClient(vlm_cfg(api_key_env="ADMEMO_NO_SUCH_KEY"))
    monkeypatch.setitem(sys.modules, "openai", None)  # import openai -> ImportError
    with pytest.raises(AdmemoError, match=r"pip install 'admemo\[openai\]'"):
        VLMClient(vlm_cfg())
