"""admemo.atomic: an output is whole or absent; an OSError names the file."""

import errno

import pytest

from admemo.atomic import OutputError, atomic_output, write_text


def test_failure_leaves_no_partial_file_and_names_the_target(tmp_path):
    target = tmp_path / "stats.json"
    target.write_text("old")
    with pytest.raises(OutputError, match=r"stats.json: could not be written \(out of disk space\)"):
        with atomic_output(target) as tmp:
            tmp.write_text("half")
            raise OSError(errno.ENOSPC, "No space left on device")
    assert target.read_text() == "old" and sorted(p.name for p in tmp_path.iterdir()) == ["stats.json"]


def test_other_errors_pass_through_and_success_replaces(tmp_path):
    with pytest.raises(KeyError):
        with atomic_output(tmp_path / "a.png") as tmp:
            assert tmp.suffix == ".png"  # savefig picks the format from the suffix
            tmp.write_bytes(b"x")
            raise KeyError("x")
    assert not list(tmp_path.iterdir())
    write_text(tmp_path / "a.txt", "new")
    assert (tmp_path / "a.txt").read_text() == "new"


def _no_constants(name):
    raise ValueError(f"not strict JSON: {name}")


def test_metrics_with_nan_round_trip_as_null_in_strict_json(tmp_path):
    import json
    import math

    import numpy as np

    from admemo.atomic import num, write_json, write_jsonl
    metrics = {"metrics": {"mcq_acc": float("nan"), "avg_ade": np.float32(1.5), "stop_sr": -math.inf},
               "ci95": {"mcq_acc": [float("nan"), float("nan")], "avg_ade": np.array([1.0, 2.0])}, "clips": np.int64(3)}
    write_json(tmp_path / "metrics.json", metrics)
    back = json.loads((tmp_path / "metrics.json").read_text(), parse_constant=_no_constants)
    assert back == {"metrics": {"mcq_acc": None, "avg_ade": 1.5, "stop_sr": None},
                    "ci95": {"mcq_acc": [None, None], "avg_ade": [1.0, 2.0]}, "clips": 3}
    assert math.isnan(num(back["metrics"]["mcq_acc"])) and num(back["metrics"]["avg_ade"]) == 1.5
    write_jsonl(tmp_path / "rows.jsonl", [{"a": float("nan")}, {"a": 1}])
    assert [json.loads(line, parse_constant=_no_constants) for line in (tmp_path / "rows.jsonl").read_text().splitlines()] \
        == [{"a": None}, {"a": 1}]


def test_one_json_writer():
    """Every module writes JSON outputs with admemo.atomic's writer (the training one is the same function)."""
    from admemo import atomic
    from admemo.eval import evaluate
    from admemo.training import common, learnability, pretrain
    assert common.write_json is atomic.write_json
    assert evaluate.write_json is atomic.write_json and evaluate.write_jsonl is atomic.write_jsonl
    assert learnability.write_json is atomic.write_json and pretrain.write_json is atomic.write_json


def test_tables_read_null_as_not_a_number():
    from admemo.eval.general.report import _m, _pct, _pp
    from admemo.metrics.table import fmt
    assert fmt(None, True) == "N/A" and fmt(0.5, True, (None, None)) == "50.00%"
    assert fmt(0.5, True, (0.25, 0.75)) == "50.00% [25.0, 75.0]"
    assert _pct(None) == "N/A" and _pct(0.5, [None, 0.6]) == "50.0%"
    assert _pp({"diff": None, "ci95": [None, None]}) == "N/A" and _m({"diff": 0.1, "ci95": [None, 0.2]}) == "N/A"


def test_closed_loop_row_reads_a_metrics_file_with_null(tmp_path):
    import json

    from admemo.atomic import write_json
    from admemo.closedloop.evaluate import COLUMNS, markdown_row
    summary = {"episodes": 2, **{k: {"value": float("nan"), "ci95": [float("nan")] * 2} for k, _ in COLUMNS}}
    write_json(tmp_path / "metrics.json", summary)
    row = markdown_row("m", json.loads((tmp_path / "metrics.json").read_text()))
    assert row == markdown_row("m", summary) and "N/A" in row
