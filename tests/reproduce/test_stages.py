"""The stage runner: critical-path order, workers that take the next ready stage, failure, resume."""

import json
import os
import time

import pytest

from admemo.errors import AdmemoError
from admemo.reproduce.stages import DEFAULT_SECONDS, Stage, estimated_seconds, invalidate, priority_order, run_stages


def _record(path, name):
    """A stage that appends (name, pid) to ``path`` (one line each; O_APPEND keeps lines whole across processes)."""
    def fn():
        with open(path, "a") as f:
            f.write(json.dumps([name, os.getpid()]) + "\n")
    return fn


def _records(path):
    return [tuple(json.loads(line)) for line in path.read_text().splitlines()]


def test_priority_is_the_longest_remaining_chain():
    secs = {"a": 10, "a2": 1, "b": 5, "b2": 20, "c": 3}.__getitem__
    stages = {"a": ([], None), "a2": (["a"], None), "b": ([], None), "b2": (["b"], None), "c": ([], None)}
    # levels: a 11, a2 1, b 25, b2 20, c 3
    assert priority_order(stages, secs) == ["b", "b2", "a", "c", "a2"]
    # ties keep the dict's order
    assert priority_order({"x": ([], None), "y": ([], None)}, lambda n: 1.0) == ["x", "y"]


def test_priority_refuses_unknown_dependencies_and_cycles():
    with pytest.raises(ValueError, match="'a' needs 'missing'"):
        priority_order({"a": (["missing"], None)})
    with pytest.raises(ValueError, match="cycle"):
        priority_order({"a": (["b"], None), "b": (["a"], None)})


def test_a_stage_carries_its_estimate_and_a_plain_pair_the_default():
    assert estimated_seconds(Stage([], None, 917.0)) == 917.0 and estimated_seconds(([], None)) == DEFAULT_SECONDS
    stages = {"a": Stage([], None, 10.0), "a2": Stage(["a"], None, 1.0), "b": Stage([], None, 5.0),
              "b2": Stage(["b"], None, 20.0), "c": ([], None)}  # levels: a 11, a2 1, b 25, b2 20, c 100
    assert priority_order(stages) == ["c", "b", "b2", "a", "a2"]


def test_a_free_worker_takes_every_ready_stage_while_the_other_runs_the_long_one(tmp_path):
    """The long stage (highest level) waits until the short ones are done: with lanes fixed in advance that put any
    short stage after it on the same worker it would time out; the short ones' dependent runs after them."""
    log = tmp_path / "log"
    shorts = [f"short{i}" for i in range(4)]

    def long():
        t = time.monotonic()
        while not all((tmp_path / "stages" / f"{s}.done").exists() for s in shorts + ["after"]):
            if time.monotonic() - t > 60:
                raise AssertionError("the short stages did not run beside the long one")
            time.sleep(0.05)
        _record(log, "long")()

    stages = {"long": ([], long), **{s: ([], _record(log, s)) for s in shorts},
              "after": (shorts, _record(log, "after"))}
    order = run_stages(tmp_path, stages, 2, seconds=lambda n: 100.0 if n == "long" else 1.0)
    assert order[0] == "long"
    rec = dict(_records(log))
    assert set(rec) == set(stages)
    assert all(rec[s] != rec["long"] for s in shorts + ["after"])
    assert [n for n, _ in _records(log)][-2:] == ["after", "long"]
    assert not list((tmp_path / "stages").glob("*.claim"))


def test_one_worker_runs_in_priority_order_and_a_rerun_skips_done_stages(tmp_path):
    log = tmp_path / "log"
    (tmp_path / "stages").mkdir()
    (tmp_path / "stages" / "b.claim").write_text("12345")  # left by a killed run: cleared
    stages = {"a": ([], _record(log, "a")), "b": ([], _record(log, "b")), "c": (["a"], _record(log, "c"))}
    secs = {"a": 1.0, "b": 5.0, "c": 1.0}.__getitem__
    run_stages(tmp_path, stages, 1, seconds=secs)
    assert [n for n, _ in _records(log)] == ["b", "a", "c"]
    assert {pid for _, pid in _records(log)} == {os.getpid()}
    assert all("seconds" in json.loads((tmp_path / "stages" / f"{n}.done").read_text()) for n in stages)

    def boom():
        raise AssertionError("a done stage ran again")
    run_stages(tmp_path, {n: (deps, boom) for n, (deps, _) in stages.items()}, 2, seconds=secs)


def _bad_input():
    raise AdmemoError("data/test.parquet: clip 'c1': keyframes: not sorted")


def _wait_for(path):
    t = time.monotonic()
    while not path.exists():
        assert time.monotonic() - t < 60, f"{path} never appeared"
        time.sleep(0.02)


