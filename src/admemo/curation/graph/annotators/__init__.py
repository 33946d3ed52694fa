"""Annotator backends of the decision-graph curation: ``rule`` (ground truth, offline default) and ``openai``
(any OpenAI-compatible endpoint; :mod:`admemo.curation.graph.annotators.openai`)."""

from __future__ import annotations

from admemo.curation.graph.annotators.base import Annotator, GroundTruth

ANNOTATORS = ("rule", "openai")

__all__ = ["ANNOTATORS", "Annotator", "GroundTruth", "make_annotator"]


def make_annotator(name: str, **kw) -> Annotator:
    """The backend called ``name`` with its keyword options (e.g. ``endpoint``, ``model`` for openai)."""
    if name == "rule":
        from admemo.curation.graph.annotators.rule import RuleAnnotator

        return RuleAnnotator(**kw)
    if name == "openai":
        from admemo.curation.graph.annotators.openai import OpenAIAnnotator

        return OpenAIAnnotator(**kw)
    from admemo.errors import AdmemoError

    raise AdmemoError(f"unknown annotator {name!r}; one of {ANNOTATORS}")
