"""One client for any OpenAI-compatible chat-completions endpoint (vLLM, SGLang, a hosted API).

Built on the official ``openai`` package (the optional extra ``admemo[openai]``, imported only when
a client is made). What it adds:

- **Key**: read from the environment variable ``api_key_env`` (default ``OPENAI_API_KEY``) only. It
  is sent in the ``Authorization`` header and nowhere else: never logged, never in the cache, the
  accounting or any error text: :meth:`VLMClient.scrub` replaces it (whatever its length) by ``***`` in
  every server text we keep, before parsing, so it reaches no file. Keys shorter than
  :data:`MIN_KEY_CHARS` are refused (replacing them would rewrite ordinary text).
- **Bounds** (every run that talks to an endpoint ends; docs/vlm.md gives the numbers): the openai client's
  per-request ``timeout`` (``timeout_s``); 429, 5xx, timeouts and connection errors are retried up to
  ``max_retries`` times, waiting the server's ``Retry-After`` / ``retry-after-ms`` when given and at most
  ``max_retry_after_s`` (a server asking for longer fails the request at once), else
  ``backoff_s * 2**attempt`` (at most ``max_backoff_s``); other 4xx fail at once. A request that still fails
  raises :class:`EndpointError` (the caller fails that item). **Circuit breaker**: after
  ``max_consecutive_failures`` failed calls in a row (endpoint errors, malformed replies, or structured
  output still invalid after its regenerations, :func:`admemo.vlm.structured.complete_json`), the next
  failure raises :class:`EndpointDown`, a :class:`~admemo.errors.StopRun`: batch jobs stop with it (the cache
  and finished work are kept) instead of failing item after item. :meth:`VLMClient.check_endpoint` refuses an
  unreachable endpoint, a refused key or a model the endpoint does not list, before a job starts.
  Departure from "use the client's max_retries": the openai client's own retry loop is switched off
  (``max_retries=0``) because its backoff (0.5-8 s) cannot be configured and it does not report retries
  across the supported versions (>= 1.30); this loop counts every retry (:attr:`VLMClient.stats`).
- **Concurrency**: at most ``concurrency`` requests in flight per client (a semaphore, held only
  while a request is on the wire, not during backoff); :meth:`VLMClient.map` runs work items on a
  thread pool of that size.
- **Disk cache** (:mod:`admemo.vlm.cache`): a reply whose body is a chat completion is stored under
  the hash of the request, so a re-run sends 0 requests. Malformed reply bodies are not cached.
- **Accounting** (:mod:`admemo.vlm.accounting`): prompt/completion tokens per call and totals, and
  cost from ``price_prompt_per_mtok`` / ``price_completion_per_mtok`` (US$ per 1M tokens).
"""

from __future__ import annotations

import json
import logging
import os
import threading
import time
from collections import Counter
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Literal

from admemo.blocks import Endpoint
from admemo.errors import AdmemoError, StopRun
from admemo.vlm.accounting import Accounting, Prices, Usage
from admemo.vlm.cache import RequestCache, request_key
from admemo.vlm.messages import json_schema_format

log = logging.getLogger(__name__)

MAX_RETRY_AFTER_S = 60.0
"""Default ``max_retry_after_s``: a server's Retry-After is honoured up to this; asking for longer fails the request."""
MIN_KEY_CHARS = 4
"""Shortest API key accepted (``EMPTY`` is the usual value for a server without auth)."""


class EndpointError(AdmemoError):
    """The endpoint failed after the retries (or refused the request): names the URL and the status."""


class EndpointDown(StopRun):
    """The circuit breaker: ``max_consecutive_failures`` calls in a row failed; the job stops (cache kept)."""


class MalformedReply(AdmemoError):
    """The reply body is not a chat completion with a text ``choices[0].message.content``.

    ``reply``: the start of the body (2000 characters, scrubbed of the key) when the client raised it."""

    reply: str = ""


