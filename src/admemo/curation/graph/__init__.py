"""Decision-graph curation of general driving clips (App. D.2) as typed, stored, resumable stages.

``curate_clip(clip, annotator, workdir=None, ...)`` -> the labelled clip, or :class:`CurationSkip`.
Annotators: :func:`~admemo.curation.graph.annotators.make_annotator` (``rule``, ``openai``).
Docs: docs/curation-graph.md.
"""

from admemo.curation.allway import CurationSkip
from admemo.curation.graph.annotators import make_annotator
from admemo.curation.graph.pipeline import MEMORY_VARIANTS, curate_clip, keyframe_plan, select_question, with_memory_variant

__all__ = ["MEMORY_VARIANTS", "CurationSkip", "curate_clip", "keyframe_plan", "make_annotator", "select_question",
           "with_memory_variant"]
