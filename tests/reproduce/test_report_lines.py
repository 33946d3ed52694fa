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
