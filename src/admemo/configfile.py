"""Run configs as typed JSON: write a config dataclass, read it back as the same dataclass.

``config_to_dict`` writes plain JSON types (Path -> str, tuple -> list, nested dataclasses -> dicts, an enum
member -> its value, ``tyro.MISSING`` is refused); ``config_from_dict`` rebuilds the dataclass from its field types
(str -> Path, list -> tuple, dict -> nested dataclass, value -> enum member, Literal values checked), so
``config_from_dict(type(c), json.loads(json.dumps(config_to_dict(c)))) == c``. Unknown keys,
wrong types and Literal values outside their choices are errors naming the key (and the file).
The CLI's ``--config PATH`` loads a saved run config as the defaults; flags override it.

Config blocks (:mod:`admemo.blocks`) are written nested (``"optim": {"lr": ...}``). A config written while it held
those fields itself (``"lr": ...`` at the top) reads too: each such key goes into its block, and a key the config
class renamed on the way (its ``former_field_names``, old -> new) is read under its new name; a key given both flat
and inside its block is an error naming it. A block's fields missing from the file keep the config's default of
that block (not the block class's).
"""

from __future__ import annotations

import dataclasses
import enum
import json
import os
import types
import typing
from pathlib import Path

from admemo import blocks
from admemo.errors import AdmemoError


def config_to_dict(cfg) -> dict:
    """A config dataclass as a dict of plain JSON values."""
    return {f.name: _to_json(getattr(cfg, f.name), f"{type(cfg).__name__}.{f.name}") for f in dataclasses.fields(cfg)}


def _to_json(v, where: str):
    if dataclasses.is_dataclass(v) and not isinstance(v, type):
        return config_to_dict(v)
    if isinstance(v, Path):
        return str(v)
    if isinstance(v, enum.Enum):
        return _to_json(v.value, where)
    if isinstance(v, (list, tuple)):
        return [_to_json(x, where) for x in v]
    if isinstance(v, dict):
        return {str(k): _to_json(x, where) for k, x in v.items()}
    if v is None or isinstance(v, (bool, int, float, str)):
        return v
    raise AdmemoError(f"{where}: {type(v).__name__} value {v!r} has no JSON form")


def save_config(path: Path, cfg, **extra) -> Path:
    """Write ``cfg`` (plus ``extra`` top-level keys such as ``"command"``) atomically as JSON."""
    path = Path(path)
    d = {"config": config_to_dict(cfg), "config_class": f"{type(cfg).__module__}:{type(cfg).__qualname__}", **extra}
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(d, indent=2))
    os.replace(tmp, path)
    return path


def load_config(cls, path: Path):
    """Read a config written by :func:`save_config` (or a bare dict of fields) as a ``cls`` (a file saved under one of
    ``cls.former_class_names``, where the class lived before, reads too)."""
    path = Path(path)
    try:
        d = json.loads(path.read_text())
    except FileNotFoundError as e:
        raise AdmemoError(f"--config {path}: no such file") from e
    except (OSError, ValueError) as e:
        raise AdmemoError(f"--config {path}: not a readable JSON file ({e})") from e
    if isinstance(d, dict) and isinstance(d.get("config"), dict):
        saved = d.get("config_class")
        mine = f"{cls.__module__}:{cls.__qualname__}"
        if saved is not None and saved != mine and saved not in getattr(cls, "former_class_names", ()):
            raise AdmemoError(f"--config {path}: is a {saved} config, this command takes {mine}")
        d = d["config"]
    if not isinstance(d, dict):
        raise AdmemoError(f"--config {path}: expected a JSON object of {cls.__name__} fields")
    return config_from_dict(cls, d, str(path))


def config_from_dict(cls, d: dict, where: str = "config"):
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    d = _nest_flat_keys(cls, d, where)
    unknown = sorted(set(d) - set(fields))
    if unknown:
        raise AdmemoError(f"{where}: unknown {cls.__name__} keys {unknown}")
    for name in set(blocks.leaf_names(cls).values()) - {None}:
        default = blocks._default(cls, name)
        if default is not None and isinstance(d.get(name), dict):  # the block's missing fields: the config's default
            d = {**d, name: {**config_to_dict(default), **d[name]}}
    kw = {k: _from_json(v, hints[k], f"{where}: {k}") for k, v in d.items()}
    try:
        return cls(**kw)
    except TypeError as e:
        raise AdmemoError(f"{where}: {e}") from e


