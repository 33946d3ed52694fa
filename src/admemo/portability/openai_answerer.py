"""The ``openai`` answerer: any OpenAI-compatible chat-completions endpoint (a VLM behind vLLM,
SGLang, an API), through the shared client :class:`admemo.vlm.VLMClient`.

The client does the key handling (environment variable ``api_key_env`` only, never logged, cached
or in error text), timeouts, retries with backoff, the concurrency limit, the disk cache keyed by
the request (``cache_dir/<sha256>.json``; a re-run sends 0 requests) and token/cost accounting
(:attr:`OpenAIAnswerer.client` ``.accounting``); see :mod:`admemo.vlm.client`.

- A request that still fails after the retries raises :class:`EndpointError` (the endpoint is
  unusable: stop, rather than score a run of failures).
- **Malformed replies** (not JSON, no ``choices[0].message.content`` string) are *counted*
  (``stats["malformed"]``) and give an Answer with ``error`` set (scored wrong); they are not cached.
- :meth:`answer_many` runs ``concurrency`` requests at a time (threads).

Frames are sent as PNG data URLs, one ``image_url`` part per frame, after the prompt text (``style="waymoqa"``:
before it, after an optional ``system`` message, as WaymoQA's own script sends them).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from admemo.blocks import Endpoint
from admemo.defaults import WINDOW
from admemo.portability.answerers import Answer, Answerer, answer_prompt, reply_letter
from admemo.vlm.client import EndpointError, MalformedReply, VLMClient, VLMConfig, parse_reply
from admemo.vlm.messages import system_message, user_message

__all__ = ["EndpointError", "OpenAIAnswerer", "OpenAIConfig", "png_data_url"]


@dataclass
class OpenAIConfig:
    endpoint: Endpoint
    """The OpenAI-compatible endpoint (e.g. http://localhost:8000/v1)."""
    model: str
    cache_dir: Path | None = None
    temperature: float = 0.0
    max_tokens: int = 256
    window: int = WINDOW
    price_prompt_per_mtok: float = 0.0
    """US$ per 1M prompt tokens (accounting only)."""
    price_completion_per_mtok: float = 0.0
    style: str = "admemo"
    """Prompt and reply reading (admemo.portability.answerers.STYLES)."""
    system: str | None = None
    """A system message sent first (None: none)."""

    def vlm(self) -> VLMConfig:
        """The shared client's config (no seed or top_p in the request: the answerer's cache keys stay)."""
        return VLMConfig(self.endpoint, self.model, cache_dir=self.cache_dir, temperature=self.temperature, top_p=None,
                         max_tokens=self.max_tokens,
                         price_prompt_per_mtok=self.price_prompt_per_mtok,
                         price_completion_per_mtok=self.price_completion_per_mtok)


def png_data_url(frame: np.ndarray) -> str:
    from admemo.vlm.messages import image_data_url
    return image_data_url(np.asarray(frame, np.uint8))


class OpenAIAnswerer(Answerer):
    name = "openai"

    def __init__(self, cfg: OpenAIConfig):
        self.cfg = cfg
        self.client = VLMClient(cfg.vlm())

    @property
    def stats(self):
        """requests, retries, failures, cache_hits, malformed (the client's counters)."""
        return self.client.stats

    def request_body(self, frames, memory, question, options=None) -> dict:
        f = None if frames is None else np.asarray(frames, np.uint8)
        text = answer_prompt(memory, question, options, self.cfg.window, self.cfg.style)
        msg = user_message(f, text) if self.cfg.style == "waymoqa" else user_message(text, f)
        msgs = ([system_message(self.cfg.system)] if self.cfg.system else []) + [msg]
        return {"model": self.cfg.model, "messages": msgs, "temperature": self.cfg.temperature,
                "max_tokens": self.cfg.max_tokens}

    def cache_key(self, body: dict) -> str:
        return self.client.key(body)

    @staticmethod
    def parse_reply(text: str) -> str:
        """``choices[0].message.content`` of a chat-completions reply body; ValueError when malformed."""
        try:
            return parse_reply(text)[0]
        except MalformedReply as e:
            raise ValueError(str(e)) from None

    def answer(self, frames, memory, question, options=None) -> Answer:
        try:
            content = self.client.complete(self.request_body(frames, memory, question, options), label=question[:60]).content
        except MalformedReply as e:
            return Answer(None, "", e.reply, str(e))
        if options is None:
            return Answer(None, content.strip(), content)
        letter = reply_letter(content, len(options), self.cfg.style)
        return Answer(letter, content.strip(), content, None if letter else "no option letter in the reply")

    def answer_many(self, items: list[tuple]) -> list[Answer]:
        out = self.client.map(lambda it: self.answer(*it), items)
        self.client.log_summary("openai answerer")
        return out
