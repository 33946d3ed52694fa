"""Valid replies for every openai-annotator stage, built from the request's JSON schema (its enums say which
ids the model may cite), for the replay server: ``ReplayServer(default=stage_responder())``."""

from __future__ import annotations

import re

from tests.vlm.replay_server import Reply, message_text, ok

_TARGET = re.compile(r"longitudinal '([^']+)', lateral '([^']+)'")
_ALLOWED = re.compile(r"^(#\d+) \([^)]*\): allowed predicates: ([^,\n]+)", re.M)


def _node(schema: dict, path: str) -> dict:
    for part in path.split("."):
        arr = part.endswith("[]")
        schema = schema["properties"][part.removesuffix("[]")]
        schema = schema["items"] if arr else schema
    return schema


def stage_value(name: str, schema: dict, text: str = "") -> dict:
    """A valid output of stage ``name`` (the response_format's name) for ``schema``; ``text`` (the request's
    message text) gives the target motion of ``act`` and the allowed predicates of ``describe`` / ``fill``."""
    enum = lambda path: [x for x in _node(schema, path).get("enum", []) if x]  # noqa: E731
    if name == "ground":
        cam = enum("detections[].boxes[].camera")[0]
        return {"detections": [{"id": "d1", "category": "car", "boxes": [{"camera": cam, "x0": 1, "y0": 1, "x1": 5, "y1": 3}]}]}
    if name == "associate":
        return {"objects": [{"id": i, "type": "car", "motion": "same direction", "relation": "ahead", "state": "moving",
                             "distance_m": 10.0 + k, "speed_mps": None} for k, i in enumerate(enum("objects[].id"))]}
    if name == "gather":
        return {"evidences": [{"id": f"x{k}", "object_id": i, "text": f"car {i} brakes", "relevance": "path",
                               "rationale": "it is in the ego's lane"} for k, i in enumerate(enum("evidences[].object_id"))]}
    if name == "act":
        m = _TARGET.search(text)
        lon, lat = m.groups() if m else ("slow", "keep lane")
        return {"longitudinal": lon, "lateral": lat, "text": f"{lon} and {lat} because of the car ahead"}
    if name == "build_graph":
        ids = enum("nodes[].id")
        return {"nodes": [{"id": i, "kind": "action" if i == "action" else "evidence", "label": i} for i in ids],
                "edges": [{"source": i, "target": "action", "category": "causal", "rationale": "it brakes ahead"}
                          for i in ids if i != "action"]}
    if name in ("describe", "fill"):
        allowed = dict(_ALLOWED.findall(text))
        return {"index": 0, "statements": [{"subject": i, "noun": "x", "predicate": allowed.get(i, "brakes").strip(),
                                            "static": False} for i in enum("statements[].subject")],
                "cot": "The car ahead brakes, so slow."}
    if name in ("object", "past_anchor", "multi_hop"):
        return {"kind": name, "question": "What did the car ahead do?", "correct": [0], "rationale": "it braked",
                "options": [f"It did thing number {k} on the road" for k in range(6)]}
    if name == "verify":
        return {"holds": [True] + [False] * 5, "supported": True, "detail": "memory says it braked"}
    raise KeyError(name)


def stage_responder(delay_s: float = 0.0):
    def respond(body: dict) -> Reply:
        rf = body["response_format"]["json_schema"]
        r = ok(stage_value(rf["name"], rf["schema"], message_text(body)))
        return Reply(r.body, delay_s=delay_s) if delay_s else r
    return respond
