"""Measuring memory itself: a rule-based reader of memory and memory fidelity (docs/design.md, section 7).

*Reader.* Given the memory entries a VQA prompt shows (oldest first, the last T of them, as
:func:`admemo.agent.memory.prompt_memory` gives them) and the clip's arrival-order question, the
reader takes each asked vehicle's arrival time from its **first** (oldest) ``"<vehicle> arrives"``
statement in the window, at the age the prompt stamps on that entry (newest entry 0.4 s), and
answers with the first option that is consistent with those times (ties within 0.5 s, by the
curation's one definition :func:`admemo.curation.allway.mcq_correct`). A vehicle of the question
with no "arrives" in the window makes it abstain (answer -1, counted wrong). On reference memory
a vehicle "arrives" in exactly one entry, so first = newest (``curation.memory.arrival_ages``); on
a model's own memory "first" is the choice (a repeated "arrives" is a later mistake). The reader on
reference memory is the ceiling of what the window allows; on the model's own memory it measures
whether that memory carries the arrival information.

*Fidelity.* Per (keyframe, rollout, vehicle of the reference entry): does the model's written
state equal the reference state (``memory_fidelity``); per (keyframe, rollout): is the written
entry exactly the reference entry, whitespace-normalised (``memory_exact``); and the share of
written statements about vehicles the reference does not mention (``memory_invented``); and per
(rollout, reference arrival event: vehicle v "arrives" in the reference entry of keyframe i) whether the
rollout's own memory says "v arrives" at keyframe i - 1, i or i + 1 (``memory_arrivals``, the recall of
arrival events within one keyframe = 0.4 s, inside the questions' 0.5 s tie band). Arrival events are what
the arrival-order questions ask about: a memory can get most states right (waits, approaches) and still
carry no arrival the reader could use. Entries are
parsed with the one grammar parser :func:`admemo.curation.memory.parse_memory_entry` (reference
strictly, the model's leniently: statements outside the grammar are dropped, i.e. count as wrong).

Every metric is a ratio of per-clip (sum, count) pairs with a clip-level bootstrap CI
(:mod:`admemo.metrics.bootstrap`). Not in the paper (its App. B.1 has no memory metrics). The per-entry functions
(the reader, :func:`entry_fidelity`) live in :mod:`admemo.curation.reading`; the per-clip sums and reports here.
"""

from __future__ import annotations

import math

import numpy as np

from admemo.agent.memory import MemoryMode, prompt_memory
from admemo.agent.spec import AgentSpec
from admemo.curation.memory import parse_memory_entry
from admemo.curation.reading import EntryFidelity, entry_fidelity, first_arrival_ages, read_answer  # noqa: F401
from admemo.metrics.bootstrap import bootstrap_cis
from admemo.schema.clip import Clip

MEMORY_KEYS = ("memory_fidelity", "memory_exact", "memory_invented", "memory_arrivals", "reader_acc_own", "reader_abstain_own",
               "reader_acc_reference")


ARRIVAL_TOLERANCE = 1
"""Keyframes (0.4 s each) an own-memory "arrives" may be off from the reference one and still count."""


def arrival_events(entries: list[str | None], strict: bool = False) -> set[tuple[int, str]]:
    """(keyframe index, vehicle) of every "<vehicle> arrives" statement in ``entries`` (oldest first)."""
    return {(i, v) for i, e in enumerate(entries) if e
            for v, st in parse_memory_entry(e, strict=strict).items() if st == "arrives"}


def arrival_hits(own: list[str | None], reference: list[str]) -> tuple[int, int]:
    """(reference arrival events that ``own`` also writes within ARRIVAL_TOLERANCE keyframes, reference events)."""
    ref = arrival_events(reference, strict=True)
    mine = arrival_events(own)
    d = range(-ARRIVAL_TOLERANCE, ARRIVAL_TOLERANCE + 1)
    return sum(any((i + k, v) in mine for k in d) for i, v in ref), len(ref)


