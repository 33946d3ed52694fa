"""Memory writing as a tool: a saved model writes AD-Memo memory for any frame sequence.

Live stream (one frame in, one entry out)::

    w = MemoryWriter(load_policy("runs/rl/model"), temperature=0.0)
    for t_s, frames in stream:              # frames (F, H, W, 3) uint8, one per camera, or (H, W, 3)
        entry = w.write(frames, t_s)        # str, or None when the memory block did not decode
    w.entries                               # [(t_s, entry), ...] oldest first

It builds on :meth:`admemo.agent.streaming.StreamingAgent.write_memory` (the prompt is
``build_memwrite``: the frame(s) + the last T entries, newest first), always in memory mode
``ours`` (the model's own memory is its input). The generator is re-seeded per entry from
``(seed, entry index)``, so a resumed run writes exactly what an uninterrupted one would, with
sampling too.

File (JSONL, :func:`write_memory_file`): the first line is a header
``{"admemo_memory": 1, "model", "input", "rate_hz", "temperature", "top_p", "seed", "window",
"max_new_tokens"}``; then one row per sampled time ``{"i", "t_s", "entry", "status", "raw"}`` with status
``"ok"`` or ``"no_memory"`` (no ``<|mem_start|> ... <|mem_end|>`` block: entry null, an empty slot)
and ``raw`` the model's whole response text.
Rows are appended and fsync'ed one by one; ``resume`` checks the header against the run, drops a
torn last line (a kill mid-write), rebuilds the memory from the rows and continues.
"""

from __future__ import annotations

import json
import logging
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from admemo.agent.memory import MemoryMode
from admemo.blocks import Sampling
from admemo.defaults import MAX_NEW_TOKENS, TEMPERATURE, TOP_P
from admemo.errors import AdmemoError, MissingFileError
from admemo.portability.frames import DEFAULT_RATE_HZ, FrameSource, open_source

log = logging.getLogger(__name__)
FORMAT = 1
STATUS_OK, STATUS_NONE = "ok", "no_memory"


class MemoryWriter:
    """One frame in, one memory entry out (see the module docstring)."""

    def __init__(self, policy, temperature: float = TEMPERATURE, top_p: float = TOP_P, seed: int = 0,
                 window: int | None = None, max_new_tokens: int = MAX_NEW_TOKENS):
        from admemo.agent.streaming import StreamingAgent
        self.agent = StreamingAgent(policy, MemoryMode.ours, window, temperature, top_p, seed=seed, max_new_tokens=max_new_tokens)
        self.seed = seed
        self.entries: list[tuple[float, str | None]] = []

    @property
    def window(self) -> int:
        return self.agent.spec.window

    def write(self, frames: np.ndarray, t_s: float | None = None) -> str | None:
        """frames (F, H, W, 3) or (H, W, 3) uint8 -> the entry written (None: did not decode).

        t_s: the frame time (s), only recorded (default: 0.4 s after the previous entry)."""
        i = len(self.entries)
        self.agent.gen = torch.Generator().manual_seed(self.seed * 1_000_003 + i)
        mem = self.agent.write_memory(np.asarray(frames))
        t = float(t_s) if t_s is not None else (self.entries[-1][0] + 0.4 if self.entries else 0.0)
        self.entries.append((t, mem))
        return mem

    def restore(self, entries: list[tuple[float, str | None]]) -> None:
        """Continue after ``entries`` (oldest first), e.g. rows read back from a memory file."""
        self.entries = list(entries)
        self.agent.memory = [e for _, e in self.entries][-max(self.window, 1):]


def _fsync_line(f, obj: dict) -> None:
    f.write(json.dumps(obj) + "\n")
    f.flush()
    os.fsync(f.fileno())


def read_memory_file(path: str | Path, repair: bool = False) -> tuple[dict, list[dict]]:
    """(header, rows) of a memory file. A torn last line (no newline / not JSON) is dropped, and with
    ``repair`` cut from the file; any other bad line is an AdmemoError naming file and line."""
    path = Path(path)
    if not path.exists():
        raise MissingFileError(f"{path}: no such memory file")
    raw = path.read_bytes()
    end = raw.rfind(b"\n") + 1  # bytes after the last newline: a row torn by a kill mid-write
    if end < len(raw):
        log.warning("%s: dropping a torn last line (%d bytes)", path, len(raw) - end)
        if repair:
            with open(path, "r+b") as f:
                f.truncate(end)
    out: list[dict] = []
    for n, line in enumerate(raw[:end].split(b"\n")[:-1]):
        try:
            out.append(json.loads(line))
        except ValueError:
            raise AdmemoError(f"{path}: line {n + 1} is not JSON") from None
    if not out or out[0].get("admemo_memory") != FORMAT:
        raise AdmemoError(f"{path}: not an admemo memory file (first line must be the header with admemo_memory={FORMAT})")
    rows = out[1:]
    for k, r in enumerate(rows):
        if r.get("i") != k or not isinstance(r.get("t_s"), (int, float)) or r.get("status") not in (STATUS_OK, STATUS_NONE):
            raise AdmemoError(f"{path}: line {k + 2}: expected row i={k} with t_s and status ok|no_memory, got {r}")
    return out[0], rows


