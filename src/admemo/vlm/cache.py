"""Disk cache of chat-completion replies: ``<dir>/<sha256>.json``, one file per request.

The key is the SHA-256 of the JSON (sorted keys) of ``{"base_url", "body"}``: the endpoint and the
whole request body (model, messages with their images, response_format / JSON schema, sampling
params, seed); it is the key the portability answerer has always used, so its caches stay valid. The API key is not part of the request body and so neither of the key nor of the file; the
reply text is scrubbed of it anyway before writing. The endpoint URL is part of the key (two servers
may serve different weights under one model name): a server moved to another port re-requests.

Writes are atomic (temporary file + ``os.replace``), so a process killed mid-write leaves either
no file or a whole one; an unreadable file is a miss (logged), never an error.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import threading
from pathlib import Path

log = logging.getLogger(__name__)

CACHE_VERSION = 1
"""Written into each file; files without it (the first answerer caches) read the same."""


def request_key(base_url: str, body: dict) -> str:
    """SHA-256 hex of the request (the endpoint as given, and the body)."""
    return hashlib.sha256(json.dumps({"base_url": base_url, "body": body}, sort_keys=True).encode()).hexdigest()


class RequestCache:
    """Replies by request key under ``root`` (created here)."""

    def __init__(self, root: str | Path):
        self.root = Path(root)
        self.root.mkdir(parents=True, exist_ok=True)

    def path(self, key: str) -> Path:
        return self.root / f"{key}.json"

    def get(self, key: str) -> str | None:
        """The cached reply body text, or None."""
        p = self.path(key)
        try:
            return json.loads(p.read_text())["reply"]
        except FileNotFoundError:
            return None
        except (OSError, ValueError, KeyError, TypeError) as e:
            log.warning("cache file %s is unreadable (%s): asking the endpoint again", p, type(e).__name__)
            return None

    def put(self, key: str, reply: str, model: str) -> None:
        p = self.path(key)
        tmp = p.with_name(f"{p.name}.{os.getpid()}.{threading.get_ident()}.tmp")
        tmp.write_text(json.dumps({"v": CACHE_VERSION, "model": model, "reply": reply}))
        os.replace(tmp, p)

    def __len__(self) -> int:
        return sum(1 for _ in self.root.glob("*.json")) if self.root.exists() else 0