def clip_memory_sums(clip: Clip, own: list[list[str | None]] | None, spec: AgentSpec) -> dict[str, tuple[float, float]]:
    """Per-clip (sum, count) of every memory metric.

    own: (K rollouts) lists of the entries the model wrote at each keyframe (oldest first, None =
    failed to decode), or None when no own memory exists (only the reference reader is computed).
    spec: the eval's agent spec; its ``window`` is the VQA prompt's T.
    """
    n = len(clip.keyframes)
    out: dict[str, tuple[float, float]] = {}
    if own is not None:
        if any(len(r) != n for r in own):
            raise ValueError(f"clip {clip.clip_id!r}: own memory needs {n} entries per rollout, got {[len(r) for r in own]}")
        f = [entry_fidelity(e, kf.memory) for r in own for e, kf in zip(r, clip.keyframes)]
        out["memory_fidelity"] = (sum(x.state_match for x in f), sum(x.states for x in f))
        out["memory_exact"] = (sum(x.exact for x in f), len(f))
        out["memory_invented"] = (sum(x.invented for x in f), sum(x.written for x in f))
        hits = [arrival_hits(r, [kf.memory for kf in clip.keyframes]) for r in own]
        out["memory_arrivals"] = (sum(h for h, _ in hits), sum(n for _, n in hits))
    if clip.mcq is not None:
        if own is not None:
            ours = spec.replace(memory_mode=MemoryMode.ours)
            ans = [read_answer(prompt_memory(ours, clip, n, r), clip.mcq) for r in own]
            out["reader_acc_own"] = (sum(a in clip.mcq.correct for a in ans), len(ans))
            out["reader_abstain_own"] = (sum(a < 0 for a in ans), len(ans))
        ref = spec.replace(memory_mode=MemoryMode.reference, reference_kind="memory")
        out["reader_acc_reference"] = (float(read_answer(prompt_memory(ref, clip, n), clip.mcq, strict=True) in clip.mcq.correct), 1.0)
    return out


def memory_report(clips: list[Clip], own: list[list[list[str | None]]] | None, spec: AgentSpec, n_boot: int = 1000,
                  seed: int = 0) -> tuple[dict[str, float], dict[str, tuple[float, float]]]:
    """Memory metrics of an eval run and their bootstrap 95% CIs over clips.

    clips: the evaluated clips; own: per clip, the K rollouts' written entries (:func:`own_entries`),
    or None. Raises ValueError naming the clip when a reference entry is outside the memory grammar
    (e.g. a dataset built before the grammar existed: rebuild it).
    """
    per: dict[str, tuple[list[float], list[float]]] = {k: ([], []) for k in MEMORY_KEYS}
    for c, clip in enumerate(clips):
        try:
            sums = clip_memory_sums(clip, None if own is None else own[c], spec)
        except ValueError as e:
            raise ValueError(f"memory metrics, clip {clip.clip_id!r}: {e}") from e
        for k in MEMORY_KEYS:
            s, n = sums.get(k, (0.0, 0.0))
            per[k][0].append(s), per[k][1].append(n)
    arrays = {k: (np.asarray(s, float), np.asarray(n, float)) for k, (s, n) in per.items()}
    res = {k: float(s.sum() / n.sum()) if n.sum() > 0 else math.nan for k, (s, n) in arrays.items()}
    cis = bootstrap_cis(arrays, n_boot, seed) if n_boot > 0 else {}
    return res, cis


def own_entries(res) -> list[list[list[str | None]]]:
    """Each clip's K rollouts' written memory entries from a :class:`~admemo.rollout.engine.RolloutResult`
    (driving records' ``memory``: the parsed memory block, None when it did not decode)."""
    out = [[[None] * len(clip.keyframes) for _ in range(res.k)] for clip in res.clips]
    for r in res.records:
        if r.step >= 0:
            if not hasattr(r, "memory"):
                raise AttributeError("StepRecord has no 'memory' field: the engine must record each step's memory text")
            out[r.clip][r.rollout][r.step] = r.memory
    return out
