"""Writing the split files of a dataset directory (``sft.parquet``, ``rl.parquet``, ``test.parquet``).

Both builders (the embedded world's and PhysicalAI-AV's) assemble their shards into split files through
:func:`write_splits`: atomic per file, and a failed write (out of space, ...) removes every partial split
file and raises one named error while the shards stay for a rerun.
"""

from __future__ import annotations

from pathlib import Path
from typing import Iterable

from admemo.errors import AdmemoError
from admemo.schema.clip import Clip
from admemo.schema.io import ClipWriter


def write_splits(out: Path, names: Iterable[str], clips: Iterable[tuple[str, Clip]]) -> dict[str, int]:
    """Write ``(split name, clip)`` pairs into ``out/<name>.parquet`` (clips already validated in their
    shards); returns the number of clips per split."""
    writers = {name: ClipWriter(Path(out) / f"{name}.parquet", validate=False) for name in names}
    try:
        for name, clip in clips:
            writers[name].write(clip)
        counts = {}
        for name, w in writers.items():
            w.close()
            counts[name] = w.count
    except OSError as e:
        for w in writers.values():
            w._abort()  # drop the partial split files
        raise AdmemoError(f"{out}: writing the splits failed ({e}); the shards are kept, rerun to finish") from e
    return counts
