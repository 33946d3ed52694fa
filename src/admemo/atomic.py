"""Output files written whole or not at all, and an OSError on output named with its file.

A full disk (``ENOSPC``), a missing permission or a read-only file system while writing an output must not
leave half a file that a later step reads as whole, and must say which file could not be written.
:func:`atomic_output` writes to a temporary file in the same directory, then renames it over the target
(``os.replace``: the target is the old file or the new one, never a mix); on any failure the temporary file
is removed and an OSError becomes :class:`OutputError` naming the target.

>>> with atomic_output(path) as tmp:     # doctest: +SKIP
...     fig.savefig(tmp)                 # the suffix is kept, so savefig still picks PNG

:func:`write_json` is the library's one JSON writer for output files (metrics, reports, manifests): strict JSON
(``NaN`` / ``inf`` are not JSON, so they are written as ``null``; numpy scalars and arrays as numbers and lists),
atomic like the rest; :func:`write_jsonl` the same, one object per line. A reader doing arithmetic on a value read
back takes ``null`` as "no number" explicitly: :func:`num` turns it into NaN (``math.isfinite`` / ``fmt`` then say N/A).

>>> strict_json({"acc": float("nan"), "n": np.int64(3), "ci": np.array([0.5, np.inf])})
{'acc': None, 'n': 3, 'ci': [0.5, None]}
"""

from __future__ import annotations

import contextlib
import errno
import json
import os
import math
import threading
from pathlib import Path
from typing import Iterator

import numpy as np

from admemo.errors import AdmemoError


class OutputError(AdmemoError, OSError):
    """An output file could not be written; the message names it and why (no partial file is left)."""


def why(e: OSError) -> str:
    """``out of disk space`` / ``permission denied`` / the OS's words."""
    if getattr(e, "errno", None) == errno.ENOSPC or "No space left" in str(e):
        return "out of disk space"
    if getattr(e, "errno", None) in (errno.EACCES, errno.EPERM):
        return "permission denied"
    if getattr(e, "errno", None) == errno.EROFS:
        return "read-only file system"
    return e.strerror or str(e) or type(e).__name__


def output_error(path, e: OSError) -> OutputError:
    return OutputError(f"{path}: could not be written ({why(e)}); nothing partial was left there")


@contextlib.contextmanager
def atomic_output(path: str | os.PathLike) -> Iterator[Path]:
    """Yield a temporary path next to ``path`` (same suffix); on success it replaces ``path``."""
    path = Path(path)
    tmp = path.with_name(f".{path.stem}.{os.getpid()}.{threading.get_ident()}.tmp{path.suffix}")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        yield tmp
        os.replace(tmp, path)
    except OSError as e:
        _remove(tmp)
        if isinstance(e, AdmemoError):
            raise
        raise output_error(path, e) from e
    except BaseException:
        _remove(tmp)
        raise


def _remove(tmp: Path) -> None:
    try:
        tmp.unlink(missing_ok=True)
    except OSError:
        pass


def write_bytes(path: str | os.PathLike, data: bytes) -> None:
    with atomic_output(path) as tmp:
        tmp.write_bytes(data)


def write_text(path: str | os.PathLike, text: str) -> None:
    with atomic_output(path) as tmp:
        tmp.write_text(text)


def strict_json(v):
    """``v`` with every non-finite float as None and numpy values as Python ones (what :func:`write_json` writes)."""
    if isinstance(v, dict):
        return {k: strict_json(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [strict_json(x) for x in v]
    if isinstance(v, np.ndarray):
        return strict_json(v.tolist())
    if isinstance(v, np.generic):
        v = v.item()
    if isinstance(v, float) and not math.isfinite(v):
        return None
    return v


def write_json(path: str | os.PathLike, obj, indent: int | None = 2) -> None:
    """``obj`` as strict JSON (NaN / inf as null), written atomically."""
    write_text(path, json.dumps(strict_json(obj), indent=indent, allow_nan=False))


def write_jsonl(path: str | os.PathLike, rows) -> None:
    """One strict JSON object per line (NaN / inf as null), written atomically."""
    write_text(path, "".join(json.dumps(strict_json(r), allow_nan=False) + "\n" for r in rows))


def num(v) -> float:
    """A number read back from a file :func:`write_json` wrote: ``None`` (a NaN / inf, or no value) as NaN."""
    return math.nan if v is None else float(v)
