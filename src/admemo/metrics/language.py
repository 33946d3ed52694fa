"""Question-answering and format metrics: MCQ accuracy and decode success rate."""

from __future__ import annotations

import numpy as np


def mcq_correct(chosen: np.ndarray, correct: np.ndarray) -> np.ndarray:
    """Per answer: is it right? chosen (C, K) option index, -1 = unparsed (wrong);
    correct (C, O) bool, several True where options tie. Returns (C, K) bool."""
    chosen, correct = np.asarray(chosen), np.asarray(correct, bool)
    if chosen.ndim != 2 or correct.ndim != 2 or len(chosen) != len(correct):
        raise ValueError(f"chosen (C, K) and correct (C, O) must agree, got {chosen.shape} and {correct.shape}")
    ok = (chosen >= 0) & (chosen < correct.shape[1])
    picked = np.take_along_axis(correct, np.clip(chosen, 0, correct.shape[1] - 1), 1)
    return ok & picked


def mcq_accuracy(chosen: np.ndarray, correct: np.ndarray) -> float:
    """Fraction of (clip, rollout) answers that pick any correct option; NaN with no questions."""
    r = mcq_correct(chosen, correct)
    return float(r.mean()) if r.size else float("nan")


def decode_success_rate(ok: np.ndarray) -> float:
    """Fraction of outputs that decoded (bool array of any shape); NaN when empty."""
    ok = np.asarray(ok, bool)
    return float(ok.mean()) if ok.size else float("nan")
