"""The reader's ceiling on general-driving questions: which option the memory alone makes true.

The curation verifies every question against the memory (:func:`admemo.curation.graph.questions.option_holds`, the
one definition of a right answer). :func:`read_option` applies it to the entries a VQA prompt shows (the last T,
oldest first, aged as the prompt stamps them) and answers the first option that holds (-1: none holds, counted
wrong). On the curated memory with a window that holds the whole clip it answers every question right; a shorter
window loses the questions whose ages fall outside it; on a model's own memory it measures whether that memory
*contains* the answer, apart from whether a model can read it (the general world's counterpart of the all-way
stop's rule reader, :mod:`admemo.eval.memory`).

The reader lives in :mod:`admemo.curation.reading` (training and the portability experiment read memory with it
too); this module re-exports it for the evaluation code.
"""

from __future__ import annotations

import numpy as np

from admemo.curation.graph.question_kinds import kind_of_question  # noqa: F401 (re-exported)
from admemo.curation.reading import memory_entries, read_option  # noqa: F401 (re-exported)


def options_only_option(options) -> int:
    """The option a reader that sees **no memory** picks: the one most like the other options (mean
    :class:`difflib.SequenceMatcher` ratio over words; the first on a tie). Where distractors are near misses of the
    correct option (one component changed), the correct option is the centre of its six: with such distractors this
    rule answered 92% of generated and 96% of a dev world's curated hard questions without memory
    (docs/experiments/2026-12-22-general-capabilities.md, E3d); the grid distractors of
    :mod:`admemo.curation.graph.questions` are built to bring it to chance (E4). A reading check's memory effect is
    its gain over this floor, not over 1/6."""
    import difflib
    words = [str(o).split() for o in options]
    score = [np.mean([difflib.SequenceMatcher(None, w, v).ratio() for j, v in enumerate(words) if j != i])
             for i, w in enumerate(words)]
    return int(np.argmax(score)) if words else -1


def _bigrams(option: str) -> set[str]:
    w = ["^"] + str(option).split() + ["$"]
    return {f"{a} {b}" for a, b in zip(w, w[1:])}


class OptionPrior:
    """A second reader that sees no memory: word-bigram log odds of being the correct option, fitted on questions
    (``fit``: Laplace-smoothed counts of each bigram in correct vs wrong options), answering the option with the
    highest sum (the first on a tie). It finds what a model can learn from the option texts over many questions
    (which predicates, orders or sequences tend to be the answer), which a one-question rule like
    :func:`options_only_option` cannot: fitted on 2000 generated questions, it answers 50% of fresh generated hard
    questions and 46-67% of a dev world's curated ones with the grid distractors (31-41% with the near misses;
    docs/experiments/2026-12-22-general-capabilities.md, E4), since many alternatives are implausible for the name;
    with alternatives weighted like the correct values (:mod:`admemo.curation.graph.plausible`) 27% of hard and 29%
    of easy generated questions (E5)."""

    def __init__(self, mcqs=()):
        from collections import Counter
        self.right, self.wrong = Counter(), Counter()
        self.n_right = self.n_wrong = 0
        for q in mcqs:
            for i, o in enumerate(q.options):
                if i in q.correct:
                    self.right.update(_bigrams(o))
                    self.n_right += 1
                else:
                    self.wrong.update(_bigrams(o))
                    self.n_wrong += 1

    def score(self, option: str) -> float:
        return float(sum(np.log((self.right[b] + 1) / (self.n_right + 2)) - np.log((self.wrong[b] + 1) / (self.n_wrong + 2))
                         for b in _bigrams(option)))

    def option(self, options) -> int:
        return int(np.argmax([self.score(o) for o in options])) if len(options) else -1

    def accuracy(self, mcqs) -> float:
        """Share of questions it answers right (NaN: none)."""
        right = [self.option(q.options) in q.correct for q in mcqs]
        return float(np.mean(right)) if right else float("nan")


def options_only_accuracy(mcqs) -> float:
    """Share of questions (:class:`~admemo.schema.clip.MCQ`) :func:`options_only_option` answers right (NaN: none)."""
    right = [options_only_option(q.options) in q.correct for q in mcqs]
    return float(np.mean(right)) if right else float("nan")
