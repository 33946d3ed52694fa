"""Range checks of config fields, run in the configs' ``__post_init__`` (Python and CLI alike).

A failure is a :class:`ConfigValueError` whose message uses the library's names:
``SFTConfig.window must be >= 1, got 0``. The CLI (``admemo.cli.main``) prints the same rule with its flag
name instead (``--window must be >= 1, got 0``; a nested config's field as ``--world.cruise-mps``).
``None`` (an unset optional field) always passes. Numbers must be finite unless a check says otherwise
(``inf`` epochs or learning rates make a run meaningless), and ``bool`` is not a number.

>>> from dataclasses import dataclass
>>> @dataclass
... class C:
...     window: int = 0
>>> try:
...     at_least(C(), 1, "window")
... except ConfigValueError as e:
...     print(e, "|", e.for_flags())
C.window must be >= 1, got 0 | --window must be >= 1, got 0
"""

from __future__ import annotations

import math
from pathlib import Path

from admemo.errors import AdmemoError
from admemo.limits import SEED_MAX


class ConfigValueError(AdmemoError):
    """A config field whose value makes the run meaningless.

    ``owner``: the config class name (e.g. ``SFTConfig``), ``field``, ``rule`` (``>= 1``) and ``value``.
    ``str(e)`` is the library wording; :meth:`for_flags` the CLI's (``--field`` or ``--prefix.field``)."""

    def __init__(self, owner: str, field: str, rule: str, value):
        self.owner, self.field, self.rule, self.value = owner, field, rule, value
        super().__init__(f"{owner}.{field} must be {rule}, got {value!r}" if owner else f"{field} must be {rule}, got {value!r}")

    def __reduce__(self):
        return ConfigValueError, (self.owner, self.field, self.rule, self.value)

    def for_flags(self, prefix: str = "") -> str:
        """The message with the flag's name: ``--<prefix><field>`` (underscores as dashes)."""
        flag = "--" + (prefix + self.field).replace("_", "-")
        return f"{flag} must be {self.rule}, got {self.value!r}"


def _owner(cfg) -> str:
    if cfg is None:
        return ""
    return cfg if isinstance(cfg, str) else (cfg.__name__ if isinstance(cfg, type) else type(cfg).__name__)


def fail(cfg, name: str, rule: str, value) -> None:
    """Raise the ConfigValueError of field ``name`` of ``cfg`` (a config object, its class or its name)."""
    raise ConfigValueError(_owner(cfg), name, rule, value)


def _num(cfg, name, allow_inf: bool = False):
    v = getattr(cfg, name)
    if v is None:
        return None
    if isinstance(v, bool) or not isinstance(v, (int, float)) or math.isnan(v):
        fail(cfg, name, "a number", v)
    if not allow_inf and math.isinf(v):
        fail(cfg, name, "a finite number", v)
    return v


def finite(cfg, *names: str) -> None:
    """Each field is None or a finite number."""
    for n in names:
        _num(cfg, n)


def at_least(cfg, lo, *names: str) -> None:
    """Each field is None or a finite number >= lo."""
    for n in names:
        v = _num(cfg, n)
        if v is not None and v < lo:
            fail(cfg, n, f">= {lo}", v)


def positive(cfg, *names: str) -> None:
    """Each field is None or a finite number > 0."""
    for n in names:
        v = _num(cfg, n)
        if v is not None and not v > 0:
            fail(cfg, n, "> 0", v)


def unit_open_closed(cfg, *names: str) -> None:
    """Each field is None or in (0, 1] (top-p, fractions)."""
    for n in names:
        v = _num(cfg, n)
        if v is not None and not 0 < v <= 1:
            fail(cfg, n, "in (0, 1]", v)


def unit_open(cfg, *names: str) -> None:
    """Each field is None or in (0, 1) (a PPO clip range)."""
    for n in names:
        v = _num(cfg, n)
        if v is not None and not 0 < v < 1:
            fail(cfg, n, "in (0, 1)", v)


def unit_closed(cfg, *names: str) -> None:
    """Each field is None or in [0, 1]."""
    for n in names:
        v = _num(cfg, n)
        if v is not None and not 0 <= v <= 1:
            fail(cfg, n, "in [0, 1]", v)


def seeds(cfg, *names: str) -> None:
    """Each field is None, an int, or a tuple / list of ints, in the seed range [0, SEED_MAX]."""
    for n in names:
        v = getattr(cfg, n)
        for s in (v if isinstance(v, (tuple, list)) else [v]):
            if s is None:
                continue
            if isinstance(s, bool) or not isinstance(s, int) or not 0 <= s <= SEED_MAX:
                fail(cfg, n, f"an integer in [0, {SEED_MAX}] (2**32 - 1: the seed range of numpy's and torch's RNGs)", v)


def out_dir(cfg, *names: str) -> None:
    """Each field is None or a path that is not an existing file (it names an output directory)."""
    for n in names:
        v = getattr(cfg, n)
        if v is not None and Path(v).exists() and not Path(v).is_dir():
            fail(cfg, n, "a directory (it is an existing file)", str(v))


def unit_range(cfg, name: str, lo_min: float, hi_max: float = math.inf, strict_lo: bool = False) -> None:
    """Field ``name`` is a pair (lo, hi) of finite numbers with lo_min <= lo <= hi <= hi_max (``strict_lo``:
    lo_min < lo). For (min, max) ranges of the world generators."""
    v = getattr(cfg, name)
    lo_rule = f"{lo_min} < lo" if strict_lo else f"{lo_min} <= lo"
    rule = f"a pair (lo, hi) with {lo_rule} <= hi" + (f" <= {hi_max}" if math.isfinite(hi_max) else "")
    try:
        lo, hi = (float(x) for x in v)
    except (TypeError, ValueError):
        fail(cfg, name, rule, v)
    ok = all(math.isfinite(x) for x in (lo, hi)) and (lo > lo_min if strict_lo else lo >= lo_min) and lo <= hi <= hi_max
    if not ok:
        fail(cfg, name, rule, tuple(v))


def weights(cfg, name: str, n_min: int = 1, n_max: int | None = None) -> None:
    """Field ``name`` is a vector of n_min..n_max finite weights >= 0 with a positive sum (probabilities up to
    normalisation, as the world generators use them)."""
    v = getattr(cfg, name)
    size = f"{n_min}" if n_max == n_min else f"{n_min}..{n_max if n_max is not None else 'n'}"
    rule = f"{size} finite weights >= 0 with a positive sum"
    try:
        p = [float(x) for x in v]
    except (TypeError, ValueError):
        fail(cfg, name, rule, v)
    if not n_min <= len(p) <= (n_max if n_max is not None else len(p)) or not all(math.isfinite(x) and x >= 0 for x in p) \
            or not sum(p) > 0:
        fail(cfg, name, rule, tuple(v))


def choice(cfg, name: str, kind, allowed=None) -> None:
    """Field ``name`` is None or a member of the enum ``kind`` (or its value, which is replaced by the member),
    one of ``allowed`` when given (e.g. the memory modes a trainer accepts)."""
    v = getattr(cfg, name)
    if v is None:
        return
    members = list(kind) if allowed is None else list(allowed)
    try:
        m = kind(v)
    except ValueError:
        m = None
    if m not in members:
        fail(cfg, name, "one of " + ", ".join(repr(x.value) for x in members), v)
    object.__setattr__(cfg, name, m)  # frozen configs too
