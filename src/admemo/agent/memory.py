"""The memory modes and which memory entries a prompt sees: the one place that decides it (SFT, rollouts, eval,
streaming, closed loop).

Memory modes (:class:`MemoryMode`, docs/design.md): ``none`` (no memory block), ``cot`` (past CoT text as memory),
``ours`` (the model's own memory entries), ``reference`` (curated entries: the curated memory, or with
``spec.reference_kind == "cot"`` the curated CoT). In ``ours`` / ``cot``, rollouts and the
streaming agent pass the entries the model wrote itself (``own``; ``None`` items are slots whose
memory failed to decode); SFT passes nothing and gets the curated text of the same kind (teacher
forcing: curated memory for ``ours``, curated CoT for ``cot``). ``reference`` always uses the
curated text, whatever ``own`` holds.

The result is the window that the prompt renders: the last ``spec.window`` (T) entries written
before keyframe ``k``, oldest first (ages are counted from the newest, so cutting the oldest off
keeps every age true).
"""

from __future__ import annotations

import enum
from collections.abc import Sequence
from typing import TYPE_CHECKING, Literal

from admemo.schema.clip import Clip

if TYPE_CHECKING:  # spec.py imports MemoryMode from here
    from admemo.agent.spec import AgentSpec


class MemoryMode(str, enum.Enum):
    """What a driving prompt's memory block holds, and what follows from it.

    A ``str``-valued enum: configs, the CLI (``--memory-mode ours``), saved agent specs and JSON reports keep the
    plain strings, and a member equals its string (``MemoryMode.ours == "ours"``). The member names are the
    strings themselves, so tyro's choices (member names) are the same as the values."""

    none = "none"
    """No memory block."""
    cot = "cot"
    """The model's own past CoT texts as memory (CoT-as-memory)."""
    ours = "ours"
    """The model's own past memory entries (AD-Memo)."""
    reference = "reference"
    """Curated entries (the curated memory, or the curated CoT: the spec's ``reference_kind``)."""

    def __str__(self) -> str:
        return self.value

    def __format__(self, spec: str) -> str:
        return format(self.value, spec)

    @property
    def shows_memory(self) -> bool:
        """The prompt has a memory block (every mode but ``none``)."""
        return self is not MemoryMode.none

    @property
    def writes_memory(self) -> bool:
        """The driving response's memory block holds an entry (its SFT target is the curated memory; ``ours`` and
        ``reference``); in ``none`` / ``cot`` it is left empty. The memory-writing samples (c1) train these modes."""
        return self in (MemoryMode.ours, MemoryMode.reference)

    @property
    def feeds_own_entries(self) -> bool:
        """Later prompts show what the model wrote itself in its rollout (``ours``: its memory, ``cot``: its CoT)."""
        return self in (MemoryMode.ours, MemoryMode.cot)

    @property
    def entry_kind(self) -> Literal["memory", "cot"]:
        """Which text of a driving step is its memory entry: the CoT in mode ``cot``, else the memory block (also
        the kind of curated text teacher forcing shows in ``ours`` / ``cot``)."""
        return "cot" if self is MemoryMode.cot else "memory"

    def entry(self, cot: str | None, memory: str | None) -> str | None:
        """The entry a driving step adds to its rollout's own memory (:attr:`entry_kind` of the step's texts)."""
        return cot if self is MemoryMode.cot else memory


TrainedMemoryMode = Literal[MemoryMode.none, MemoryMode.cot, MemoryMode.ours]
"""The type of a trainer's memory mode: those SFT and Da Capo train (``reference`` is an evaluation mode: curated
entries in every prompt). Its members: :data:`TRAINED_MODES`."""
TRAINED_MODES = (MemoryMode.none, MemoryMode.cot, MemoryMode.ours)


def curated_entries(clip: Clip, kind: str, k: int) -> list[str]:
    """Curated text of keyframes 0..k-1: their reference memory (``kind="memory"``) or CoT (``"cot"``)."""
    if kind not in ("memory", "cot"):
        raise ValueError(f"curated entries kind must be 'memory' or 'cot', got {kind!r}")
    return [kf.cot if kind == "cot" else kf.memory for kf in clip.keyframes[:k]]


def prompt_memory(spec: AgentSpec, clip: Clip | None, k: int, own: Sequence[str | None] | None = None) -> list[str | None]:
    """Memory entries (oldest first, at most ``spec.window``) of a prompt at keyframe ``k``.

    clip: the clip (needed for curated text: mode ``reference``, or ``own is None``); may be None
    for the streaming agent, which passes ``own``. k: number of keyframes before the prompt
    (0 .. len(clip.keyframes); len for the end-of-clip VQA prompt). own: the rollout's own entries,
    oldest first, one per earlier keyframe (at least ``k``; later ones are ignored).
    """
    mode = spec.memory_mode
    if not mode.shows_memory:
        return []
    if k < 0 or (clip is not None and k > len(clip.keyframes)):
        raise ValueError(f"prompt_memory: keyframe count k={k} outside 0..{len(clip.keyframes) if clip else 'inf'}")
    if mode is MemoryMode.reference or own is None:
        if clip is None:
            raise ValueError(f"prompt_memory: memory mode {str(mode)!r} needs the clip's curated text "
                             "(pass clip, or own entries in mode 'ours' / 'cot')")
        kind = spec.reference_kind if mode is MemoryMode.reference else mode.entry_kind
        src: list[str | None] = list(curated_entries(clip, kind, k))
    else:
        if len(own) < k:
            raise ValueError(f"prompt_memory: {len(own)} own entries for a prompt after {k} keyframes")
        src = list(own[:k])
    return src[max(0, k - spec.window):] if spec.window > 0 else []


def written_entry(spec: AgentSpec, cot: str | None, memory: str | None) -> str | None:
    """What a driving step adds to its rollout's own memory: its CoT in mode ``cot``, else its memory
    (:meth:`MemoryMode.entry`).

    ``None`` (the part failed to decode) is kept as an empty slot.
    """
    return spec.memory_mode.entry(cot, memory)
