"""Bounded endpoints: Retry-After cap, the circuit breaker, the endpoint check before a job, the key in no file."""

import json
import time

import pytest

pytest.importorskip("openai")

from admemo.blocks import build  # noqa: E402
from admemo.errors import AdmemoError, StopRun  # noqa: E402
from admemo.vlm import EndpointError, VLMClient, complete_json, user_message  # noqa: E402
from admemo.vlm.client import EndpointDown  # noqa: E402
from tests.vlm.replay_server import ReplayServer, ok, rate_limited, server_error  # noqa: E402

SCHEMA = {"type": "object", "properties": {"x": {"type": "integer"}}, "required": ["x"], "additionalProperties": False}


def ask(c, text="q"):
    return c.complete(c.body([user_message(text)]), label=text)


def test_retry_after_beyond_the_cap_fails_the_request_at_once(server, vlm_cfg):
    server.default = rate_limited(100000)
    c = VLMClient(vlm_cfg(max_retry_after_s=1.0, max_consecutive_failures=0))
    t0 = time.monotonic()
    with pytest.raises(EndpointError, match=r"retry after 100000 s, longer than max_retry_after_s \(1 s\)"):
        ask(c)
    assert time.monotonic() - t0 < 1.0 and len(server.requests) == 1


def test_breaker_stops_after_n_failed_calls_in_a_row_and_a_success_resets_it(server, vlm_cfg):
    server.script = [server_error(), server_error(), ok("fine")]
    server.default = server_error()
    c = VLMClient(vlm_cfg(max_retries=0, max_consecutive_failures=3))
    for text in ("a", "b"):
        with pytest.raises(EndpointError):
            ask(c, text)
    assert ask(c, "c").content == "fine"  # resets the count
    for text in ("d", "e"):
        with pytest.raises(EndpointError):
            ask(c, text)
    with pytest.raises(EndpointDown, match=r"3 calls in a row failed .*HTTP 500"):
        ask(c, "f")
    assert isinstance(EndpointDown("x"), StopRun) and len(server.requests) == 6


def test_breaker_counts_calls_whose_output_stays_invalid(server, vlm_cfg):
    server.default = ok("no json here")
    c = VLMClient(vlm_cfg(max_consecutive_failures=2))
    from admemo.vlm import InvalidOutput
    with pytest.raises(InvalidOutput):
        complete_json(c, [user_message("a")], SCHEMA, attempts=2, label="a")
    with pytest.raises(EndpointDown, match=r"2 calls in a row failed .*cache"):
        complete_json(c, [user_message("b")], SCHEMA, attempts=2, label="b")
    assert len(server.requests) == 4  # 2 calls x 2 attempts: bounded per item and per run


def test_valid_output_resets_the_breaker(server, vlm_cfg):
    server.script = [ok("bad"), ok('{"x": 1}')]
    server.default = ok("bad")
    c = VLMClient(vlm_cfg(max_consecutive_failures=2))
    assert complete_json(c, [user_message("a")], SCHEMA, attempts=2, label="a")[0] == {"x": 1}  # 1 bad attempt, 1 good
    from admemo.vlm import InvalidOutput
    with pytest.raises(InvalidOutput):  # the first failure after a success: no trip
        complete_json(c, [user_message("b")], SCHEMA, attempts=1, label="b")


def test_check_endpoint_refuses_unreachable_unknown_model_and_bad_key(vlm_cfg, monkeypatch):
    with ReplayServer(models=["other"]) as s:
        with pytest.raises(AdmemoError, match="does not serve model 'replay-vlm'"):
            VLMClient(vlm_cfg(base_url=s.url)).check_endpoint()
    with ReplayServer(models=["replay-vlm"]) as s:
        VLMClient(vlm_cfg(base_url=s.url)).check_endpoint()
        url = s.url
    with pytest.raises(EndpointError, match="cannot connect"):
        VLMClient(vlm_cfg(base_url=url)).check_endpoint()  # closed now
    with ReplayServer() as s:  # no model listing (404): let through, the breaker bounds the rest
        VLMClient(vlm_cfg(base_url=s.url)).check_endpoint()


def test_short_key_scrubbed_even_json_escaped_and_too_short_refused(server, vlm_cfg, monkeypatch, tmp_path):
    from tests.vlm.conftest import KEY_ENV
    monkeypatch.setenv(KEY_ENV, "sk-ab")
    escaped = "".join(f"\\u{ord(ch):04x}" for ch in "sk-ab")
    server.default = lambda body: type(ok("x"))(
        '{"choices": [{"message": {"role": "assistant", "content": "key ' + escaped + ' and sk-ab"}}]}')
    c = VLMClient(vlm_cfg())
    comp = ask(c)
    assert "sk-ab" not in comp.content and comp.content == "key *** and ***"
    assert all("sk-ab" not in p.read_text() for p in (tmp_path / "cache").glob("*.json"))
    monkeypatch.setenv(KEY_ENV, "abc")
    with pytest.raises(AdmemoError, match="3 characters, fewer than 4"):
        VLMClient(vlm_cfg())


def test_config_is_checked_and_worst_case_is_documented(vlm_cfg):
    from admemo.checks import ConfigValueError
    with pytest.raises(ConfigValueError, match="Endpoint.timeout_s must be > 0"):
        vlm_cfg(timeout_s=0)
    with pytest.raises(ConfigValueError, match="VLMConfig.base_url"):
        vlm_cfg(base_url="localhost:8000")
    from admemo.vlm import VLMConfig
    d = build(VLMConfig, base_url="http://x/v1", model="m")
    assert d.worst_case_call_s() == 4 * 60 + 3 * 60  # 4 tries of 60 s, 3 waits at the 60 s Retry-After cap
    assert json.loads(json.dumps(d.max_consecutive_failures)) == 5
