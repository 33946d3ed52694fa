"""Merging the memory drafts of a clip (App. D.2 "review and merge ... keeping track of the same object").

Drafts name objects by their place at each keyframe; the same pedestrian can be "pedestrian ahead" at one
keyframe and "pedestrian on the left" at the next. Merging tracks each object by its id (``subject``):

- **stable names**: an object keeps the noun phrase of its first appearance for the whole clip; objects of
  a clip that share one get ordinals by first appearance (``first car on the left``, ``second car on the
  left``), as in the all-way-stop grammar;
- **repeated descriptions collapsed**: a static fact (``Statement.static``: a light's colour, a parked car)
  is stated again only when it changes; dynamic subjects keep one short statement per entry (the paper's
  "concise continuity wording");
- ego first, then objects in order of first appearance.

The ``unmerged`` variant keeps what each draft says on its own (per-entry names, ordinals only within the
entry, every statement repeated): the portability experiment compares the two.
"""

from __future__ import annotations

from admemo.curation.graph import schemas as s
from admemo.curation.graph.grammar import EGO, join, statement_text, with_ordinal


def stable_names(drafts: tuple[s.MemoryDraft, ...]) -> dict[str, str]:
    """{subject: name} from first appearances; shared noun phrases get ordinals by first appearance."""
    first: dict[str, str] = {}
    for d in drafts:
        for st in d.statements:
            if st.subject != EGO and st.subject not in first:
                first[st.subject] = st.noun
    groups: dict[str, list[str]] = {}
    for subj, noun in first.items():
        groups.setdefault(noun, []).append(subj)
    names = {EGO: EGO}
    for noun, subjects in groups.items():
        for k, subj in enumerate(subjects):
            names[subj] = noun if len(subjects) == 1 else with_ordinal(noun, k + 1)
    return names


def _entry(index: int, parts: list[tuple[str, str, str]]) -> s.MemoryEntry:
    named = tuple(s.NamedStatement(subj, name, pred) for subj, name, pred in parts)
    return s.MemoryEntry(index, join([statement_text(n.name, n.predicate) for n in named]), named)


def _unique(statements: tuple[s.Statement, ...]) -> list[s.Statement]:
    seen, out = set(), []
    for st in statements:
        if st.subject not in seen:
            seen.add(st.subject)
            out.append(st)
    return sorted(out, key=lambda st: st.subject != EGO)  # stable: ego first


def merge_drafts(drafts: tuple[s.MemoryDraft, ...]) -> s.MergedMemory:
    """Both variants of a clip's memory from its drafts (oldest first)."""
    names = stable_names(drafts)
    order = {subj: k for k, subj in enumerate(names)}
    last: dict[str, str] = {}
    merged = []
    for d in drafts:
        parts = []
        for st in sorted(_unique(d.statements), key=lambda st: order[st.subject]):
            if st.static and last.get(st.subject) == st.predicate:
                continue
            last[st.subject] = st.predicate
            parts.append((st.subject, names[st.subject], st.predicate))
        merged.append(_entry(d.index, parts))
    unmerged = []
    for d in drafts:
        sts = _unique(d.statements)
        count = {}
        for st in sts:
            count[st.noun] = count.get(st.noun, 0) + 1
        k_of: dict[str, int] = {}
        parts = []
        for st in sts:
            name = st.noun
            if st.subject != EGO and count[st.noun] > 1:
                k_of[st.noun] = k_of.get(st.noun, 0) + 1
                name = with_ordinal(st.noun, k_of[st.noun])
            parts.append((st.subject, name, st.predicate))
        unmerged.append(_entry(d.index, parts))
    return s.MergedMemory(tuple(merged), tuple(unmerged))
