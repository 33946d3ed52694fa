"""Range checks of config fields, run in the configs' ``__post_init__`` (CLI flags and Python alike).

Each failure is an :class:`~admemo.errors.AdmemoError` with a one-line message naming the flag, the
rule and the value given, e.g. ``--batch-size must be >= 1, got 0``. ``None`` (an unset optional
field) always passes.
"""

from __future__ import annotations

import math

from admemo.errors import AdmemoError


def _flag(name: str) -> str:
    return "--" + name.replace("_", "-")


def fail(name: str, rule: str, value) -> None:
    raise AdmemoError(f"{_flag(name)} must be {rule}, got {value!r}")


def _num(cfg, name):
    v = getattr(cfg, name)
    if v is not None and (isinstance(v, bool) or not isinstance(v, (int, float)) or math.isnan(v)):
        fail(name, "a number", v)
    return v


def at_least(cfg, lo, *names: str) -> None:
    """Each field is None or >= lo."""
    for n in names:
        v = _num(cfg, n)
        if v is not None and v < lo:
            fail(n, f">= {lo}", v)


def positive(cfg, *names: str) -> None:
    """Each field is None or > 0."""
    for n in names:
        v = _num(cfg, n)
        if v is not None and not v > 0:
            fail(n, "> 0", v)


def unit_open_closed(cfg, *names: str) -> None:
    """Each field is None or in (0, 1] (top-p, fractions)."""
    for n in names:
        v = _num(cfg, n)
        if v is not None and not 0 < v <= 1:
            fail(n, "in (0, 1]", v)


def unit_closed(cfg, *names: str) -> None:
    """Each field is None or in [0, 1]."""
    for n in names:
        v = _num(cfg, n)
        if v is not None and not 0 <= v <= 1:
            fail(n, "in [0, 1]", v)