@dataclass(frozen=True)
class VLMConfig:
    """An endpoint and how to call it. Prices are US$ per 1M tokens (0 = free, e.g. your own vLLM)."""

    endpoint: Endpoint
    """Where (an http:// or https:// URL, e.g. http://localhost:8000/v1), the key's variable (servers without auth
    accept any value, e.g. EMPTY), requests in flight at once, timeout per request (s)."""
    model: str
    """The model name the endpoint serves (vLLM: ``--served-model-name``, default the HF repo id)."""
    cache_dir: Path | None = None
    """Reply cache folder; None = no cache."""
    temperature: float = 0.0
    top_p: float | None = None
    max_tokens: int = 1024
    max_tokens_param: Literal["max_tokens", "max_completion_tokens"] = "max_tokens"
    """Hosted reasoning models want ``max_completion_tokens``; vLLM / SGLang accept both."""
    seed: int | None = None
    price_prompt_per_mtok: float = 0.0
    price_completion_per_mtok: float = 0.0
    max_retry_after_s: float = MAX_RETRY_AFTER_S
    """Longest Retry-After honoured, s; a server asking for longer fails the request at once."""
    max_consecutive_failures: int = 5
    """Circuit breaker: this many failed calls in a row stop the job (EndpointDown); 0 = never."""

    def __post_init__(self):
        from admemo import checks
        url = self.endpoint.base_url
        if not isinstance(url, str) or not url.startswith(("http://", "https://")):
            checks.fail(self, "base_url", "an http:// or https:// URL", url)
        if not isinstance(self.model, str) or not self.model.strip():
            checks.fail(self, "model", "a model name the endpoint serves", self.model)
        checks.at_least(self, 0, "max_retry_after_s",
                        "max_consecutive_failures", "temperature", "price_prompt_per_mtok", "price_completion_per_mtok")
        checks.at_least(self, 1, "max_tokens")
        checks.unit_open_closed(self, "top_p")

    def worst_case_call_s(self) -> float:
        """Longest one call can take before it fails: every try timing out, every wait at its cap (s)."""
        e = self.endpoint
        waits = sum(max(min(e.max_backoff_s, e.backoff_s * 2 ** a), self.max_retry_after_s)
                    for a in range(e.max_retries))
        return (e.max_retries + 1) * e.timeout_s + waits


@dataclass(frozen=True)
class Completion:
    """One answered request: the message text, its tokens, whether the cache answered, its cache key."""

    content: str
    usage: Usage
    cached: bool
    key: str
    finish_reason: str | None = None


def require_openai():
    """The ``openai`` module, or an AdmemoError saying how to install it."""
    try:
        import openai
    except ImportError:
        raise AdmemoError("the openai backend needs the `openai` package: pip install 'admemo[openai]'") from None
    return openai


def parse_reply(text: str) -> tuple[str, Usage | None, str | None]:
    """``(content, usage, finish_reason)`` of a chat-completions reply body; MalformedReply otherwise."""
    try:
        d = json.loads(text)
    except ValueError:
        raise MalformedReply(f"not JSON: {text[:80]!r}") from None
    try:
        choice = d["choices"][0]
        content = choice["message"]["content"]
    except (KeyError, IndexError, TypeError):
        raise MalformedReply(f"no choices[0].message.content in {text[:120]!r}") from None
    if not isinstance(content, str):
        refusal = choice["message"].get("refusal") if isinstance(choice["message"], dict) else None
        raise MalformedReply(f"choices[0].message.content is {type(content).__name__}, not text"
                             + (f" (refusal: {str(refusal)[:120]!r})" if refusal else ""))
    return content, Usage.from_reply(d), choice.get("finish_reason")


