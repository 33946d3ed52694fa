"""Logging for the library and the CLI, and an end-of-job summary.

Library code logs through ``logging.getLogger("admemo.<module>")`` and never configures handlers;
the CLI calls :func:`setup_logging` once. Progress bars (tqdm) stay on stderr beside the log.

>>> s = JobSummary("data allway")
>>> s.wrote("sft split", "data/allway/sft.parquet", 600)
>>> s.skip("no_cowait", 3)
>>> s.lines()[0]
'data allway: wrote sft split: 600 -> data/allway/sft.parquet'
"""

from __future__ import annotations

import logging
import os
import sys
from collections import Counter
from pathlib import Path

LOGGER_NAME = "admemo"
DEBUG_ENV = "ADMEMO_DEBUG"
"""``ADMEMO_DEBUG=1`` turns on debug logging (and tracebacks in the CLI) like ``--debug``."""


def debug_requested(debug: bool = False) -> bool:
    """True if ``debug`` or the ``ADMEMO_DEBUG`` environment variable is set (not "", "0", "false")."""
    return bool(debug) or os.environ.get(DEBUG_ENV, "").strip().lower() not in ("", "0", "false", "no")


def setup_logging(debug: bool = False) -> logging.Logger:
    """Send ``admemo.*`` logs to stderr: INFO and up as ``message`` lines, or DEBUG with names and times.

    Idempotent (a second call replaces the handler). Returns the ``admemo`` logger.
    """
    debug = debug_requested(debug)
    log = logging.getLogger(LOGGER_NAME)
    for h in list(log.handlers):
        if getattr(h, "_admemo", False):
            log.removeHandler(h)
    h = logging.StreamHandler(sys.stderr)
    h._admemo = True  # type: ignore[attr-defined]
    h.setFormatter(logging.Formatter("%(asctime)s %(name)s %(levelname)s: %(message)s" if debug else "%(message)s"))
    log.addHandler(h)
    log.setLevel(logging.DEBUG if debug else logging.INFO)
    log.propagate = False
    return log


class JobSummary:
    """What a job wrote (where, how many), tried and skipped (by reason); logged once at the end."""

    def __init__(self, job: str):
        self.job = job
        self.written: list[tuple[str, str, int | None]] = []
        self.skipped: Counter = Counter()
        self.tried: int | str = 0
        """What was tried (a count, or a phrase such as "120 scenarios in 3 shards")."""

    def wrote(self, what: str, path: str | os.PathLike, n: int | None = None) -> None:
        self.written.append((what, str(Path(path)), n))

    def skip(self, reason: str, n: int = 1) -> None:
        self.skipped[reason] += n

    def lines(self) -> list[str]:
        out = [f"{self.job}: wrote {w}" + (f": {n}" if n is not None else "") + f" -> {p}" for w, p, n in self.written]
        if self.tried:
            out.append(f"{self.job}: tried {self.tried}")
        total = sum(self.skipped.values())
        if total:
            by = ", ".join(f"{r} {n}" for r, n in sorted(self.skipped.items(), key=lambda x: (-x[1], x[0])))
            out.append(f"{self.job}: skipped {total} ({by})")
        else:
            out.append(f"{self.job}: skipped 0")
        return out

    def log(self, logger: logging.Logger | None = None) -> None:
        logger = logger or logging.getLogger(LOGGER_NAME)
        for line in self.lines():
            logger.info(line)
