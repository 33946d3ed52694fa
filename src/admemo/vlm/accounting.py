"""Token and cost accounting of VLM calls: per call and totals, billed (sent) apart from replayed (cache).

Cost is computed from user-given prices in US$ per 1M tokens (prompt and completion priced apart,
as hosted APIs bill them; a local vLLM/SGLang server costs what you say it costs, default 0). A call
answered from the disk cache sends nothing and costs 0; its tokens are counted as *replayed*, so a
re-run reports what the cache saved.

>>> acc = Accounting(Prices(prompt_per_mtok=2.0, completion_per_mtok=8.0))
>>> _ = acc.record(Usage(1000, 100), cached=False, label="clip-0/evidence")
>>> _ = acc.record(Usage(1000, 100), cached=True)
>>> t = acc.totals(); (t["requests"], t["replayed"], t["prompt_tokens"], round(t["cost_usd"], 4), round(t["saved_usd"], 4))
(1, 1, 1000, 0.0028, 0.0028)
"""

from __future__ import annotations

import threading
from dataclasses import asdict, dataclass
from pathlib import Path

from admemo.atomic import write_json


@dataclass(frozen=True)
class Usage:
    """Tokens of one completion (the reply's ``usage``; 0 where the server reports none)."""

    prompt_tokens: int = 0
    completion_tokens: int = 0

    @property
    def total_tokens(self) -> int:
        return self.prompt_tokens + self.completion_tokens

    def __add__(self, other: "Usage") -> "Usage":
        return Usage(self.prompt_tokens + other.prompt_tokens, self.completion_tokens + other.completion_tokens)

    @staticmethod
    def from_reply(reply: dict) -> "Usage | None":
        """``reply["usage"]`` of a chat-completions reply, or None when it has none."""
        u = reply.get("usage") if isinstance(reply, dict) else None
        if not isinstance(u, dict):
            return None
        try:
            return Usage(int(u.get("prompt_tokens") or 0), int(u.get("completion_tokens") or 0))
        except (TypeError, ValueError):
            return None


@dataclass(frozen=True)
class Prices:
    """US$ per 1M prompt (input) tokens and per 1M completion (output) tokens."""

    prompt_per_mtok: float = 0.0
    completion_per_mtok: float = 0.0

    def cost_usd(self, u: Usage) -> float:
        return (u.prompt_tokens * self.prompt_per_mtok + u.completion_tokens * self.completion_per_mtok) / 1e6


@dataclass(frozen=True)
class CallUsage:
    """One call: what it was for (``label``), its tokens, its cost (0 if replayed from the cache)."""

    label: str
    prompt_tokens: int
    completion_tokens: int
    cost_usd: float
    cached: bool


class Accounting:
    """Thread-safe ledger of calls (:attr:`calls`, in completion order) and their totals."""

    def __init__(self, prices: Prices = Prices()):
        self.prices = prices
        self.calls: list[CallUsage] = []
        self._lock = threading.Lock()

    def record(self, usage: Usage, cached: bool, label: str = "") -> CallUsage:
        c = CallUsage(label, usage.prompt_tokens, usage.completion_tokens,
                      0.0 if cached else self.prices.cost_usd(usage), cached)
        with self._lock:
            self.calls.append(c)
        return c

    def totals(self) -> dict:
        """requests / prompt_tokens / completion_tokens / cost_usd of the calls sent; replayed_* and
        saved_usd of those the cache answered."""
        with self._lock:
            calls = list(self.calls)
        sent = [c for c in calls if not c.cached]
        rep = [c for c in calls if c.cached]
        return {"requests": len(sent), "prompt_tokens": sum(c.prompt_tokens for c in sent),
                "completion_tokens": sum(c.completion_tokens for c in sent), "cost_usd": sum(c.cost_usd for c in sent),
                "replayed": len(rep), "replayed_prompt_tokens": sum(c.prompt_tokens for c in rep),
                "replayed_completion_tokens": sum(c.completion_tokens for c in rep),
                "saved_usd": sum(self.prices.cost_usd(Usage(c.prompt_tokens, c.completion_tokens)) for c in rep),
                "prices_usd_per_mtok": asdict(self.prices)}

    def lines(self, who: str = "vlm") -> list[str]:
        t = self.totals()
        return [f"{who}: {t['requests']} requests, {t['prompt_tokens']} prompt + {t['completion_tokens']} completion "
                f"tokens, ${t['cost_usd']:.4f}",
                f"{who}: {t['replayed']} answered from the cache ({t['replayed_prompt_tokens']} + "
                f"{t['replayed_completion_tokens']} tokens, ${t['saved_usd']:.4f} saved)"]

    def write(self, path: str | Path) -> None:
        """``{"totals": ..., "calls": [...]}`` as JSON (no request content, no key)."""
        with self._lock:
            calls = [asdict(c) for c in self.calls]
        write_json(path, {"totals": self.totals(), "calls": calls}, indent=1)
