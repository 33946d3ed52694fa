"""Clip-level bootstrap of ratio metrics, and the paired bootstrap of a difference between two rows.

Every metric of App. B.1 (and MCQ accuracy, memory fidelity, reader accuracy) is a ratio
``sum(s) / sum(c)`` of per-unit sums ``s`` and counts ``c``. Units inside a clip are correlated
(keyframes of one clip, the K rollouts of one question), so the bootstrap resamples **clips**
with replacement: one draw is a vector of ``C`` clip indices, and a clip's sums and counts move
together. Percentile intervals (the paper does not give a CI method; this choice is recorded in
``docs/design.md``).

Paired comparison: two rows (e.g. "AD-Memo (SFT only)" vs "No mem. (SFT only)") evaluated on the
same clips are resampled with the **same** clip indices, so the clip-to-clip variance that both
rows share cancels in their difference. A difference is called significant only when its 95% CI
excludes 0; otherwise tables say "no significant difference at this scale".

Determinism: a draw depends only on ``(seed, number of clips, n_boot)`` (numpy PCG64), so the same
inputs give the same intervals on any machine.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

NO_DIFF = "no significant difference at this scale"
_CHUNK_ELEMS = 4_000_000  # draws x clips per vectorised block (int64: 32 MB)


def clip_sums(sums: np.ndarray, counts: np.ndarray, clip_index: np.ndarray,
              clips: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per-unit (sum, count) arrays (N,) -> per-clip ones.

    clip_index (N,): the clip of each unit. ``clips`` fixes the clip universe and its order (clips
    with no unit get (0, 0)); default: the sorted unique ``clip_index``. Returns (clips (C,),
    sums (C,), counts (C,)). Raises ValueError when a unit's clip is not in ``clips``.
    """
    sums, counts, clip_index = np.asarray(sums, float), np.asarray(counts, float), np.asarray(clip_index)
    if not (sums.shape == counts.shape == clip_index.shape) or sums.ndim != 1:
        raise ValueError(f"sums, counts, clip_index must be equal (N,) arrays, got {sums.shape}, {counts.shape}, "
                         f"{clip_index.shape}")
    clips = np.unique(clip_index) if clips is None else np.asarray(clips)
    order = np.argsort(clips, kind="stable")
    sorted_clips = clips[order]
    if len(clip_index) and not len(clips):
        raise ValueError(f"clip ids {clip_index[:5].tolist()} are not in the given (empty) clip universe")
    pos = np.clip(np.searchsorted(sorted_clips, clip_index), 0, max(len(clips) - 1, 0))
    miss = sorted_clips[pos] != clip_index if len(clip_index) else np.zeros(0, bool)
    if miss.any():
        bad = clip_index[miss]
        raise ValueError(f"clip ids {bad[:5].tolist()} are not in the given clip universe")
    idx = order[pos]
    return clips, np.bincount(idx, sums, len(clips)), np.bincount(idx, counts, len(clips))


