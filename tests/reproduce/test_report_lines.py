"""Report lines read values back from strict JSON, where an undefined metric is null: they print "N/A" for it
instead of raising, and the numbers otherwise."""

from admemo.reproduce.allway_report import pct, perception_line
from admemo.reproduce.general_report import _fmt_rate


def _check(state_acc, ci, diff_ci):
    return {"clips": 4, "keyframes": 40, "state_acc": state_acc, "state_acc_blank": 0.25,
            "ci95": {"state_acc": ci}, "frames_gain": {"diff": 0.5, "ci95": diff_ci, "significant": True}}


def test_pct_formats_numbers_and_null():
    assert pct(0.123) == "12.3" and pct(0.5, "+.1f") == "+50.0"
    assert pct(None) == "N/A" and pct(float("nan")) == "N/A"


def test_perception_line_with_values_and_with_nulls():
    line = perception_line(_check(0.75, [0.6, 0.9], [0.2, 0.8]))
    assert "75.0% [60.0, 90.0] with the frames" in line and "+50.0 pp [+20.0, +80.0]" in line
    line = perception_line(_check(None, [None, None], [None, None]))
    assert "N/A% [N/A, N/A] with the frames" in line and "the model reads its frames" in line


def test_general_rate_leaves_out_a_null_interval():
    assert _fmt_rate(0.5, [0.25, 0.75]) == "50.00% [25.0, 75.0]"
    assert _fmt_rate(0.5, [None, 0.75]) == "50.00%"
    assert _fmt_rate(None, [0.1, 0.2]) == "N/A"


def _fmt_rate_before(v, ci) -> str:
    """general_report._fmt_rate as it was written before it called allway_report.pct."""
    import numpy as np

    from admemo.atomic import num
    v = num(v)
    if not np.isfinite(v):
        return "N/A"
    finite = ci is not None and len(ci) == 2 and all(np.isfinite([num(c) for c in ci]))
    return f"{100 * v:.2f}%" + (f" [{100 * num(ci[0]):.1f}, {100 * num(ci[1]):.1f}]" if finite else "")


def test_fmt_rate_prints_what_it_printed_before_pct():
    nan, inf = float("nan"), float("inf")
    values = [0.0, 0.5, 0.12345, 1.0, 0.99995, -0.25, None, nan, inf]
    cis = [None, [0.1, 0.9], [0.04449, 0.95551], [None, 0.5], [0.2, nan], [inf, 0.3], [0.1], []]
    for v in values:
        for ci in cis:
            assert _fmt_rate(v, ci) == _fmt_rate_before(v, ci), (v, ci)
