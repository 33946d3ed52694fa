"""Estimated seconds of the reproductions' stages, by what a stage does: the scheduler's order only.

Measured in a fresh-clone standard all-way run, one thread per stage
(docs/experiments/2026-12-21-standard-reproduction.md). They only order the work (:mod:`admemo.reproduce.stages`: the
longest remaining chain first); a stage's result does not depend on them. The general world's stages use the same
numbers by kind (its SFT rows as AD-Memo's or the mode's, its evals as the all-way evals).
"""

from __future__ import annotations

from admemo.reproduce.stages import DEFAULT_SECONDS

SFT_SECONDS = {"ours": 917.0, "cot": 602.0, "none": 311.0}
"""SFT of a memory mode (AD-Memo's has the memory-writing samples at c1 > 0 on top)."""
MATCHED_SFT_SECONDS = {"steps": 620.0, "c1_0": 470.0}
"""The compute-matched SFT runs: No mem. for AD-Memo's steps, AD-Memo at c1 = 0."""
RL_SECONDS = {"none": 136.0}
"""RL of a memory mode (no memory: shorter responses); other modes :data:`RL_OTHER_SECONDS`."""
RL_OTHER_SECONDS = 400.0
EVAL_SECONDS = {("none", "rl"): 40.0, ("none", "sft"): 37.0}
"""Eval of a (memory mode, trained with) row; others :data:`EVAL_OTHER_SECONDS`."""
EVAL_OTHER_SECONDS = 110.0
HORIZON_EVAL_SECONDS = 30.0
"""One point of the memory-horizon sweep (a few clips)."""
LEARNABILITY_SECONDS = 350.0
PORTABILITY_SECONDS = 86.0
CLOSED_LOOP_SECONDS = 75.0
OTHER_SECONDS = DEFAULT_SECONDS


SFT_OTHER_SECONDS = 600.0


def sft(mode: str, data: str | None = None) -> float:
    """An SFT run of ``mode`` (``data``: a compute-matched run's variant, else the mode's time)."""
    return MATCHED_SFT_SECONDS.get(data or "", SFT_SECONDS.get(mode, SFT_OTHER_SECONDS))


def rl(mode: str) -> float:
    return RL_SECONDS.get(mode, RL_OTHER_SECONDS)


def evaluation(mode: str, trained: str) -> float:
    """The eval of a model trained with memory mode ``mode`` by ``trained`` (sft / rl)."""
    return EVAL_SECONDS.get((mode, trained), EVAL_OTHER_SECONDS)
