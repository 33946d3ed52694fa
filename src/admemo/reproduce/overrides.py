"""Typed override objects: the values a preset sets over one stage config's own preset.

An :class:`Overrides` subclass names the config it overrides (``config``, a ``"module:Class"`` reference resolved on
first use) and holds some of its fields: ``SFT(epochs=5.0, tiny=TINY_MODEL)`` sets two fields of
:class:`~admemo.training.sft.SFTConfig`. A name that is not a field of the config is refused when the object is made
(a typo in a preset or in ``--overrides`` fails at once, not an hour later in the stage that reads it). The names are
flat: a field of one of the config's blocks (:mod:`admemo.blocks`) by its own name (``SFT(lr=1e-3, seed=1)``); the
stages build their configs with :func:`admemo.blocks.build`, which routes each into its block.

An override object reads as a mapping of the fields it sets (``"tiny" in p.sft``, ``p.eval.get("bootstrap")``,
``{**p.sft, **init}``), compares equal to a plain dict of the same values, and prints as that dict (the presets'
``--help`` text). :meth:`Overrides.of` turns a plain dict (a JSON config, ``--overrides``) into the typed object.
"""

from __future__ import annotations

import dataclasses
import importlib
from collections.abc import Iterator, Mapping
from functools import cache
from typing import Any, ClassVar

from admemo.errors import AdmemoError


@cache
def _fields(ref: str) -> frozenset[str]:
    """The config's flat field names: its own and its blocks' (:func:`admemo.blocks.leaf_names`)."""
    from admemo.blocks import leaf_names
    module, _, name = ref.partition(":")
    return frozenset(leaf_names(getattr(importlib.import_module(module), name)))


class Overrides(Mapping[str, Any]):
    """Some fields of the config ``config`` names, over that config's preset (module docstring)."""

    config: ClassVar[str] = ""
    """``"module:Class"`` of the overridden config dataclass."""

    def __init__(self, **values: Any) -> None:
        known = _fields(self.config)
        unknown = sorted(set(values) - known)
        if unknown:
            raise AdmemoError(f"{type(self).__name__} overrides: {unknown} are not fields of "
                              f"{self.config.rpartition(':')[2]} (known: {sorted(known)})")
        self._values = dict(values)

    @classmethod
    def of(cls, value: Mapping | None):
        """``value`` as this class (a plain mapping is converted; None stays None)."""
        if value is None or type(value) is cls:
            return value
        return cls(**dict(value))

    def replace(self, **values: Any):
        """A copy with ``values`` set on top of these."""
        return type(self)(**{**self._values, **values})

    def __getitem__(self, key: str) -> Any:
        return self._values[key]

    def __iter__(self) -> Iterator[str]:
        return iter(self._values)

    def __len__(self) -> int:
        return len(self._values)

    def __eq__(self, other: object) -> bool:
        if isinstance(other, Overrides) and type(other) is not type(self):
            return False
        return isinstance(other, Mapping) and dict(self._values) == dict(other)

    __hash__ = None  # mutable values (the tiny model's sizes are a dict)

    def __repr__(self) -> str:
        return f"{type(self).__name__}(" + ", ".join(f"{k}={v!r}" for k, v in self._values.items()) + ")"

    def __str__(self) -> str:
        return str(self._values)


class SFT(Overrides):
    """:class:`~admemo.training.sft.SFTConfig` fields (the SFT rows, the perception warm-up)."""

    config = "admemo.training.sft:SFTConfig"


class RL(Overrides):
    """:class:`~admemo.training.rl.trainer.RLConfig` fields."""

    config = "admemo.training.rl.trainer:RLConfig"


class Eval(Overrides):
    """:class:`~admemo.eval.evaluate.EvalConfig` fields."""

    config = "admemo.eval.evaluate:EvalConfig"


class Pretrain(Overrides):
    """:class:`~admemo.training.pretrain.PretrainConfig` fields (the text pretraining)."""

    config = "admemo.training.pretrain:PretrainConfig"


class Learnability(Overrides):
    """:class:`~admemo.training.learnability.LearnabilityConfig` fields (the reading check)."""

    config = "admemo.training.learnability:LearnabilityConfig"


class ClosedLoop(Overrides):
    """:class:`~admemo.closedloop.evaluate.ClosedLoopConfig` fields shared by the closed-loop rows."""

    config = "admemo.closedloop.evaluate:ClosedLoopConfig"


class Portability(Overrides):
    """:class:`~admemo.portability.experiment.PortabilityConfig` fields (the Table 4 analogue)."""

    config = "admemo.portability.experiment:PortabilityConfig"


@dataclasses.dataclass(frozen=True)
class PerceptionCheck:
    """Test clips and token budget of the general-driving perception check."""

    clips: int = 30
    max_new_tokens: int = 64

    @classmethod
    def of(cls, value) -> "PerceptionCheck":
        return value if isinstance(value, cls) else cls(**dict(value))

    def __str__(self) -> str:
        return str(dataclasses.asdict(self))


def coerce(obj, kinds: Mapping[str, type]) -> None:
    """Turn the fields of the frozen dataclass ``obj`` named in ``kinds`` into their typed class (``kinds[name].of``),
    and list values of tuple fields into tuples (a preset read back from JSON)."""
    for name, kind in kinds.items():
        object.__setattr__(obj, name, kind.of(getattr(obj, name)))
    for f in dataclasses.fields(obj):
        if isinstance(getattr(obj, f.name), list):
            object.__setattr__(obj, f.name, tuple(getattr(obj, f.name)))
