"""Which memory entries a prompt sees: the one place that decides it (SFT, rollouts, eval, streaming).

Memory modes (docs/design.md): ``none`` (no memory block), ``cot`` (past CoT text as memory), ``ours``
(the model's own memory entries), ``reference`` (curated entries: the curated memory, or with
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

from collections.abc import Sequence

from admemo.agent.spec import AgentSpec
from admemo.schema.clip import Clip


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
    if spec.memory_mode == "none":
        return []
    if k < 0 or (clip is not None and k > len(clip.keyframes)):
        raise ValueError(f"prompt_memory: keyframe count k={k} outside 0..{len(clip.keyframes) if clip else 'inf'}")
    if spec.memory_mode == "reference" or own is None:
        if clip is None:
            raise ValueError(f"prompt_memory: memory mode {spec.memory_mode!r} needs the clip's curated text "
                             "(pass clip, or own entries in mode 'ours' / 'cot')")
        kind = spec.reference_kind if spec.memory_mode == "reference" else ("cot" if spec.memory_mode == "cot" else "memory")
        src: list[str | None] = list(curated_entries(clip, kind, k))
    else:
        if len(own) < k:
            raise ValueError(f"prompt_memory: {len(own)} own entries for a prompt after {k} keyframes")
        src = list(own[:k])
    return src[max(0, k - spec.window):] if spec.window > 0 else []


def written_entry(spec: AgentSpec, cot: str | None, memory: str | None) -> str | None:
    """What a driving step adds to its rollout's own memory: its CoT in mode ``cot``, else its memory.

    ``None`` (the part failed to decode) is kept as an empty slot.
    """
    return cot if spec.memory_mode == "cot" else memory
