"""Question-answering and format metrics: MCQ accuracy and decode success rate.

``correct`` is always a *bool mask* (C, O): row c marks the right options of question c (several
True where options tie); questions with fewer than O options are padded with False, so any number
of options per question works. Correct answers given as option *indices* are turned into that
mask with :func:`correct_mask`; an integer array passed as a mask is refused (read as a mask,
``[[0, 2]]`` would mean "option 1 is right", silently wrong).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np


def correct_mask(correct: Sequence[Sequence[int]], n_options: Sequence[int]) -> np.ndarray:
    """(C, O) bool mask from per-question correct option indices, O = max(n_options) (0 if no question).

    correct[c]: indices into question c's options; n_options[c]: how many options it has.
    """
    if len(correct) != len(n_options):
        raise ValueError(f"correct_mask: {len(correct)} answer lists for {len(n_options)} questions")
    o = max((int(n) for n in n_options), default=0)
    mask = np.zeros((len(correct), o), bool)
    for c, (idx, n) in enumerate(zip(correct, n_options)):
        idx = [int(i) for i in idx]
        bad = [i for i in idx if not 0 <= i < n]
        if bad:
            raise ValueError(f"correct_mask: question {c} has {n} options but correct indices {bad}")
        mask[c, idx] = True
    return mask


def _as_mask(correct) -> np.ndarray:
    a = np.asarray(correct)
    if a.dtype != np.bool_:
        raise ValueError(f"mcq_correct must be a (C, O) bool mask of the correct options, got dtype {a.dtype}; "
                         "correct option indices are not a mask (convert them with admemo.metrics.language.correct_mask)")
    return a


def mcq_correct(chosen: np.ndarray, correct: np.ndarray) -> np.ndarray:
    """Per answer: is it right? chosen (C, K) int option index, -1 = unparsed (wrong);
    correct (C, O) bool mask (padded options are False). Returns (C, K) bool."""
    chosen, correct = np.asarray(chosen), _as_mask(correct)
    if chosen.ndim != 2 or correct.ndim != 2 or len(chosen) != len(correct):
        raise ValueError(f"chosen (C, K) and correct (C, O) must agree, got {chosen.shape} and {correct.shape}")
    if chosen.size and not np.issubdtype(chosen.dtype, np.integer):
        raise ValueError(f"mcq_chosen must hold integer option indices (-1 = unparsed), got dtype {chosen.dtype}")
    if correct.shape[1] == 0:
        return np.zeros(chosen.shape, bool)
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
