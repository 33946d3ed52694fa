"""The annotator interface: one method per judgement stage of the decision-graph curation.

Each method takes the stage's typed input (:mod:`admemo.curation.graph.schemas`; frames as PNG bytes
per camera in ``inp.images``) and returns the typed output. ``gt`` (:class:`GroundTruth`) is the clip
and keyframe being curated: the ``rule`` backend answers from it (tracks, map, future trajectory);
model backends (``openai``) must judge from the input alone and may use ``gt`` only for frames they
need beyond ``inp.images`` (e.g. earlier frames of the video).

The pipeline checks every answer (final action vs. the ground-truth future, graph lint, question
verification) and asks again with ``inp.feedback`` set when a check fails; a backend should read it.
Answers must be deterministic for a given input where the backend allows (the stored stage files
make a run resumable, see :mod:`admemo.curation.graph.pipeline`).

``merge`` has a default (the deterministic merge of :mod:`admemo.curation.graph.merge`); a model
backend may override it with a model call but must return both variants.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass

from admemo.curation.graph import schemas as s
from admemo.schema.clip import Clip


@dataclass(frozen=True)
class GroundTruth:
    """The clip being curated and the timeline index of the keyframe (None for clip-level stages)."""

    clip: Clip
    index: int | None = None


class Annotator(ABC):
    """Backend of the judgement stages. ``name`` is recorded in ``clip.meta["annotator"]``."""

    name: str = "?"

    @abstractmethod
    def ground(self, inp: s.GroundingInput, gt: GroundTruth) -> s.Grounding:
        """Object grounding: detections with stable ids and per-camera 2-D boxes."""

    @abstractmethod
    def associate(self, inp: s.AssociationInput, gt: GroundTruth) -> s.Association:
        """Semantic association: type, state, motion, relation to the ego of each detection."""

    @abstractmethod
    def gather(self, inp: s.EvidenceInput, gt: GroundTruth) -> s.Evidences:
        """Evidence gathering: the facts that affect the ego's action at this keyframe, with rationale."""

    @abstractmethod
    def act(self, inp: s.ActionInput, gt: GroundTruth) -> s.FinalAction:
        """Final action: the ego's next action in words; its class must equal ``inp.target``."""

    @abstractmethod
    def build_graph(self, inp: s.GraphInput, gt: GroundTruth) -> s.DecisionGraph:
        """Decision graph: evidence nodes + the action node (id ``schemas.ACTION_NODE``), edges with a
        category from ``schemas.EDGE_CATEGORIES`` and a non-empty rationale."""

    @abstractmethod
    def describe(self, inp: s.DescribeInput, gt: GroundTruth) -> s.MemoryDraft:
        """Memory of a graph keyframe: the ego's observed motion (``inp.ego``) first, then one statement per
        object in ``inp.connected`` (evidence ids connected to the final action), and the CoT."""

    @abstractmethod
    def fill(self, inp: s.FillInput, gt: GroundTruth) -> s.MemoryDraft:
        """Memory of a keyframe between graphs, from the anchors ``inp.prev`` / ``inp.next``."""

    def merge(self, inp: s.MergeInput, gt: GroundTruth) -> s.MergedMemory:
        """Merged (stable names, static facts once) and unmerged memory of the clip."""
        from admemo.curation.graph.merge import merge_drafts

        return merge_drafts(inp.drafts)

    @abstractmethod
    def write_question(self, inp: s.QuestionInput, gt: GroundTruth) -> s.QuestionDraft:
        """A six-option question of kind ``inp.kind`` answerable from ``inp.memory``; ``correct`` lists every
        option that holds (one or more)."""

    @abstractmethod
    def verify_question(self, inp: s.VerifyInput, gt: GroundTruth) -> s.Verification:
        """For each option: does it hold given the memory alone? The pipeline keeps a draft only when
        ``supported`` and ``holds`` marks exactly the draft's ``correct`` options."""
