"""The openai answerer against a real local HTTP server that speaks chat-completions and replays recorded replies."""

import json
import logging
import threading
import time
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

import numpy as np
import pytest

pytest.importorskip("openai")

from admemo.blocks import build
from admemo.errors import AdmemoError  # noqa: E402
from admemo.portability.openai_answerer import EndpointError, OpenAIAnswerer, OpenAIConfig  # noqa: E402

KEY = "sk-test-SECRET-0123456789"


def reply(text):
    return json.dumps({"id": "c1", "object": "chat.completion", "created": 0, "model": "m",
                       "choices": [{"index": 0, "finish_reason": "stop", "message": {"role": "assistant", "content": text}}],
                       "usage": {"prompt_tokens": 1, "completion_tokens": 1, "total_tokens": 2}})


class Server:
    """Replays ``script`` [(status, body, delay_s)] in order, then a default good reply; records requests."""

    def __init__(self):
        self.script, self.requests = [], []
        srv = self

        class H(BaseHTTPRequestHandler):
            def do_POST(self):
                body = json.loads(self.rfile.read(int(self.headers["Content-Length"])))
                srv.requests.append({"path": self.path, "auth": self.headers.get("Authorization"), "body": body})
                status, text, delay = srv.script.pop(0) if srv.script else (200, reply("The answer is B."), 0)
                time.sleep(delay)
                try:
                    self.send_response(status)
                    self.send_header("Content-Type", "application/json")
                    self.end_headers()
                    self.wfile.write(text.encode())
                except (BrokenPipeError, ConnectionResetError):
                    pass

            def log_message(self, *a):
                pass

        self.httpd = ThreadingHTTPServer(("127.0.0.1", 0), H)
        self.url = f"http://127.0.0.1:{self.httpd.server_address[1]}/v1"
        threading.Thread(target=self.httpd.serve_forever, daemon=True).start()

    def close(self):
        self.httpd.shutdown()


@pytest.fixture
def server():
    s = Server()
    yield s
    s.close()


def make(server, tmp_path, monkeypatch, **kw):
    monkeypatch.setenv("ADMEMO_TEST_KEY", KEY)
    cfg = dict(base_url=server.url, model="vlm", api_key_env="ADMEMO_TEST_KEY", timeout_s=2.0, max_retries=2,
               backoff_s=0.01, cache_dir=tmp_path / "cache", concurrency=3)
    cfg.update(kw)
    return OpenAIAnswerer(build(OpenAIConfig, **cfg))


FRAME = np.full((4, 6, 3), 100, np.uint8)


def test_answers_and_cache_hit_on_rerun(server, tmp_path, monkeypatch, caplog):
    caplog.set_level(logging.DEBUG)
    a = make(server, tmp_path, monkeypatch)
    items = [(FRAME, ["ego waits", None, "left car arrives"], f"Q{i}?", ("x", "y", "z")) for i in range(4)]
    out = a.answer_many(items)
    assert [o.letter for o in out] == ["B"] * 4 and a.stats["requests"] == 4
    req = server.requests[0]
    assert req["path"] == "/v1/chat/completions" and req["auth"] == f"Bearer {KEY}"  # the key is sent ...
    content = req["body"]["messages"][0]["content"]
    assert content[0]["type"] == "text" and "[-0.4s] left car arrives\n[-1.2s] ego waits" in content[0]["text"]
    assert content[1]["image_url"]["url"].startswith("data:image/png;base64,")
    b = make(server, tmp_path, monkeypatch)  # a re-run: everything from the disk cache
    assert [o.letter for o in b.answer_many(items)] == ["B"] * 4
    assert b.stats["requests"] == 0 and b.stats["cache_hits"] == 4 and len(server.requests) == 4
    files = list((tmp_path / "cache").iterdir())
    assert len(files) == 4
    assert all(KEY not in f.read_text() for f in files)  # ... but never written or logged
    assert KEY not in caplog.text
    # the request is the cache key: other memory -> a new request
    b.answer(FRAME, None, "Q0?", ("x", "y", "z"))
    assert b.stats["requests"] == 1


def test_retry_on_429_and_500_then_success(server, tmp_path, monkeypatch, caplog):
    caplog.set_level(logging.DEBUG)
    server.script = [(429, '{"error": {"message": "slow down"}}', 0), (500, '{"error": {"message": "boom"}}', 0)]
    a = make(server, tmp_path, monkeypatch)
    ans = a.answer(FRAME, None, "Q?", ("x", "y"))
    assert ans.letter == "B" and a.stats["requests"] == 3 and a.stats["retries"] == 2
    assert KEY not in caplog.text


def test_retries_exhausted_and_timeout_raise_named_errors(server, tmp_path, monkeypatch):
    server.script = [(503, "{}", 0)] * 3
    a = make(server, tmp_path, monkeypatch)
    with pytest.raises(EndpointError, match="HTTP 503, still failing after 2 retries"):
        a.answer(FRAME, None, "Q?", ("x", "y"))
    server.script = [(200, reply("A"), 1.0)] * 2
    b = make(server, tmp_path, monkeypatch, timeout_s=0.2, max_retries=1)
    t = time.time()
    with pytest.raises(EndpointError, match="timeout after 0.2 s"):
        b.answer(FRAME, None, "Q2?", ("x", "y"))
    assert time.time() - t < 1.5 and b.stats["requests"] == 2
    server.script = [(401, '{"error": {"message": "bad key"}}', 0)]
    with pytest.raises(EndpointError, match="HTTP 401") as e:
        make(server, tmp_path, monkeypatch).answer(FRAME, None, "Q3?", ("x", "y"))
    assert KEY not in str(e.value)


def test_malformed_reply_is_counted_not_cached(server, tmp_path, monkeypatch):
    server.script = [(200, "this is not json", 0), (200, json.dumps({"choices": []}), 0), (200, reply("no idea"), 0)]
    a = make(server, tmp_path, monkeypatch)
    r1 = a.answer(FRAME, None, "Q?", ("x", "y"))
    r2 = a.answer(FRAME, None, "Q?", ("x", "y"))
    assert r1.letter is None and "malformed reply: not JSON" in r1.error
    assert r2.letter is None and "no choices[0].message.content" in r2.error
    assert a.stats["malformed"] == 2 and not list((tmp_path / "cache").iterdir())
    r3 = a.answer(FRAME, None, "Q?", ("x", "y"))
    assert r3.letter is None and r3.error == "no option letter in the reply" and r3.text == "no idea"


def test_missing_key_is_a_named_error(monkeypatch):
    monkeypatch.delenv("ADMEMO_NO_SUCH_KEY", raising=False)
    with pytest.raises(AdmemoError, match="ADMEMO_NO_SUCH_KEY"):
        OpenAIAnswerer(build(OpenAIConfig, base_url="http://127.0.0.1:9/v1", model="m", api_key_env="ADMEMO_NO_SUCH_KEY"))