class VLMClient:
    """Requests to one endpoint; thread-safe (share one client between worker threads)."""

    def __init__(self, cfg: VLMConfig):
        openai = require_openai()
        key = os.environ.get(cfg.endpoint.api_key_env)
        if not key:
            raise AdmemoError(f"the openai backend reads its API key from the environment variable {cfg.endpoint.api_key_env}, "
                              "which is not set (local servers without auth accept any value, e.g. EMPTY)")
        if len(key) < MIN_KEY_CHARS:
            raise AdmemoError(f"the API key in {cfg.endpoint.api_key_env} has {len(key)} characters, fewer than {MIN_KEY_CHARS}: "
                              "too short to keep out of files (local servers without auth accept any value, e.g. EMPTY)")
        self.cfg = cfg
        self._key = key
        self._openai = openai
        self._client = openai.OpenAI(base_url=cfg.endpoint.base_url, api_key=key, timeout=cfg.endpoint.timeout_s, max_retries=0)
        self._sem = threading.BoundedSemaphore(max(1, cfg.endpoint.concurrency))
        self._lock = threading.Lock()
        self.cache = RequestCache(cfg.cache_dir) if cfg.cache_dir is not None else None
        self.stats: Counter = Counter()
        """requests (sent), retries, failures, cache_hits, malformed, invalid."""
        self._failed_in_a_row = 0
        self._last_failure = ""
        self.accounting = Accounting(Prices(cfg.price_prompt_per_mtok, cfg.price_completion_per_mtok))

    # -- building requests ------------------------------------------------------------------------
    def body(self, messages: list[dict], schema: dict | None = None, schema_name: str = "output", **sampling) -> dict:
        """The request body: model, messages, the config's sampling (``sampling`` overrides it; a None
        value drops a field) and, with ``schema``, a JSON-schema ``response_format``."""
        c = self.cfg
        s = {"temperature": c.temperature, "top_p": c.top_p, c.max_tokens_param: c.max_tokens, "seed": c.seed}
        s.update(sampling)
        body = {"model": c.model, "messages": messages, **{k: v for k, v in s.items() if v is not None}}
        if schema is not None:
            body["response_format"] = json_schema_format(schema, schema_name)
        return body

    def key(self, body: dict) -> str:
        return request_key(self.cfg.endpoint.base_url, body)

    def scrub(self, text) -> str:
        """``text`` with the API key replaced by ``***`` (every occurrence, whatever the key's length)."""
        return str(text).replace(self._key, "***")

    def scrub_reply(self, text: str) -> str:
        """A reply body with the key removed from its raw text and from every string of its JSON (a server may
        send the key JSON-escaped, which a raw replacement would miss): re-serialised when it is JSON."""
        text = self.scrub(text)
        try:
            d = json.loads(text)
        except ValueError:
            return text
        clean = _scrub_json(d, self.scrub)
        return text if clean == d else self.scrub(json.dumps(clean, ensure_ascii=False))

    def count(self, what: str, n: int = 1) -> None:
        with self._lock:
            self.stats[what] += n

    # -- circuit breaker --------------------------------------------------------------------------
    def succeeded(self) -> None:
        """A call gave a usable answer: the breaker's count starts again."""
        with self._lock:
            self._failed_in_a_row = 0

    def failed(self, why: str) -> None:
        """A call failed (the item fails); the ``max_consecutive_failures``-th in a row raises EndpointDown."""
        with self._lock:
            self._failed_in_a_row += 1
            self._last_failure = why
            n = self._failed_in_a_row
        limit = self.cfg.max_consecutive_failures
        if limit and n >= limit:
            where = f"; its replies are kept in {self.cache.root}" if self.cache is not None else ""
            raise EndpointDown(f"{self.cfg.endpoint.base_url}: {n} calls in a row failed (max_consecutive_failures={limit}; "
                               f"last: {why[:300]}); stopping{where}, finished work is kept: rerun to resume")

    def check_endpoint(self) -> None:
        """Before a job: refuse an endpoint that cannot be reached, refuses the key, or does not list the model.

        Asks ``GET <base_url>/models`` once (``timeout_s``). A server that does not implement the listing
        (404, 405, 501) or fails it (5xx) is let through with a log line: its chat route may still work, and
        the retries and the circuit breaker bound what happens next."""
        o, c = self._openai, self.cfg
        try:
            ids = [m.id for m in self._client.models.list()]
        except o.APIStatusError as e:
            if e.status_code in (401, 403):
                raise EndpointError(f"{c.endpoint.base_url}: HTTP {e.status_code}: the endpoint refused the key in "
                                    f"{c.endpoint.api_key_env} ({self.scrub(e.message)[:200]})") from None
            log.info("%s: GET /models answered HTTP %d; the model %r is not checked before the job",
                     c.endpoint.base_url, e.status_code, c.model)
            return
        except o.APITimeoutError:
            raise EndpointError(f"{c.endpoint.base_url}: no answer within {c.endpoint.timeout_s} s to GET /models (is the server up?)") from None
        except o.APIConnectionError as e:
            raise EndpointError(f"{c.endpoint.base_url}: cannot connect ({self.scrub(e)[:200]}); is the server up at this "
                                "URL?") from None
        if c.model not in ids:
            raise AdmemoError(f"{c.endpoint.base_url}: does not serve model {c.model!r} (it lists {sorted(ids)[:20]})")

    # -- sending ----------------------------------------------------------------------------------
    def post(self, body: dict) -> str:
        """The reply body text of one request, with the retries of the module docstring."""
        o, c = self._openai, self.cfg
        extra = {k: v for k, v in body.items() if k not in ("model", "messages")}
        for attempt in range(c.endpoint.max_retries + 1):
            hint = None
            try:
                with self._sem:
                    self.count("requests")
                    r = self._client.chat.completions.with_raw_response.create(
                        model=body["model"], messages=body["messages"], extra_body=extra)
                return r.http_response.text
            except o.APIStatusError as e:
                if e.status_code != 429 and e.status_code < 500:
                    self.count("failures")
                    raise EndpointError(f"{c.endpoint.base_url}: HTTP {e.status_code}: {self.scrub(e.message)[:300]}") from None
                why, hint = f"HTTP {e.status_code}", _retry_after_s(e.response.headers)
                if hint is not None and hint > c.max_retry_after_s:
                    self.count("failures")
                    raise EndpointError(f"{c.endpoint.base_url}: {why} asking to retry after {hint:g} s, longer than "
                                        f"max_retry_after_s ({c.max_retry_after_s:g} s); this request fails") from None
            except o.APITimeoutError:
                why = f"timeout after {c.endpoint.timeout_s} s"
            except o.APIConnectionError as e:
                why = f"connection error ({self.scrub(e)[:200]})"
            if attempt == c.endpoint.max_retries:
                self.count("failures")
                raise EndpointError(f"{c.endpoint.base_url}: {why}, still failing after {c.endpoint.max_retries} retries") from None
            self.count("retries")
            wait = hint if hint is not None else min(c.endpoint.max_backoff_s, c.endpoint.backoff_s * 2 ** attempt)
            log.info("%s: %s; retry %d/%d in %.2f s", c.endpoint.base_url, why, attempt + 1, c.endpoint.max_retries, wait)
            time.sleep(wait)
        raise AssertionError("unreachable")

    def complete(self, body: dict, label: str = "", judged: bool = False) -> Completion:
        """The completion of ``body``: from the cache if there, else sent (and cached if well formed).

        Raises EndpointError (endpoint unusable) or MalformedReply (counted in ``stats["malformed"]``,
        not cached; its message is scrubbed of the key); either counts towards the circuit breaker, which
        raises EndpointDown instead once it trips. ``judged``: the caller decides whether the content is
        usable and tells the breaker (:meth:`succeeded` / :meth:`failed`); else a well-formed reply counts
        as a success."""
        key = self.key(body)
        reply = self.cache.get(key) if self.cache is not None else None
        cached = reply is not None
        if cached:
            self.count("cache_hits")
        else:
            try:
                reply = self.scrub_reply(self.post(body))
            except EndpointError as e:
                self.failed(str(e))
                raise
        try:
            content, usage, finish = parse_reply(reply)
        except MalformedReply as e:
            self.count("malformed")
            err = MalformedReply(f"{self.cfg.endpoint.base_url} ({label or 'request'}): malformed reply: {self.scrub(e)}")
            err.reply = reply[:2000]
            if not judged:
                self.failed(str(err))
            raise err from None
        if not judged:
            self.succeeded()
        if usage is None:
            self.count("no_usage")
        self.accounting.record(usage or Usage(), cached, label)
        if self.cache is not None and not cached:
            self.cache.put(key, reply, self.cfg.model)
        return Completion(content, usage or Usage(), cached, key, finish)

    def map(self, fn: Callable, items: list) -> list:
        """``[fn(x) for x in items]`` on ``concurrency`` threads, in order (the first exception propagates)."""
        if len(items) <= 1 or self.cfg.endpoint.concurrency <= 1:
            return [fn(x) for x in items]
        with ThreadPoolExecutor(self.cfg.endpoint.concurrency) as ex:
            return list(ex.map(fn, items))

    def log_summary(self, who: str = "vlm") -> None:
        for line in self.accounting.lines(who):
            log.info(line)
        if self.stats["retries"] or self.stats["malformed"]:
            log.info("%s: %d retries, %d malformed replies", who, self.stats["retries"], self.stats["malformed"])


def _scrub_json(v, scrub):
    if isinstance(v, str):
        return scrub(v)
    if isinstance(v, list):
        return [_scrub_json(x, scrub) for x in v]
    if isinstance(v, dict):
        return {scrub(k): _scrub_json(x, scrub) for k, x in v.items()}
    return v


def _retry_after_s(headers) -> float | None:
    """Seconds from ``retry-after-ms`` or ``retry-after`` (a number; HTTP dates are ignored)."""
    for name, scale in (("retry-after-ms", 1e-3), ("retry-after", 1.0)):
        v = headers.get(name) if headers is not None else None
        try:
            if v is not None and float(v) >= 0:
                return float(v) * scale
        except ValueError:
            continue
    return None
