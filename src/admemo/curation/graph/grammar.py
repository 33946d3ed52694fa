"""The general-scene memory grammar: names, predicates, entries, and the reader that questions use.

An entry is statements joined by ``"; "`` (:data:`admemo.curation.memory.SEP`), the ego first::

    ego slows down; traffic light is red; pedestrian on the right crosses from the right

A statement is ``<name> <predicate>``. Names are a class noun and a place phrase taken when the object is
first seen (``car ahead``, ``pedestrian on the right``, ``oncoming car``, ``traffic light``), with an ordinal
(``second car on the left``, numbered by first appearance) when two objects of a clip share one.
Predicates come from :data:`EGO_PREDICATES` and :data:`PREDICATES` (per class); the ones in
:data:`STATIC_PREDICATES` are static facts: they hold until the object gets a new statement, so a merged
memory states them only when they change. Departs from the paper, whose entries are free English
sentences (~29 tokens): these entries are compact and compositional (~10-30 tokens) so the rule backend's
questions can be checked against them by :func:`read_states`.
"""

from __future__ import annotations

from admemo.curation.memory import ORDINALS, SEP

EGO = "ego"
EGO_PREDICATES = ("is stopped", "stops", "starts moving", "slows down", "speeds up", "keeps its speed",
                  "turns left", "turns right", "changes lanes to the left", "changes lanes to the right")
VEHICLE_PREDICATES = ("is stopped", "is parked", "leads the ego", "brakes", "cuts in", "drives alongside",
                      "comes toward the ego", "turns across the ego's path", "crosses from the left",
                      "crosses from the right", "has cleared the ego's path")
VRU_PREDICATES = ("stands in the ego's path", "waits at the roadside", "enters the road", "crosses from the left",
                  "crosses from the right", "moves along the road", "has cleared the ego's path")
LIGHT_PREDICATES = ("is red", "is yellow", "is green")
PREDICATES = {"car": VEHICLE_PREDICATES, "truck": VEHICLE_PREDICATES, "pedestrian": VRU_PREDICATES,
              "cyclist": VRU_PREDICATES, "traffic light": LIGHT_PREDICATES, EGO: EGO_PREDICATES}
"""Predicates per class noun (the noun that heads a name)."""
STATIC_PREDICATES = frozenset({"is red", "is yellow", "is green", "is parked"})
NOUNS = {"car": "car", "truck": "truck", "pedestrian": "pedestrian", "cyclist": "cyclist",
         "traffic_light": "traffic light"}
"""Class noun of each grounding category that memory talks about (map elements have none)."""
PLACE = {"ahead": "ahead", "ahead left": "on the left", "left": "on the left", "behind left": "behind",
         "ahead right": "on the right", "right": "on the right", "behind right": "behind", "behind": "behind"}


def noun_phrase(category: str, relation: str, motion: str = "") -> str:
    """``("pedestrian", "ahead right")`` -> ``"pedestrian on the right"``; lights have no place; an oncoming
    vehicle is ``"oncoming car"``."""
    noun = NOUNS[category]
    if category == "traffic_light":
        return noun
    if motion == "oncoming" and category in ("car", "truck"):
        return f"oncoming {noun}"
    return f"{noun} {PLACE[relation]}"


def with_ordinal(noun: str, k: int) -> str:
    """``("car on the left", 2)`` -> ``"second car on the left"`` (k 1-based)."""
    if not 1 <= k <= len(ORDINALS):
        raise ValueError(f"ordinal {k} out of 1..{len(ORDINALS)} for {noun!r}")
    return f"{ORDINALS[k - 1]} {noun}"


def class_of(name: str) -> str:
    """Class noun of a name (a key of :data:`PREDICATES`)."""
    if name == EGO:
        return EGO
    words = name.split(" ")
    if words[0] in ORDINALS:
        words = words[1:]
    if words[0] == "oncoming":
        words = words[1:]
    head = " ".join(words[:2]) if words[:2] == ["traffic", "light"] else words[0]
    if head not in PREDICATES:
        raise ValueError(f"name {name!r} has no class noun of {sorted(PREDICATES)}")
    return head


def mirror(text: str) -> str:
    """Swap left and right (distractors that flip a side)."""
    out = []
    for w in text.split(" "):
        out.append({"left": "right", "right": "left"}.get(w, w))
    return " ".join(out)


def statement_text(name: str, predicate: str) -> str:
    return f"{name} {predicate}"


def join(statements: list[str]) -> str:
    return SEP.join(statements)


def parse_entry(text: str, names) -> dict[str, str]:
    """Entry text -> {name: predicate}, names matched longest first among ``names`` (+ ego).

    Statements whose name is unknown or whose predicate is not in the name's class vocabulary are skipped.
    """
    known = sorted(set(names) | {EGO}, key=len, reverse=True)
    out: dict[str, str] = {}
    for part in (text or "").split(";"):
        part = " ".join(part.split())
        for name in known:
            if part.startswith(name + " "):
                pred = part[len(name) + 1:]
                if pred in PREDICATES[class_of(name)] and name not in out:
                    out[name] = pred
                break
    return out


def read_states(texts: list[str], names) -> list[dict[str, str]]:
    """What holds at each entry (oldest first): its statements, plus the last static statement of every
    object the entry does not mention (a static fact holds until the object gets a new statement)."""
    held: dict[str, str] = {}
    out = []
    for text in texts:
        now = parse_entry(text, names)
        for name, pred in now.items():
            held[name] = pred
        out.append({**{n: p for n, p in held.items() if p in STATIC_PREDICATES and n not in now}, **now})
    return out
