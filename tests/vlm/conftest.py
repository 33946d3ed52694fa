"""Fixtures of the VLM client tests: a replay server and a config pointing at it with a test key."""

from admemo.blocks import build
import pytest

from tests.vlm.replay_server import ReplayServer

KEY = "sk-test-SECRET-vlm-0123456789abcdef"
KEY_ENV = "ADMEMO_TEST_VLM_KEY"


@pytest.fixture
def server():
    s = ReplayServer()
    yield s
    s.close()


@pytest.fixture
def vlm_cfg(server, tmp_path, monkeypatch):
    """``vlm_cfg(**overrides)`` -> a VLMConfig on the replay server, with short timeouts and backoff."""
    from admemo.vlm import VLMConfig
    monkeypatch.setenv(KEY_ENV, KEY)

    def make(**kw):
        d = dict(base_url=server.url, model="replay-vlm", api_key_env=KEY_ENV, timeout_s=0.5, max_retries=2,
                 backoff_s=0.01, max_backoff_s=0.05, concurrency=3, cache_dir=tmp_path / "cache", max_tokens=64)
        d.update(kw)
        return build(VLMConfig, **d)
    return make
