"""Configuration of the tiny VLA (the embedded default backend), a ``transformers`` config.

``TinyVLAConfig`` is a :class:`transformers.PreTrainedConfig` with ``model_type = "admemo_tiny_vla"``,
registered with ``AutoConfig`` on ``import admemo`` (``admemo.models.registry``), so a saved tiny
model's ``config.json`` names its type and ``AutoConfig.from_pretrained(dir)`` reads it.

Model directories saved before this (a plain JSON of the same fields, no ``model_type``) still load:
:meth:`TinyVLAConfig.from_legacy_json` reads them, and saving such a model again writes the new format.
A ``config.json`` without the image-encoder fields (``vision_pool``, ``vision_center``: saved before
those fields existed) loads with the encoder it was trained with (``LEGACY_VISION``).
"""

from __future__ import annotations

import json
from pathlib import Path

from huggingface_hub.dataclasses import strict
from transformers import PreTrainedConfig

from admemo.errors import AdmemoError

LEGACY_KEYS = ("vocab_size", "hidden_size", "num_layers", "num_heads", "intermediate_size", "max_positions",
               "image_height", "image_width", "visual_tokens_per_frame", "n_bins", "traj_stride", "hist_stride")
"""The fields of the pre-``transformers`` tiny config.json (all ints)."""

LEGACY_VISION = {"vision_pool": "avg", "vision_center": False}
"""The image encoder of models saved before ``vision_pool`` / ``vision_center`` existed."""


TINY_MODEL = dict(hidden_size=96, num_layers=3, num_heads=4, intermediate_size=256)
"""Sizes of the tiny VLA of the CPU reproductions (``SFTConfig.tiny`` of ``admemo reproduce --preset quick|standard``)."""


@strict
class TinyVLAConfig(PreTrainedConfig):
    """Sizes of the tiny VLA. The decoder is a Llama-style ``transformers`` model, random init."""

    model_type = "admemo_tiny_vla"

    vocab_size: int = 0
    """Set from the tokenizer."""
    hidden_size: int = 128
    """Width of the decoder and of the visual tokens."""
    num_layers: int = 4
    """Decoder layers."""
    num_heads: int = 4
    """Attention heads (also key/value heads)."""
    intermediate_size: int = 384
    """MLP width of the decoder."""
    max_positions: int = 1024
    """Longest prompt + response (tokens, visual tokens included)."""
    image_height: int = 64
    """Frame height (pixels) the model is built for."""
    image_width: int = 128
    """Frame width (pixels) the model is built for."""
    visual_tokens_per_frame: int = 4
    """The CNN's output grid (2 x 2) gives this many tokens per frame."""
    vision_pool: str = "max"
    """How the CNN's feature map is pooled to the token grid: ``"max"`` or ``"avg"``. With ``"avg"`` a car a few
    pixels wide is averaged away: the visual tokens varied by 0.5% of their norm across a clip's keyframes and
    the trained decoder ignored the frames (blank frames gave the same memory and trajectories; docs/design.md)."""
    vision_center: bool = True
    """Standardise pixels as (x - 0.5) / 0.25 before the CNN (False: x in [0, 1], the encoder of models saved before
    this field existed)."""
    n_bins: int = 128
    """Trajectory token bins."""
    traj_stride: int = 8
    """Control points every traj_stride * 0.1 s (8 -> 8 controls -> 16 future tokens)."""
    hist_stride: int = 5
    """History poses kept every hist_stride * 0.1 s (5 -> 3 deltas -> 6 history tokens)."""
    pad_token_id: int | None = None
    """Tokenizer ids, set from the tokenizer when the model is built."""
    bos_token_id: int | None = None
    eos_token_id: int | None = None
    image_token_id: int | None = None
    tie_word_embeddings: bool = True
    """The output head shares the input embeddings."""

    def validate_architecture(self):
        """Part of the ``@strict`` validation: sizes that cannot build a model."""
        for k in ("hidden_size", "num_layers", "num_heads", "intermediate_size", "max_positions", "image_height",
                  "image_width", "visual_tokens_per_frame", "n_bins", "traj_stride", "hist_stride"):
            if getattr(self, k) < 1:
                raise ValueError(f"TinyVLAConfig.{k} must be >= 1, got {getattr(self, k)}")
        if self.hidden_size % self.num_heads:
            raise ValueError(f"TinyVLAConfig.hidden_size ({self.hidden_size}) must be a multiple of num_heads ({self.num_heads})")
        if self.vision_pool not in ("max", "avg"):
            raise ValueError(f"TinyVLAConfig.vision_pool must be 'max' or 'avg', got {self.vision_pool!r}")
        g = round(self.visual_tokens_per_frame ** 0.5)
        if g * g != self.visual_tokens_per_frame:
            raise ValueError(f"TinyVLAConfig.visual_tokens_per_frame must be a square (a g x g grid), got {self.visual_tokens_per_frame}")

    @classmethod
    def from_overrides(cls, overrides: dict) -> "TinyVLAConfig":
        """The defaults with ``overrides`` (``--tiny KEY VALUE ...``); AdmemoError on an unknown key or bad size.

        The keys are the sizes and the image encoder's ``vision_pool`` / ``vision_center`` (the command line's
        ``--tiny`` takes integers only, so those two are set from Python)."""
        known = (set(LEGACY_KEYS) - {"vocab_size"}) | set(LEGACY_VISION)  # the vocabulary and token ids come from the tokenizer
        unknown = sorted(set(overrides) - known)
        if unknown:
            raise AdmemoError(f"--tiny: unknown TinyVLAConfig keys {unknown} (known: {sorted(known)})")
        try:
            return cls(**overrides)
        except Exception as e:  # the @strict validation (StrictDataclass...Error) names the field
            raise AdmemoError(f"--tiny: {' '.join(str(e).split())}") from e

    @staticmethod
    def is_legacy_json(d: dict) -> bool:
        """A config.json written before the tiny model became a ``transformers`` model."""
        return "model_type" not in d and set(d) <= set(LEGACY_KEYS) and "visual_tokens_per_frame" in d

    @classmethod
    def from_legacy_json(cls, path: Path) -> "TinyVLAConfig":
        d = json.loads(Path(path).read_text())
        if not cls.is_legacy_json(d):
            raise AdmemoError(f"{path}: not a legacy tiny config (keys {sorted(d)})")
        return cls(**d, **LEGACY_VISION)


from admemo.models.registry import register_auto_classes  # noqa: E402

register_auto_classes()
