"""Config blocks: the fields several configs share, each defined once with its docstring and range checks.

A config holds a block as a nested field with its own defaults (``optim: Optim = field(default_factory=lambda:
Optim(lr=2e-3))``) and reads it as ``cfg.optim.lr``. The blocks:

- :class:`Optim`: AdamW's learning rate, weight decay and gradient clip (the trainers);
- :class:`Schedule`: the linear warm-up and cosine floor of a learning-rate schedule;
- :class:`Sampling`: temperature, top-p and token budget of generation;
- :class:`Endpoint`: an OpenAI-compatible endpoint (URL, key variable, concurrency, timeout, retries);
- :class:`RunIO`: the dataset read, the run directory written, the seed, the clip limit and what to do with an
  invalid clip.

On the command line a block's fields are the config's own flags, without a prefix (``--lr``, ``--seed``,
``--temperature``): a config never holds two fields of one name, blocks included (:func:`leaf_names` refuses it).
Code that knows a config by its flat field names (the reproduction's overrides, a config file written before
the blocks) goes through :func:`build` / :func:`replace`, which route each name into its block and refuse a name
the config does not have or one given twice (flat and inside its block). :func:`leaves` is the inverse: the
config's fields with each block's fields in place of the block.

A failed range check names the block (``Optim.lr must be > 0, got 0``); the CLI names the flag (``--lr``).
"""

from __future__ import annotations

import dataclasses
import functools
import typing
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import tyro

from admemo import checks
from admemo.defaults import MAX_NEW_TOKENS, TEMPERATURE, TOP_P
from admemo.errors import AdmemoError


class Block:
    """Base class of the config blocks (a config field holding one is routed by :func:`build`)."""


_FLAT = tyro.conf.configure(tyro.conf.OmitArgPrefixes)  # a block's fields are the command's flags, unprefixed


@_FLAT
@dataclass
class Optim(Block):
    """AdamW: peak learning rate, weight decay and gradient-norm clip."""

    lr: float
    """Peak learning rate (AdamW)."""
    weight_decay: float = 0.01
    """AdamW weight decay."""
    grad_clip: float = 1.0
    """Gradient-norm clip."""

    def __post_init__(self):
        checks.positive(self, "lr", "grad_clip")
        checks.at_least(self, 0, "weight_decay")


@_FLAT
@dataclass
class Schedule(Block):
    """Learning-rate schedule: linear warm-up, then cosine down to a floor (transformers')."""

    warmup_steps: int
    """Linear warm-up steps of the cosine schedule."""
    min_lr_factor: float
    """The cosine schedule ends at this fraction of the peak learning rate(s)."""

    def __post_init__(self):
        checks.at_least(self, 0, "warmup_steps")
        checks.unit_closed(self, "min_lr_factor")


@_FLAT
@dataclass
class Sampling(Block):
    """Decoding of generated responses: temperature, nucleus threshold, token budget."""

    temperature: float = TEMPERATURE
    """Sampling temperature (0 = greedy)."""
    top_p: float = TOP_P
    """Nucleus (top-p) threshold, in (0, 1]."""
    max_new_tokens: int = MAX_NEW_TOKENS
    """Most tokens per generated response."""

    def __post_init__(self):
        checks.at_least(self, 0, "temperature")
        checks.unit_open_closed(self, "top_p")
        checks.at_least(self, 1, "max_new_tokens")


@_FLAT
@dataclass(frozen=True)
class Endpoint(Block):
    """An OpenAI-compatible endpoint: where, which key, how many requests at once, how long to wait, how to retry."""

    base_url: str | None = None
    """OpenAI-compatible endpoint URL (``http://host:port/v1``)."""
    api_key_env: str = "OPENAI_API_KEY"
    """Environment variable holding the API key (the key itself never appears in a config or a log)."""
    concurrency: int = 4
    """Requests in flight at once."""
    timeout_s: float = 60.0
    """Seconds one request may take."""
    max_retries: int = 3
    """Retries of a request after 429, 5xx, a timeout or a connection error."""
    backoff_s: float = 1.0
    """First wait before a retry, s (doubling each time)."""
    max_backoff_s: float = 30.0
    """Longest wait between retries when the server gives no Retry-After, s."""

    def __post_init__(self):
        checks.positive(self, "timeout_s")
        checks.at_least(self, 1, "concurrency")
        checks.at_least(self, 0, "max_retries", "backoff_s", "max_backoff_s")