@pytest.mark.parametrize("workers", [1, 2])
def test_a_failing_stage_is_reported_in_one_line_and_finished_work_is_kept(tmp_path, capfd, workers):
    """One stage fails on bad input while (two workers) the other runs: its dependent never runs, the running stage
    finishes and is kept, the error names the stage and the input; a rerun with the input mended runs what is left."""
    log, started = tmp_path / "log", tmp_path / "ok_started"

    def bad():
        if workers == 2:
            _wait_for(started)
        _bad_input()

    def ok():
        started.touch()
        time.sleep(0.5)  # still running when "bad" fails
        _record(log, "ok")()

    stages = {"bad": ([], bad), "after": (["bad"], _record(log, "after")), "ok": ([], ok)}
    secs = {"bad": 10.0, "after": 1.0, "ok": 1.0}.__getitem__
    with pytest.raises(AdmemoError) as e:
        run_stages(tmp_path, stages, workers, seconds=secs)
    if workers == 2:  # from the worker's stages/FAILED
        assert str(e.value) == ("reproduce: stage 'bad' failed: data/test.parquet: clip 'c1': keyframes: not sorted; "
                                "rerun to resume (finished stages are kept)")
    else:  # in this process: the stage's own error
        assert str(e.value) == "data/test.parquet: clip 'c1': keyframes: not sorted"
    assert not (tmp_path / "stages" / "after.done").exists()
    if workers == 2:  # the other worker finished "ok", which ran while "bad" failed
        assert (tmp_path / "stages" / "ok.done").exists() and _records(log)[0][0] == "ok"
        assert "Traceback" not in capfd.readouterr().err
    stages["bad"] = ([], _record(log, "bad"))
    run_stages(tmp_path, stages, workers, seconds=secs)
    assert sorted(n for n, _ in _records(log)) == ["after", "bad", "ok"]  # each stage once
    assert not (tmp_path / "stages" / "FAILED").exists()


def test_a_bug_keeps_its_traceback_and_is_not_called_bad_input(tmp_path, capfd):
    def bug():
        raise ZeroDivisionError("division by zero")
    with pytest.raises(RuntimeError, match=r"stage 'x' failed: ZeroDivisionError: division by zero; .*traceback is above"):
        run_stages(tmp_path, {"x": ([], bug)}, 2)
    assert "Traceback" in capfd.readouterr().err


def test_invalidate_removes_the_stage_and_everything_after_it(tmp_path):
    stages = {"sft": ([], None), "rl": (["sft"], None), "eval_rl": (["rl"], None), "loop": (["rl", "other"], None),
              "eval_sft": (["sft"], None), "other": ([], None)}
    (tmp_path / "stages").mkdir()
    for n in stages:
        if n != "loop":  # not done yet: nothing to remove
            (tmp_path / "stages" / f"{n}.done").write_text('{"seconds": 1}')
    assert invalidate(tmp_path, stages, ["rl"]) == ["rl", "eval_rl"]
    assert sorted(p.stem for p in (tmp_path / "stages").glob("*.done")) == ["eval_sft", "other", "sft"]


def test_progress_lines_count_stages_and_scale_the_estimate(tmp_path, capfd):
    """One line per stage start and end (k/N, elapsed, estimated time left); with workers, from each process."""
    from admemo.reproduce.stages import progress_line
    secs = {"a": 100.0, "b": 100.0, "c": 200.0}.__getitem__
    stages = {n: ([], lambda: time.sleep(0.05)) for n in ("a", "b", "c")}
    run_stages(tmp_path, stages, workers=2, seconds=secs)
    out = capfd.readouterr().out
    assert "0/3 stages done before this start; 3 to run on 2 workers" in out
    assert {ln.split(" ")[3].rstrip(";") for ln in out.splitlines() if " start " in ln} == {"a", "b", "c"}
    assert sum(" done in " in ln for ln in out.splitlines()) == 3 and "3/3 done in" in out
    # the estimate of what is left is scaled by measured / estimated seconds of the stages done so far
    (tmp_path / "stages" / "c.done").unlink()
    (tmp_path / "stages" / "a.done").write_text(json.dumps({"seconds": 50.0}))
    (tmp_path / "stages" / "b.done").write_text(json.dumps({"seconds": 50.0}))
    line = progress_line(tmp_path, ["c", "a", "b"], "c", "start", time.time(), 1, secs)
    assert line.startswith("3/3 start c; 0.0 min elapsed, about 1.7 min left")  # 200 s x 0.5 = 100 s


def test_a_long_stage_is_reported_while_it_runs(tmp_path, capfd, monkeypatch):
    from admemo.reproduce import stages as S
    monkeypatch.setattr(S, "HEARTBEAT_S", 0.2)
    run_stages(tmp_path, {"slow": ([], lambda: time.sleep(1.0)), "quick": ([], lambda: None)}, workers=2)
    beats = [ln for ln in capfd.readouterr().out.splitlines() if "running: " in ln]
    assert beats and all(ln.startswith("[reproduce] running: slow (") for ln in beats)


def test_stage_graph_of_merges_the_builders_in_order():
    from admemo.reproduce.stages import Stage, stage_graph_of
    first = lambda run: {"a": Stage([], lambda: run), "b": Stage(["a"], lambda: None)}  # noqa: E731
    second = lambda run: {"c": Stage(["b"], lambda: None), "a": Stage([], lambda: None, 5.0)}  # noqa: E731
    g = stage_graph_of((first, second), "run")
    assert list(g) == ["a", "b", "c"] and g["a"].seconds == 5.0 and g["c"].deps == ["b"]
