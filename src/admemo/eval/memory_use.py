"""Does the agent read its memory? The memory-use check: the same model, the same clips and rollout seed, fed
its clip's curated memory vs another test clip's (``admemo eval --memory-mode reference --memory-from other``).

A model whose outputs do not depend on what memory says cannot show a memory effect, whatever the rows of
Table 1 say: rows trained with and without memory differ in more than memory (their prompts, targets and
training budget per token), so a difference between them is not by itself evidence that memory is read. The
swap keeps everything but the memory's content: the frames, past trajectory, question and the number of entries
per keyframe stay the clip's own; only the text of the entries comes from another clip.

Donor (:func:`other_clip_memory`): clip ``i`` of ``C`` reads the entries of clip ``(i + C // 2) mod C`` at the
same keyframe index (the donor's last entry where the donor is shorter). A fixed derangement, not a random one,
so that the check is the same on every run; ``C // 2`` keeps neighbouring clips (often built from nearby seeds)
apart. Not in the paper (its Table 1 compares rows only).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

from admemo.errors import AdmemoError
from admemo.schema.clip import Clip

ROW = "AD-Memo (SFT+ref. mem)"
"""The row the check pairs with: the same model and rollout seed with its clips' own curated memory."""
TAG = "sft_ours_reference_other"
"""Eval directory (under OUT/eval) of the same model with another clip's curated memory."""
SWAPPED = "AD-Memo (SFT+other clip's ref. mem)"


def other_clip_memory(clips: list[Clip]) -> list[Clip]:
    """The clips with every keyframe's curated memory taken from another clip (module docstring); at least 2."""
    n = len(clips)
    if n < 2:
        raise AdmemoError(f"--memory-from other needs at least 2 clips to swap memory between, got {n}")
    out = []
    for i, c in enumerate(clips):
        donor = clips[(i + n // 2) % n].keyframes
        if not donor:
            raise AdmemoError(f"--memory-from other: clip {clips[(i + n // 2) % n].clip_id!r} has no keyframes")
        kfs = tuple(dataclasses.replace(kf, memory=donor[min(j, len(donor) - 1)].memory) for j, kf in enumerate(c.keyframes))
        out.append(dataclasses.replace(c, keyframes=kfs))
    return out


def memory_use_section(out: Path, row_tags: dict[str, str], seed: int = 0, n_boot: int = 1000) -> str:
    """tables.md section "Memory-use check": :data:`ROW` minus the same model with another clip's memory, on the
    paper's keyframes (Avg. ADE, Go SR, Stop SR, Roll, MCQ) and on the co-waiting keyframes (Avg. ADE, Go SR, Delta_dur)."""
    from admemo.eval.claims import WAITING_FILE, aligned_rows, claims_markdown, claims_table
    from admemo.eval.evaluate import WAITING_METRICS
    from admemo.metrics.bootstrap import paired_bootstrap
    from admemo.metrics.predictions import clip_metric_sums, load_predictions

    tags = {**row_tags, SWAPPED: TAG}
    claim = (ROW, SWAPPED, ("avg_ade", "go_sr", "stop_sr", "roll", "mcq_acc"))
    table = aligned_rows({n: clip_metric_sums(load_predictions(out / "eval" / tags[n] / "predictions.npz"))
                          for n in (ROW, SWAPPED)}, claim[2])
    before = claims_markdown(table, (claim,), n_boot, seed)
    waiting = claims_table(out, tags, ((ROW, SWAPPED, ("avg_ade", "go_sr", "d_dur")),), WAITING_FILE, WAITING_METRICS,
                           n_boot, seed) if (out / "eval" / TAG / WAITING_FILE).exists() else ""
    reads = {}
    for m, better in (("mcq_acc", 1), ("avg_ade", -1), ("go_sr", 1)):
        d = paired_bootstrap(table[ROW][m], table[SWAPPED][m], n_boot, seed)
        reads[m] = d.significant and better * d.diff > 0
    verdict = ("**the driving reads memory**: with its clip's memory the model drives better on the paper's keyframes"
               if reads["avg_ade"] or reads["go_sr"] else
               "**no significant effect of memory's content on driving**: a memory effect on driving cannot show in the "
               "tables at this scale")
    answer = "the answers read memory" if reads["mcq_acc"] else "the answers do not read memory (no significant effect)"
    return (f"## Memory-use check (the same SFT model with its clip's curated memory vs another clip's)\n\n"
            f"{verdict}; {answer}.\n\nKeyframes before the GT stop:\n\n{before}\n\n"
            + (f"Co-waiting keyframes (Table 1b):\n\n{waiting}\n\n" if waiting else ""))