def write_memory_file(writer: MemoryWriter, source: FrameSource, out: str | Path, rate_hz: float = DEFAULT_RATE_HZ,
                      resume: bool = False, header_extra: dict | None = None, progress: bool = True,
                      stop_after: int | None = None) -> list[dict]:
    """Write the memory of ``source`` resampled at ``rate_hz`` to ``out`` (JSONL); returns all rows.

    resume: continue an existing file (its header must match this run). stop_after: write at most
    this many new rows, then return (tests use it to simulate a kill)."""
    from tqdm.auto import tqdm
    out = Path(out)
    a = writer.agent
    header = {"admemo_memory": FORMAT, "input": source.describe, "rate_hz": rate_hz, "temperature": a.temperature,
              "top_p": a.top_p, "seed": writer.seed, "window": writer.window, "max_new_tokens": a.max_new,
              **(header_extra or {})}
    header = json.loads(json.dumps(header))  # as it reads back
    rows: list[dict] = []
    if out.exists() and out.stat().st_size > 0:
        if not resume:
            raise AdmemoError(f"{out}: exists; pass --resume to continue it, or remove it")
        old, rows = read_memory_file(out, repair=True)
        diff = sorted(k for k in set(old) | set(header) if old.get(k) != header.get(k))
        if diff:
            what = ", ".join(f"{k}: {old.get(k)!r} vs {header.get(k)!r}" for k in diff)
            raise AdmemoError(f"{out}: written by a different run ({what})")
        writer.restore([(r["t_s"], r["entry"]) for r in rows])
    out.parent.mkdir(parents=True, exist_ok=True)
    total = source.n_samples(rate_hz)
    new = 0
    try:
        with open(out, "a") as f:
            if not rows:
                if f.tell() == 0:
                    _fsync_line(f, header)
            bar = tqdm(total=total, initial=len(rows), desc="memory", unit="frame", disable=not progress)
            for i, (t, frames) in enumerate(source.resample(rate_hz)):
                if i < len(rows):
                    continue
                if stop_after is not None and new >= stop_after:
                    break
                _check_frame_size(frames, source, i, t)
                mem = writer.write(frames, t)
                row = {"i": i, "t_s": t, "entry": mem, "status": STATUS_OK if mem is not None else STATUS_NONE,
                       "raw": writer.agent.last_text}
                _fsync_line(f, row)
                rows.append(row)
                new += 1
                bar.update(1)
            bar.close()
    except OSError as e:  # disk full, permissions: name the file; rows already written are whole (fsync'ed)
        if isinstance(e, AdmemoError):  # an input error (a missing file) says what it is
            raise
        from admemo.atomic import why
        raise AdmemoError(f"{out}: could not be written ({why(e)}); the {len(rows)} rows before are kept, "
                          "--resume continues") from e
    return rows


def _check_frame_size(frames: np.ndarray, source: FrameSource, i: int, t: float) -> None:
    """Decoded frames (F, H, W, 3) within admemo.limits' image sizes (sources check file headers before decoding)."""
    from admemo.limits import image_size_problem
    h, w = int(frames.shape[-3]), int(frames.shape[-2])
    why = image_size_problem(w, h)
    if why is not None:
        raise AdmemoError(f"{source.describe.get('path', 'input')}: frame {i} (t = {t:.2f} s) {why}")


@dataclass
class MemoryWriteCmd:
    """Write AD-Memo memory for a clip, an image folder or a video with a saved model (JSONL, resumable)."""

    model: Path
    """Saved model directory (any backend)."""
    input: str
    """CLIP_FILE[:CLIP_ID] (.parquet), a folder of images (sorted by name, at --fps), or a video file (PyAV)."""
    out: Path
    """Memory file to write (JSONL: a header line, then one row per sampled time)."""
    rate_hz: float = DEFAULT_RATE_HZ
    """Sampling rate: at each k / rate the latest frame at or before it is used (2.5 Hz = the 0.4 s keyframes)."""
    fps: float = 10.0
    """Frame rate of an image folder (the i-th image is at i / fps s); unused for clips and videos."""
    cameras: tuple[str, ...] = ()
    """Clip files only: cameras to show, in order (default: the clip's first camera)."""
    resume: bool = False
    """Continue an existing memory file written by the same run (same input, rate, sampling)."""
    sampling: Sampling = field(default_factory=Sampling)
    """Decoding of the memory entries (temperature 0 = greedy; ``max_new_tokens``: most tokens of one entry)."""
    seed: int = 0
    """Seed of the sampling (each entry re-seeded from (seed, entry index), so a resumed file is identical)."""
    window: int | None = None
    """Memory horizon T (entries) the prompt shows; default: the model's saved format (else 50)."""
    progress: bool = True
    """Show a progress bar on stderr."""

    def __post_init__(self):
        from admemo import checks
        checks.positive(self, "rate_hz", "fps")
        checks.at_least(self, 1, "window")
        checks.seeds(self, "seed")
        if self.out.is_dir():
            checks.fail(self, "out", "a memory file (JSONL), not a directory", str(self.out))

    def run(self) -> dict:
        from admemo.models.loading import load_policy
        source = open_source(self.input, self.fps, list(self.cameras) or None)
        torch.manual_seed(self.seed)
        w = MemoryWriter(load_policy(self.model), self.sampling.temperature, self.sampling.top_p, self.seed,
                         self.window, self.sampling.max_new_tokens)
        rows = write_memory_file(w, source, self.out, self.rate_hz, self.resume, {"model": str(self.model)}, self.progress)
        ok = sum(r["status"] == STATUS_OK for r in rows)
        print(f"{self.out}: {len(rows)} entries ({ok} decoded, {len(rows) - ok} without a memory block)")
        return {"rows": len(rows), "decoded": ok}
