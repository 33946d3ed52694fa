"""Memory noise for SFT (``SFTConfig.memory_noise``): prompts whose memory holds the mistakes a writer makes.

Why (measured, docs/design.md 8b): a model trained only on curated (teacher-forced) memory learns to carry
the previous entry over; in its own rollouts it then carries its own mistakes over too. On the quick data,
teacher-forced and greedy it wrote 50% of the entries exactly; in rollouts 5.6%, with 30% of its statements
about vehicles that are not there. This augmentation shows it the kinds of mistakes it makes, in the
prompt only, while the target stays the curated entry, so that copying a wrong statement is penalised.
A form of noise injection against exposure bias, not in the paper.

A perturbation picks one mistake and the keyframe where it starts (uniform over the prompt's entries),
and keeps it in every later entry of the prompt, as a writer that copies its memory would:

- ``drop``: a vehicle of the entry at the start is left out from there on;
- ``invent``: a vehicle the entries do not name is added from there on, in a state drawn from the
  grammar, with the state order advancing like the curation's (one step at a time, kept otherwise);
- ``state``: one vehicle's state is moved one step back or forward in the state order from there on.

Entries are parsed and written with the one grammar (:mod:`admemo.curation.memory`); empty slots
(None) stay empty.
"""

from __future__ import annotations

import numpy as np

from admemo.curation.memory import EGO, ROLES, STATES, format_entry, parse_memory_entry

KINDS = ("drop", "invent", "state")


def _states(entry: str | None) -> dict[str, int] | None:
    return None if not entry else {n: STATES.index(s) for n, s in parse_memory_entry(entry, strict=False).items()}


def perturb_entries(entries: list[str | None], rng: np.random.Generator) -> list[str | None]:
    """A copy of ``entries`` (oldest first) with one mistake from a random entry onward (see the module doc).

    Returns ``entries`` unchanged (a new list) when it has no entry with a vehicle to perturb.
    """
    parsed = [_states(e) for e in entries]
    starts = [i for i, p in enumerate(parsed) if p]
    if not starts:
        return list(entries)
    i0 = int(rng.choice(starts))
    kind = KINDS[int(rng.integers(len(KINDS)))]
    named = {n for p in parsed if p for n in p}
    if kind == "invent":
        free = [r for r in ROLES if r not in named]
        if not free:
            kind = "state"
        else:
            name, state = str(rng.choice(free)), int(rng.integers(len(STATES)))
    if kind == "drop":
        others = [n for n in parsed[i0] if n != EGO]
        if not others:
            kind = "state"
        else:
            name = str(rng.choice(others))
    if kind == "state":
        name = str(rng.choice(sorted(parsed[i0])))
        st0 = parsed[i0][name]  # a step the state order has at the start: 'approaches' moves on, 'passes' back
        shift = 1 if st0 == 0 else -1 if st0 == len(STATES) - 1 else int(rng.choice([-1, 1]))
    out = list(entries)
    for i in range(i0, len(entries)):
        p = parsed[i]
        if p is None:
            continue
        p = dict(p)
        if kind == "drop":
            p.pop(name, None)
        elif kind == "invent":
            p[name] = state
            if rng.random() < 0.3 and state < len(STATES) - 1:
                state += 1
        elif name in p:
            p[name] = int(np.clip(p[name] + shift, 0, len(STATES) - 1))
        out[i] = format_entry(p)
    return out


__all__ = ["KINDS", "perturb_entries"]
