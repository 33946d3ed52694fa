"""Plug-and-play memory (issue 13, the paper's Table 4): write AD-Memo memory for any frame sequence
(:mod:`.frames`, :mod:`.writer`), answer with or without it (:mod:`.answerers`, :mod:`.openai_answerer`),
benchmarks from local copies (:mod:`.benchmarks`, :mod:`.bench`) and the embedded-world experiment
(:mod:`.experiment`). See docs/portability.md."""
