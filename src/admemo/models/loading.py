"""Load any saved policy directory: the tiny VLA or a Hugging Face VLM (``hf``)."""

from __future__ import annotations

import json
from pathlib import Path


def load_policy(path: str | Path):
    path = Path(path)
    cfg = json.loads((path / "config.json").read_text()) if (path / "config.json").exists() else {}
    if (path / "admemo_hf.json").exists():
        from admemo.models.hf.modeling_hf import HFVLA
        return HFVLA.from_pretrained(path)
    if "visual_tokens_per_frame" in cfg:
        from admemo.models.tiny.modeling_tiny import TinyVLA
        return TinyVLA.from_pretrained(path)
    raise ValueError(f"{path}: not a saved admemo policy (no tiny config.json or admemo_hf.json)")
