"""Run identity: what made a run or data directory, checked before anything is added to it; one writer at a time.

Every training run and dataset build records, in ``OUT/run.json``, the command, its config (the fields that
decide the result), the seed and the code version (admemo's version and, in a git checkout, the commit).
Before it writes anything, a run into an existing directory compares its own record with the stored one:

- same command and fields: it continues (``--resume``, a rebuild that reuses finished shards);
- anything else: :class:`RunMismatch`, one line naming the first differing field with both values
  (``runs/sft: holds a 'train sft' run with seed=0; this run has seed=1; ...``). Mixing two runs' checkpoints,
  metrics or shards is never silent. A fresh run into another run's directory is refused as well: it would
  overwrite that run's checkpoint and metrics (use another ``--out``, or remove the directory).
- A differing code version is logged, not refused (the same seed and config are expected to give the same
  result; a changed result is what a code change is for).

Fields that only steer the job, not its result (``out``, ``resume``, ``workers``, how often to checkpoint,
where to stop, a longer RL run, the number of clips of a build, whose shards are reused) are not compared:
each caller names them. Paths are compared resolved; a field only one record has (a config field added or removed
by another code version) is not compared.

**Lock**: ``OUT/.lock`` is held with ``fcntl.flock`` (exclusive, non-blocking) for the whole run, so a second
process writing the same directory is refused with :class:`RunLocked` naming the holder's pid. The OS drops
the lock when its process ends, however it ends (``kill -9`` included): a stale lock cannot block a rerun.
Only rank 0 of a distributed run (``RANK``) takes it and checks the record.
"""

from __future__ import annotations

import functools
import json
import logging
import os
import socket
import subprocess
from pathlib import Path
from typing import Callable, Iterable

from admemo import atomic
from admemo.errors import AdmemoError

log = logging.getLogger(__name__)
RUN_FILE = "run.json"
LOCK_FILE = ".lock"
RUN_FORMAT = 1


class RunMismatch(AdmemoError):
    """The directory holds another run (another command, config field or seed)."""


class RunLocked(AdmemoError):
    """Another process is writing the directory."""


@functools.lru_cache(maxsize=1)
def code_version() -> str:
    """``admemo <version>`` and, when the package is in a git checkout, ``+<commit>`` (``-dirty`` if changed)."""
    from admemo.version import __version__
    here = Path(__file__).resolve().parent
    try:
        sha = subprocess.run(["git", "-C", str(here), "rev-parse", "--short=12", "HEAD"], capture_output=True,
                             text=True, timeout=5).stdout.strip()
        dirty = subprocess.run(["git", "-C", str(here), "status", "--porcelain", "--untracked-files=no", "--", "."],
                               capture_output=True, text=True, timeout=5).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        sha, dirty = "", ""
    return f"admemo {__version__}" + (f"+{sha}{'-dirty' if dirty else ''}" if sha else "")


def _plain(v):
    if isinstance(v, Path):
        return str(v.resolve())
    if isinstance(v, dict):
        return {str(k): _plain(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_plain(x) for x in v]
    if isinstance(v, (str, int, float, bool)) or v is None:
        return v
    return str(v)


def identity_fields(cfg, ignore: Iterable[str] = ()) -> dict:
    """The config's fields (JSON values, paths resolved) without ``out`` and those in ``ignore``; a config block's
    fields stand by their own names (:func:`admemo.blocks.leaves`), as when the config held them itself."""
    from admemo.blocks import leaves
    skip = set(ignore) | {"out"}
    return {k: _plain(v) for k, v in leaves(cfg).items() if k not in skip}


def record(command: str, cfg, ignore: Iterable[str] = ()) -> dict:
    fields = identity_fields(cfg, ignore)
    return {"admemo_run": RUN_FORMAT, "command": command, "config": fields, "seed": fields.get("seed"),
            "code_version": code_version()}


def read_record(out: Path) -> dict | None:
    """``OUT/run.json`` or None if there is none; AdmemoError if it is unreadable (so nothing mixes silently)."""
    p = Path(out) / RUN_FILE
    if not p.exists():
        return None
    try:
        d = json.loads(p.read_text())
    except (OSError, ValueError) as e:
        raise AdmemoError(f"{p}: unreadable run record ({e}); remove it only if you know which run {out} holds") from e
    if not isinstance(d, dict) or "command" not in d or not isinstance(d.get("config"), dict):
        raise AdmemoError(f"{p}: not an admemo run record")
    return d


def first_difference(old: dict, new: dict) -> str | None:
    """``"seed=0; this run has seed=1"`` for the first differing field (config order), ``"(this run is 'data
    allway')"`` for another command, or None."""
    if old["command"] != new["command"]:
        return f"(this run is {new['command']!r})"
    a, b = old["config"], new["config"]
    for k in b:
        if k in a and a[k] != b[k]:  # a field only one side knows (another code version) is not compared
            return f"{k}={a[k]!r}; this run has {k}={b[k]!r}"
    return None


class RunLock:
    """An exclusive flock on ``OUT/.lock``, held until :meth:`release` (or the process ends)."""

    def __init__(self, out: Path):
        self.path = Path(out) / LOCK_FILE
        self._fd: int | None = None
        try:
            import fcntl
        except ImportError:  # not a POSIX system: no lock
            log.debug("%s: no fcntl, running without a lock", out)
            return
        fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            holder = os.read(fd, 200).decode(errors="replace").strip() or "another process"
            os.close(fd)
            raise RunLocked(f"{out}: is being written by {holder} (lock {self.path}); wait for it to finish, or use "
                            "another --out") from None
        os.ftruncate(fd, 0)
        os.write(fd, f"pid {os.getpid()} on {socket.gethostname()}".encode())
        self._fd = fd

    def release(self) -> None:
        if self._fd is not None:
            os.close(self._fd)  # closing the descriptor drops the flock
            self._fd = None

    def __enter__(self) -> "RunLock":
        return self

    def __exit__(self, *exc) -> None:
        self.release()

    def __del__(self):
        self.release()


def claim(out: str | os.PathLike, command: str, cfg, ignore: Iterable[str] = ()) -> RunLock:
    """Lock ``out`` and check (or write) its run record; returns the held lock (release it when done)."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    lock = RunLock(out)
    try:
        new = record(command, cfg, ignore)
        old = read_record(out)
        if old is not None:
            diff = first_difference(old, new)
            if diff is not None:
                what = diff if diff.startswith("(") else f"with {diff}"
                raise RunMismatch(f"{out}: holds a {old['command']!r} run {what}; use another --out, or remove "
                                  f"{out} to start over")
            if old.get("code_version") != new["code_version"]:
                log.warning("%s: written by %s, continued by %s", out, old.get("code_version"), new["code_version"])
                new = {**new, "code_version_first": old.get("code_version_first", old.get("code_version"))}
        atomic.write_json(out / RUN_FILE, new)
    except BaseException:
        lock.release()
        raise
    return lock


def guarded(command: str, ignore: Iterable[str] = ("out",)) -> Callable:
    """Decorator of ``fn(cfg, ...)`` that writes into ``cfg.out`` (or ``cfg.io.out``, a config with a
    :class:`~admemo.blocks.RunIO` block): :func:`claim` around the call (rank 0 only)."""
    ignore = tuple(ignore)

    def wrap(fn):
        @functools.wraps(fn)
        def run(cfg, *a, **kw):
            if int(os.environ.get("RANK", "0")) != 0:
                return fn(cfg, *a, **kw)
            from admemo.blocks import leaves
            with claim(leaves(cfg)["out"], command, cfg, ignore):
                return fn(cfg, *a, **kw)
        return run
    return wrap
