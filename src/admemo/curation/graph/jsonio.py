"""Typed stage records <-> JSON, their JSON Schemas, and a small schema checker.

Every stage record is a frozen dataclass whose fields are ``str``, ``int``, ``float``, ``bool``,
``bytes`` (PNG images; JSON keeps only ``{"sha1", "n_bytes"}``), ``X | None``, ``tuple[X, ...]`` or
another record. A field may carry ``metadata={"enum": VOCAB}`` (a closed vocabulary).

- :func:`to_dict` / :func:`from_dict`: record <-> plain JSON-ready dict (tuples become lists).
- :func:`json_schema`: the record's JSON Schema, in the subset that OpenAI's strict structured outputs
  accept (every property required, ``additionalProperties: false``, nullable as ``["t", "null"]``);
  :func:`response_format` wraps it as an OpenAI ``response_format``.
- :func:`check`: validates an instance against such a schema: :func:`admemo.vlm.structured.schema_errors`
  (the subset these schemas use; ``jsonschema`` is not a dependency).
"""

from __future__ import annotations

import dataclasses
import hashlib
import types
import typing
from functools import lru_cache


@lru_cache(maxsize=None)
def _hints(cls) -> dict:
    return typing.get_type_hints(cls)


def _unwrap_optional(tp):
    if typing.get_origin(tp) in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        if len(args) == 1 and len(typing.get_args(tp)) == 2:
            return args[0], True
    return tp, False


def _enc(v, tp):
    tp, _ = _unwrap_optional(tp)
    if v is None:
        return None
    if dataclasses.is_dataclass(tp):
        return to_dict(v)
    if tp is bytes:
        return {"sha1": hashlib.sha1(v).hexdigest(), "n_bytes": len(v)}
    if typing.get_origin(tp) is tuple:
        (inner, _dots) = typing.get_args(tp)
        return [_enc(x, inner) for x in v]
    if tp is float:
        return float(v)
    if tp is int:
        return int(v)
    return v


def to_dict(obj) -> dict:
    """Record -> JSON-ready dict (field order kept)."""
    hints = _hints(type(obj))
    return {f.name: _enc(getattr(obj, f.name), hints[f.name]) for f in dataclasses.fields(obj)}


def _dec(v, tp, where: str):
    tp, nullable = _unwrap_optional(tp)
    if v is None:
        if not nullable:
            raise ValueError(f"{where}: null for a non-nullable field")
        return None
    if dataclasses.is_dataclass(tp):
        return from_dict(tp, v, where)
    if tp is bytes:
        return b""  # images are not stored, only their hash
    if typing.get_origin(tp) is tuple:
        inner = typing.get_args(tp)[0]
        return tuple(_dec(x, inner, f"{where}[{i}]") for i, x in enumerate(v))
    if tp is float:
        return float(v)
    return v


def from_dict(cls, d: dict, where: str = "$"):
    """JSON dict -> record of ``cls``; ValueError naming the path of a missing field."""
    if not isinstance(d, dict):
        raise ValueError(f"{where}: expected an object for {cls.__name__}, got {type(d).__name__}")
    hints, kw = _hints(cls), {}
    for f in dataclasses.fields(cls):
        if f.name not in d:
            if f.default is not dataclasses.MISSING or f.default_factory is not dataclasses.MISSING:
                continue
            raise ValueError(f"{where}: {cls.__name__} is missing field {f.name!r}")
        kw[f.name] = _dec(d[f.name], hints[f.name], f"{where}.{f.name}")
    return cls(**kw)


_PRIM = {str: "string", int: "integer", float: "number", bool: "boolean"}


def _schema_of(tp, meta) -> dict:
    tp, nullable = _unwrap_optional(tp)
    if dataclasses.is_dataclass(tp):
        s = json_schema(tp)
    elif tp is bytes:
        s = {"type": "object", "properties": {"sha1": {"type": "string"}, "n_bytes": {"type": "integer"}},
             "required": ["sha1", "n_bytes"], "additionalProperties": False}
    elif typing.get_origin(tp) is tuple:
        s = {"type": "array", "items": _schema_of(typing.get_args(tp)[0], meta)}
        meta = {}
    else:
        s = {"type": _PRIM[tp]}
    if meta.get("enum"):
        s["enum"] = list(meta["enum"]) + ([None] if nullable else [])
    if nullable:
        s = dict(s, type=[s["type"], "null"]) if "type" in s else {"anyOf": [s, {"type": "null"}]}
    return s


def json_schema(cls) -> dict:
    """JSON Schema (draft 2020-12 subset, OpenAI strict-mode compatible) of a record class."""
    hints = _hints(cls)
    props = {f.name: _schema_of(hints[f.name], dict(f.metadata)) for f in dataclasses.fields(cls)}
    doc = " ".join((cls.__doc__ or "").split())
    doc = "" if doc.startswith(cls.__name__ + "(") else doc  # dataclass's generated signature
    return {"type": "object", "title": cls.__name__, "description": doc, "properties": props,
            "required": list(props), "additionalProperties": False}


def response_format(cls) -> dict:
    """``response_format`` argument of an OpenAI chat completion that asks for a ``cls`` record."""
    return {"type": "json_schema", "json_schema": {"name": cls.__name__, "schema": json_schema(cls), "strict": True}}


from admemo.vlm.structured import schema_errors as check  # noqa: E402  (the one JSON-schema checker)
