"""Paper-style tables (markdown) of metric dicts."""

from __future__ import annotations

import math

from admemo.atomic import num

COLUMNS = [  # key, header, is a rate (shown in %)
    ("min_ade", "minADE ↓", False), ("avg_ade", "Avg. ADE ↓", False), ("ml_ade", "ML. ADE ↓", False),
    ("min_fde", "minFDE ↓", False), ("avg_fde", "Avg. FDE ↓", False), ("ml_fde", "ML. FDE ↓", False),
    ("corner", "Corner ↓", False), ("stop_sr", "Stop SR ↑", True), ("go_sr", "Go SR ↑", True),
    ("d_pos", "Δpos ↓", False), ("d_dur", "Δdur ↓", False), ("roll", "Roll ↓", True),
    ("mcq_acc", "MCQ Acc. ↑", True), ("mcq_acc_letter", "MCQ by letter", True),
    # the question that needs memory and the frames-only checks (admemo.eval.question_time; not in the paper)
    ("mcq_acc_wait", "MCQ needs mem. ↑", True), ("mcq_acc_blank", "MCQ blank frames", True),
    ("mcq_acc_wait_blank", "MCQ needs mem., blank frames", True),
    ("decode_rate", "Decode ↑", True),
    # memory itself (admemo.eval.memory; not in the paper)
    ("memory_fidelity", "Mem. fidelity ↑", True), ("memory_exact", "Mem. exact ↑", True),
    ("memory_invented", "Mem. invented ↓", True), ("memory_arrivals", "Mem. arrivals ↑", True),
    ("reader_acc_own", "Reader (own mem.) ↑", True),
    ("reader_acc_reference", "Reader (ref. mem.) ↑", True),
]
RATE_KEYS = frozenset(k for k, _, rate in COLUMNS if rate)
"""Metrics shown in % (differences of them in percentage points)."""


def fmt(v: float | None, rate: bool, ci: tuple[float | None, float | None] | None = None) -> str:
    """A metric (and its CI) as a table cell; None (a NaN read back from strict JSON) or NaN is N/A."""
    v = num(v)
    if math.isnan(v):
        return "N/A"
    s = f"{100 * v:.2f}%" if rate else f"{v:.3f}"
    ci = None if ci is None else tuple(num(c) for c in ci)
    if ci is not None and not any(math.isnan(c) for c in ci):
        lo, hi = ci
        s += f" [{100 * lo:.1f}, {100 * hi:.1f}]" if rate else f" [{lo:.3f}, {hi:.3f}]"
    return s


def markdown_table(rows: dict[str, dict[str, float]], keys: list[str] | None = None,
                   cis: dict[str, dict[str, tuple[float, float]]] | None = None) -> str:
    """rows: name -> metrics. ``keys`` picks columns (default: those present in any row)."""
    cols = [c for c in COLUMNS if (keys is None and any(c[0] in r for r in rows.values())) or (keys and c[0] in keys)]
    lines = ["| | " + " | ".join(h for _, h, _ in cols) + " |", "|---|" + "---|" * len(cols)]
    for name, r in rows.items():
        ci = (cis or {}).get(name, {})
        lines.append(f"| {name} | " + " | ".join(fmt(r.get(k, float("nan")), rate, ci.get(k)) for k, _, rate in cols) + " |")
    return "\n".join(lines)
