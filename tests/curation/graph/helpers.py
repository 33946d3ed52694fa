"""Annotators for the pipeline tests: counting calls, and breaking a stage's first answers."""

from __future__ import annotations

import dataclasses
from collections import Counter

from admemo.curation.graph import schemas as s
from admemo.curation.graph.annotators.rule import RuleAnnotator

METHODS = ("ground", "associate", "gather", "act", "build_graph", "describe", "fill", "merge", "write_question",
           "verify_question")


class Counting(RuleAnnotator):
    """The rule backend, counting calls per method; ``broken[method] = n`` spoils its first n answers."""

    def __init__(self, broken: dict[str, int] | None = None, **kw):
        super().__init__(min_px=0.0, light_px=0.0, **kw)
        self.calls: Counter = Counter()
        self.broken = dict(broken or {})
        self.feedback: list[tuple] = []

    def _spoil(self, method: str, out, inp):
        if getattr(inp, "feedback", ()):
            self.feedback.append((method, inp.feedback))
        if self.broken.get(method, 0) <= 0:
            return out
        self.broken[method] -= 1
        if method == "build_graph":  # a node that is no evidence, an empty rationale, an unknown category
            edges = list(out.edges) + [s.Edge("e99", s.ACTION_NODE, "causal", "ghost")]
            if edges[0]:
                edges[0] = dataclasses.replace(edges[0], rationale=" ", category="because")
            return dataclasses.replace(out, edges=tuple(edges))
        if method == "gather":  # the first evidence twice
            return dataclasses.replace(out, evidences=out.evidences[:1] + out.evidences)
        if method == "act":
            return dataclasses.replace(out, longitudinal="keep" if out.longitudinal != "keep" else "stop")
        if method == "write_question":
            return dataclasses.replace(out, correct=tuple(i for i in range(len(out.options)) if i not in out.correct)[:1])
        return out


for _m in METHODS:
    def _make(m):
        def f(self, inp, gt):
            self.calls[m] += 1
            return self._spoil(m, getattr(RuleAnnotator, m)(self, inp, gt), inp)
        return f
    setattr(Counting, _m, _make(_m))
