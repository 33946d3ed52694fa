"""Configuration of the tiny VLA (the embedded default backend)."""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass
from pathlib import Path


@dataclass
class TinyVLAConfig:
    """Sizes of the tiny VLA. The decoder is a Llama-style ``transformers`` model, random init."""

    vocab_size: int = 0
    """Set from the tokenizer."""
    hidden_size: int = 128
    num_layers: int = 4
    num_heads: int = 4
    intermediate_size: int = 384
    max_positions: int = 1024
    image_height: int = 64
    image_width: int = 128
    visual_tokens_per_frame: int = 4
    """The CNN's output grid (2 x 2) gives this many tokens per frame."""
    n_bins: int = 128
    """Trajectory token bins."""
    traj_stride: int = 8
    """Control points every traj_stride * 0.1 s (8 -> 8 controls -> 16 future tokens)."""
    hist_stride: int = 5
    """History poses kept every hist_stride * 0.1 s (5 -> 3 deltas -> 6 history tokens)."""

    def save(self, path: Path) -> None:
        Path(path).write_text(json.dumps(dataclasses.asdict(self), indent=2))

    @staticmethod
    def load(path: Path) -> "TinyVLAConfig":
        return TinyVLAConfig(**json.loads(Path(path).read_text()))