def draw_indices(n_clips: int, n_boot: int, seed: int = 0):
    """Yield blocks (b, n_clips) of resampled clip indices, ``n_boot`` rows in all, from one seeded stream.

    The blocks concatenate to ``np.random.default_rng(seed).integers(0, n_clips, (n_boot, n_clips))``
    row by row (numpy draws bounded integers sequentially), so the result does not depend on the block size.
    """
    if n_clips <= 0 or n_boot <= 0:
        return
    rng = np.random.default_rng(seed)
    step = max(1, _CHUNK_ELEMS // n_clips)
    for b0 in range(0, n_boot, step):
        yield rng.integers(0, n_clips, (min(step, n_boot - b0), n_clips))


def ratio_draws(pairs: dict[str, tuple[np.ndarray, np.ndarray]], n_boot: int = 1000,
                seed: int = 0) -> dict[str, np.ndarray]:
    """Bootstrap draws (n_boot,) of ``sum(s[idx]) / sum(c[idx])`` for each metric.

    pairs: name -> per-clip (sums (C,), counts (C,)), all over the same C clips; every metric uses
    the same clip indices in a draw. A draw whose count is 0 is NaN.
    """
    if not pairs:
        return {}
    n = {len(s) for s, _ in pairs.values()} | {len(c) for _, c in pairs.values()}
    if len(n) != 1:
        raise ValueError(f"per-clip arrays of different lengths {sorted(n)}: metrics must share the clip universe")
    n_clips = n.pop()
    S = np.stack([np.asarray(s, float) for s, _ in pairs.values()])  # (m, C)
    Cn = np.stack([np.asarray(c, float) for _, c in pairs.values()])
    out = np.full((len(pairs), n_boot), np.nan)
    b0 = 0
    for idx in draw_indices(n_clips, n_boot, seed):
        s, c = S[:, idx].sum(-1), Cn[:, idx].sum(-1)  # (m, b)
        with np.errstate(invalid="ignore", divide="ignore"):
            out[:, b0:b0 + len(idx)] = np.where(c > 0, s / np.where(c > 0, c, 1), np.nan)
        b0 += len(idx)
    return dict(zip(pairs, out))


def percentile_ci(draws: np.ndarray, level: float = 0.95) -> tuple[float, float]:
    """Percentile interval of the finite draws; (nan, nan) when there are none."""
    v = np.asarray(draws, float)
    v = v[np.isfinite(v)]
    if not len(v):
        return (math.nan, math.nan)
    a = 100 * (1 - level) / 2
    return (float(np.percentile(v, a)), float(np.percentile(v, 100 - a)))


def ratio(sums: np.ndarray, counts: np.ndarray) -> float:
    c = float(np.sum(counts))
    return float(np.sum(sums) / c) if c > 0 else math.nan


def bootstrap_cis(pairs: dict[str, tuple[np.ndarray, np.ndarray]], n_boot: int = 1000, seed: int = 0,
                  level: float = 0.95) -> dict[str, tuple[float, float]]:
    """name -> percentile CI of the ratio metric, resampling clips (per-clip (sums, counts) inputs)."""
    return {k: percentile_ci(v, level) for k, v in ratio_draws(pairs, n_boot, seed).items()}


@dataclass(frozen=True)
class PairedDiff:
    """Difference ``a - b`` of a ratio metric between two rows on the same clips."""

    diff: float
    ci: tuple[float, float]
    n_clips: int
    level: float = 0.95

    @property
    def significant(self) -> bool:
        """The CI excludes 0 (False when the CI is undefined)."""
        lo, hi = self.ci
        return bool(np.isfinite(lo) and np.isfinite(hi) and (lo > 0 or hi < 0))

    def to_dict(self) -> dict:
        return {"diff": self.diff, "ci95": list(self.ci), "significant": self.significant, "n_clips": self.n_clips}


def paired_bootstrap(a: tuple[np.ndarray, np.ndarray], b: tuple[np.ndarray, np.ndarray], n_boot: int = 1000,
                     seed: int = 0, level: float = 0.95) -> PairedDiff:
    """Paired clip bootstrap of ``ratio(a) - ratio(b)``.

    a, b: per-clip (sums (C,), counts (C,)) of the two rows, clip ``i`` the same clip in both (use
    :func:`align_clips`). Each draw uses the same resampled clip indices for both rows; draws where
    either ratio is undefined are dropped.
    """
    if len(a[0]) != len(b[0]):
        raise ValueError(f"paired rows need the same clips: {len(a[0])} vs {len(b[0])} clips")
    d = ratio_draws({"a": a, "b": b}, n_boot, seed)
    return PairedDiff(ratio(*a) - ratio(*b), percentile_ci(d["a"] - d["b"], level), len(a[0]), level)


def align_clips(*rows: tuple[np.ndarray, np.ndarray, np.ndarray]) -> list[tuple[np.ndarray, np.ndarray]]:
    """Rows given as (clips, sums, counts) -> per-clip (sums, counts) over the union of their clips
    (a clip missing from a row contributes (0, 0) there)."""
    universe = np.unique(np.concatenate([np.asarray(r[0]) for r in rows]))
    return [clip_sums(s, c, ids, universe)[1:] for ids, s, c in rows]


def difference_table(rows: dict[str, dict[str, tuple[np.ndarray, np.ndarray]]], pairs: list[tuple[str, str]],
                     metrics: list[str] | None = None, n_boot: int = 1000, seed: int = 0,
                     rates: set[str] | frozenset[str] = frozenset()) -> str:
    """Markdown table of row-vs-row differences with paired 95% CIs.

    rows: row name -> metric -> per-clip (sums (C,), counts (C,)), every row over the same C clips.
    pairs: (row a, row b) comparisons, each shown as ``a - b``. ``rates``: metrics printed in
    percentage points. A CI that includes 0 is printed with "no significant difference at this scale".
    """
    metrics = metrics or sorted({m for r in rows.values() for m in r})
    lines = ["| comparison | metric | difference | 95% CI (paired bootstrap over clips) | verdict |",
             "|---|---|---|---|---|"]
    for a, b in pairs:
        for m in metrics:
            if m not in rows[a] or m not in rows[b]:
                continue
            p = paired_bootstrap(rows[a][m], rows[b][m], n_boot, seed)
            k = 100.0 if m in rates else 1.0
            unit = " pp" if m in rates else ""
            if not np.isfinite(p.diff):
                lines.append(f"| {a} − {b} | {m} | N/A | N/A | N/A |")
                continue
            verdict = (f"{a} {'higher' if p.diff > 0 else 'lower'}" if p.significant else NO_DIFF)
            lines.append(f"| {a} − {b} | {m} | {k * p.diff:+.3f}{unit} | [{k * p.ci[0]:+.3f}, {k * p.ci[1]:+.3f}] | "
                         f"{verdict} |")
    return "\n".join(lines)