def _nest_flat_keys(cls, d: dict, where: str) -> dict:
    """``d`` with the keys of block fields written flat (a config saved before the blocks) moved into their block's
    dict, renamed keys (``cls.former_field_names``) under their new names."""
    renamed = getattr(cls, "former_field_names", {})
    d = {renamed.get(k, k): v for k, v in d.items()}
    names, own = blocks.leaf_names(cls), {f.name for f in dataclasses.fields(cls)}
    flat = {k: v for k, v in d.items() if k not in own and names.get(k) is not None}
    if not flat:
        return d
    out = {k: v for k, v in d.items() if k not in flat}
    for k, v in flat.items():
        b = names[k]
        if not isinstance(out.get(b, {}), dict) or k in out.get(b, {}):
            raise AdmemoError(f"{where}: {k!r} is given twice: at the top and inside {b!r}")
        out[b] = {**out.get(b, {}), k: v}
    return out


def _from_json(v, tp, where: str):
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if origin is typing.Annotated:
        return _from_json(v, args[0], where)
    if origin in (typing.Union, types.UnionType):
        if v is None and type(None) in args:
            return None
        errors = []
        for a in (a for a in args if a is not type(None)):
            try:
                return _from_json(v, a, where)
            except AdmemoError as e:
                errors.append(str(e))
        raise AdmemoError(errors[0] if len(errors) == 1 else f"{where}: {v!r} matches none of {tp}")
    if origin is typing.Literal:
        if v not in args:
            raise AdmemoError(f"{where}: {v!r} is not one of {[a.value if isinstance(a, enum.Enum) else a for a in args]}")
        return args[list(args).index(v)]  # the choice itself (an enum member for its value)
    if tp is typing.Any or tp is object:
        return v
    if isinstance(tp, type) and issubclass(tp, enum.Enum):
        try:
            return tp(v)
        except ValueError:
            raise AdmemoError(f"{where}: {v!r} is not one of {[m.value for m in tp]}") from None
    if dataclasses.is_dataclass(tp):
        if not isinstance(v, dict):
            raise AdmemoError(f"{where}: expected an object of {tp.__name__} fields, got {v!r}")
        return config_from_dict(tp, v, where)
    if tp is Path or (isinstance(tp, type) and issubclass(tp, os.PathLike)):
        if not isinstance(v, str):
            raise AdmemoError(f"{where}: expected a path string, got {v!r}")
        return Path(v)
    if origin is tuple or tp is tuple:
        if not isinstance(v, list):
            raise AdmemoError(f"{where}: expected a list, got {v!r}")
        if args and args[-1] is not Ellipsis and len(args) != len(v):
            raise AdmemoError(f"{where}: expected {len(args)} values, got {len(v)}")
        item = (lambda i: args[0]) if args and args[-1] is Ellipsis else (lambda i: args[i] if args else typing.Any)
        return tuple(_from_json(x, item(i), where) for i, x in enumerate(v))
    if origin is list or tp is list:
        if not isinstance(v, list):
            raise AdmemoError(f"{where}: expected a list, got {v!r}")
        return [_from_json(x, args[0] if args else typing.Any, where) for x in v]
    if origin is dict or tp is dict:
        if not isinstance(v, dict):
            raise AdmemoError(f"{where}: expected an object, got {v!r}")
        return {k: _from_json(x, args[1] if args else typing.Any, where) for k, x in v.items()}
    if tp is bool:
        if not isinstance(v, bool):
            raise AdmemoError(f"{where}: expected true/false, got {v!r}")
        return v
    if tp is int:
        if isinstance(v, bool) or not isinstance(v, int):
            raise AdmemoError(f"{where}: expected an integer, got {v!r}")
        return v
    if tp is float:
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise AdmemoError(f"{where}: expected a number, got {v!r}")
        return float(v)
    if tp is str:
        if not isinstance(v, str):
            raise AdmemoError(f"{where}: expected a string, got {v!r}")
        return v
    raise AdmemoError(f"{where}: cannot read a {tp} from JSON")
