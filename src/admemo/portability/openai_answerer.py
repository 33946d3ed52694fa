"""The ``openai`` answerer: any OpenAI-compatible chat-completions endpoint (a VLM behind vLLM,
SGLang, an API) through the official ``openai`` client.

- **Key**: read from the environment variable ``api_key_env`` (default ``OPENAI_API_KEY``) only;
  it is never logged, never written to the cache, and scrubbed from any error text.
- **Timeouts and retries**: each request has ``timeout_s``; 429, 5xx, timeouts and connection
  errors are retried up to ``max_retries`` times with exponential backoff
  (``backoff_s * 2**attempt``, at most ``max_backoff_s``); other 4xx fail at once. A request that
  still fails raises :class:`EndpointError` (the endpoint is unusable: stop, rather than score a
  run of failures).
- **Malformed replies** (not JSON, no ``choices[0].message.content`` string) are *counted*
  (``stats["malformed"]``) and give an Answer with ``error`` set (scored wrong); they are not cached.
- **Disk cache**: ``cache_dir/<sha256>.json`` keyed by the hash of the request (base URL + the
  whole JSON body: model, messages with the images, sampling), so a re-run sends 0 requests.
- **Concurrency**: :meth:`answer_many` runs ``concurrency`` requests at a time (threads).

Frames are sent as PNG data URLs, one ``image_url`` part per frame, after the prompt text.
"""

from __future__ import annotations

import base64
import hashlib
import io
import json
import logging
import os
import threading
import time
from collections import Counter
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from admemo.defaults import WINDOW
from admemo.errors import AdmemoError
from admemo.portability.answerers import Answer, Answerer, answer_prompt, extract_letter

log = logging.getLogger(__name__)


class EndpointError(AdmemoError):
    """The endpoint failed after the retries (or refused the request): names the URL and the status."""


@dataclass
class OpenAIConfig:
    base_url: str
    """e.g. http://localhost:8000/v1"""
    model: str
    api_key_env: str = "OPENAI_API_KEY"
    timeout_s: float = 60.0
    max_retries: int = 4
    backoff_s: float = 1.0
    max_backoff_s: float = 30.0
    concurrency: int = 4
    cache_dir: Path | None = None
    temperature: float = 0.0
    max_tokens: int = 256
    window: int = WINDOW


def png_data_url(frame: np.ndarray) -> str:
    from PIL import Image
    buf = io.BytesIO()
    Image.fromarray(np.asarray(frame, np.uint8)).save(buf, format="PNG")
    return "data:image/png;base64," + base64.b64encode(buf.getvalue()).decode()


class OpenAIAnswerer(Answerer):
    name = "openai"

    def __init__(self, cfg: OpenAIConfig):
        import openai
        self.cfg = cfg
        key = os.environ.get(cfg.api_key_env)
        if not key:
            raise AdmemoError(f"the openai answerer reads its API key from the environment variable {cfg.api_key_env}, "
                              "which is not set (local servers without auth accept any value, e.g. EMPTY)")
        self._key = key
        self._client = openai.OpenAI(base_url=cfg.base_url, api_key=key, timeout=cfg.timeout_s, max_retries=0)
        self._openai = openai
        self._sem = threading.BoundedSemaphore(max(1, cfg.concurrency))
        self._lock = threading.Lock()
        self.stats: Counter = Counter()
        if cfg.cache_dir is not None:
            Path(cfg.cache_dir).mkdir(parents=True, exist_ok=True)

    # -- request ------------------------------------------------------------------------------
    def request_body(self, frames, memory, question, options=None) -> dict:
        content = [{"type": "text", "text": answer_prompt(memory, question, options, self.cfg.window)}]
        if frames is not None:
            f = np.asarray(frames)
            for fr in (f[None] if f.ndim == 3 else f):
                content.append({"type": "image_url", "image_url": {"url": png_data_url(fr)}})
        return {"model": self.cfg.model, "messages": [{"role": "user", "content": content}],
                "temperature": self.cfg.temperature, "max_tokens": self.cfg.max_tokens}

    def cache_key(self, body: dict) -> str:
        return hashlib.sha256(json.dumps({"base_url": self.cfg.base_url, "body": body}, sort_keys=True).encode()).hexdigest()

    def _scrub(self, text: str) -> str:
        return str(text).replace(self._key, "***")

    def _count(self, k: str, n: int = 1) -> None:
        with self._lock:
            self.stats[k] += n

    def _post(self, body: dict) -> str:
        """The reply body text; retries as described in the module docstring."""
        o, c = self._openai, self.cfg
        for attempt in range(c.max_retries + 1):
            try:
                with self._sem:
                    self._count("requests")
                    r = self._client.chat.completions.with_raw_response.create(**body)
                return r.http_response.text
            except o.APIStatusError as e:
                if e.status_code != 429 and e.status_code < 500:
                    raise EndpointError(f"{c.base_url}: HTTP {e.status_code}: {self._scrub(e.message)[:300]}") from None
                why = f"HTTP {e.status_code}"
            except o.APITimeoutError:
                why = f"timeout after {c.timeout_s} s"
            except o.APIConnectionError as e:
                why = f"connection error ({self._scrub(e)[:200]})"
            if attempt == c.max_retries:
                self._count("failures")
                raise EndpointError(f"{c.base_url}: {why}, still failing after {c.max_retries} retries")
            self._count("retries")
            wait = min(c.max_backoff_s, c.backoff_s * 2 ** attempt)
            log.info("%s: %s; retry %d/%d in %.2f s", c.base_url, why, attempt + 1, c.max_retries, wait)
            time.sleep(wait)
        raise AssertionError("unreachable")

    @staticmethod
    def parse_reply(text: str) -> str:
        """``choices[0].message.content`` of a chat-completions reply body; ValueError when malformed."""
        try:
            d = json.loads(text)
        except ValueError:
            raise ValueError(f"not JSON: {text[:80]!r}") from None
        try:
            content = d["choices"][0]["message"]["content"]
        except (KeyError, IndexError, TypeError):
            raise ValueError(f"no choices[0].message.content in {text[:120]!r}") from None
        if not isinstance(content, str):
            raise ValueError(f"choices[0].message.content is {type(content).__name__}, not text")
        return content

    def answer(self, frames, memory, question, options=None) -> Answer:
        body = self.request_body(frames, memory, question, options)
        key = self.cache_key(body)
        path = Path(self.cfg.cache_dir) / f"{key}.json" if self.cfg.cache_dir is not None else None
        if path is not None and path.exists():
            self._count("cache_hits")
            reply = json.loads(path.read_text())["reply"]
        else:
            reply = self._post(body)
        try:
            content = self.parse_reply(reply)
        except ValueError as e:
            self._count("malformed")
            return Answer(None, "", self._scrub(reply)[:2000], f"malformed reply: {self._scrub(e)}")
        if path is not None and not path.exists():
            tmp = path.with_suffix(f".tmp{threading.get_ident()}")
            tmp.write_text(json.dumps({"reply": reply}))
            os.replace(tmp, path)
        if options is None:
            return Answer(None, content.strip(), content)
        letter = extract_letter(content, len(options))
        return Answer(letter, content.strip(), content, None if letter else "no option letter in the reply")

    def answer_many(self, items: list[tuple]) -> list[Answer]:
        with ThreadPoolExecutor(max(1, self.cfg.concurrency)) as ex:
            return list(ex.map(lambda it: self.answer(*it), items))