@_FLAT
@dataclass
class RunIO(Block):
    """What a run reads and writes: dataset directory, output directory, seed, clip limit, invalid clips."""

    data: Path = Path("data/allway")
    """Dataset directory (the splits it reads: the command's description)."""
    out: Path | None = None
    """Output directory (what it holds: the command's description)."""
    seed: int = 0
    """Seed of the run's randomness (model init, data order, sampling)."""
    max_clips: int | None = None
    """Use only the first N clips of the split read (default: all)."""
    skip_invalid: bool = False
    """Skip invalid clips (counted, reasons listed at the end) instead of refusing the file."""

    def __post_init__(self):
        checks.at_least(self, 1, "max_clips")
        checks.seeds(self, "seed")
        checks.out_dir(self, "out")


@functools.cache
def _block_fields(cls) -> dict[str, type]:
    """The fields of config class ``cls`` that hold a block: name -> block class."""
    hints = typing.get_type_hints(cls)
    return {f.name: hints[f.name] for f in dataclasses.fields(cls)
            if isinstance(hints.get(f.name), type) and issubclass(hints[f.name], Block)}


@functools.cache
def leaf_names(cls) -> dict[str, str | None]:
    """Flat field name -> the block field holding it (None: a field of ``cls`` itself). AdmemoError if two fields
    share a name (they would share a flag)."""
    blocks = _block_fields(cls)
    names: dict[str, str | None] = {}
    for f in dataclasses.fields(cls):
        for leaf in ([g.name for g in dataclasses.fields(blocks[f.name])] if f.name in blocks else [f.name]):
            if leaf in names:
                raise AdmemoError(f"{cls.__name__}: field {leaf!r} is held twice ({names[leaf] or 'itself'} and "
                                  f"{f.name if f.name in blocks else 'itself'})")
            names[leaf] = f.name if f.name in blocks else None
    return names


def leaves(cfg) -> dict[str, Any]:
    """The config's fields by flat name, each block's fields in place of the block."""
    out = {}
    for f in dataclasses.fields(cfg):
        v = getattr(cfg, f.name)
        out.update({g.name: getattr(v, g.name) for g in dataclasses.fields(v)} if isinstance(v, Block) else {f.name: v})
    return out


def route(cls, flat: dict[str, Any], where: str = "") -> dict[str, Any]:
    """Flat field names of ``cls`` grouped by block: ``{"lr": 1e-3, "epochs": 2}`` -> ``{"optim": {"lr": 1e-3},
    "epochs": 2}``. A block field given whole (``optim=Optim(...)``) passes as it is. AdmemoError for a name
    ``cls`` does not have, or a block given whole and by one of its fields too."""
    names, blocks = leaf_names(cls), _block_fields(cls)
    where = where or cls.__name__
    unknown = sorted(k for k in flat if k not in names and k not in blocks)
    if unknown:
        raise AdmemoError(f"{where}: {unknown} are not fields of {cls.__name__} (known: {sorted(names)})")
    out: dict[str, Any] = {k: v for k, v in flat.items() if k in blocks or names[k] is None}
    for k, v in flat.items():
        b = names.get(k)
        if b is None:
            continue
        if b in flat:
            raise AdmemoError(f"{where}: {k!r} is given twice: on its own and inside {b!r}")
        out.setdefault(b, {})[k] = v
    return out


def build(cls, **flat):
    """``cls(...)`` from flat field names, each block's fields over the block's default of ``cls``
    (``build(SFTConfig, lr=1e-3, epochs=2.0)``; a block without a default is made of the fields given)."""
    kw = route(cls, flat)
    for name, kind in _block_fields(cls).items():
        if isinstance(kw.get(name), dict):
            base = _default(cls, name)
            kw[name] = kind(**kw[name]) if base is None else dataclasses.replace(base, **kw[name])
    return cls(**kw)


def replace(cfg, **flat):
    """``dataclasses.replace`` by flat field names: a copy of ``cfg`` with these fields set, blocks included."""
    kw = route(type(cfg), flat)
    for name in _block_fields(type(cfg)):
        if isinstance(kw.get(name), dict):
            kw[name] = dataclasses.replace(getattr(cfg, name), **kw[name])
    return dataclasses.replace(cfg, **kw)


def _default(cls, name: str):
    """The block field ``name``'s default of ``cls`` (None if it has none)."""
    f = next(f for f in dataclasses.fields(cls) if f.name == name)
    if f.default_factory is not dataclasses.MISSING:
        return f.default_factory()
    return None if f.default is dataclasses.MISSING else f.default
