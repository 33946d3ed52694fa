"""The reproductions' stage runner: a graph of named stages, a ``.done`` marker per finished stage, worker processes.

A reproduction is a dict ``{name: Stage(deps, fn, seconds)}``: ``fn()`` runs the stage, ``deps`` are the names of the
stages it needs, ``seconds`` its estimated time (a plain ``(deps, fn)`` pair is a stage of :data:`DEFAULT_SECONDS`).
:func:`run_stage` runs one stage unless ``OUT/stages/<name>.done`` exists (JSON ``{"seconds": ...}``, written
atomically after ``fn`` returns), so a killed run started again skips what it finished. :func:`run_stages` runs a graph:

- with ``workers`` > 1, that many processes (fork) with one torch thread each (small models use two cores better this
  way than one process with two threads). Each worker repeatedly *claims* the first ready stage (every dependency
  done, nobody else's claim) in priority order, by creating ``OUT/stages/<name>.claim`` with ``O_EXCL``, runs it and
  goes on; it waits while every unclaimed stage still needs a running one, and stops when none is left. So the split
  between the workers follows the stage times of *this* run, not lists balanced on one preset's times.
- with ``workers`` = 1, one loop in this process with every torch thread, in the same order.

Priority (list scheduling by critical path, "HLFET"): a stage's *level* is its estimated seconds plus the largest
level among the stages that need it, and a free worker takes the ready stage of highest level (ties: the order of
the dict), so the longest chain starts first and the short evals fill the gaps. The estimates (each stage's own, set
where the reproduction builds it: :mod:`admemo.reproduce.estimates`) only order the work: which worker runs a stage,
and when, does not change its result (each stage seeds itself and runs on one thread).

A failing stage writes ``OUT/stages/FAILED`` (JSON: stage, one-line error, whether it is bad input — an
:class:`~admemo.errors.AdmemoError`); the other workers finish the stage they run (its work is kept) and take no
new one; :func:`run_stages` then raises :func:`failure` (one line for bad input, the traceback above for a bug).
Claims are cleared when a run starts: two runs must not share one ``OUT``. :func:`invalidate` removes the markers of
some stages and of everything after them, so that a rerun redoes them (``admemo reproduce --rl-steps``).

Progress: one line when a stage starts and one when it ends (``[reproduce] 7/41 start sft_ours; 12.3 min elapsed,
about 38 min left``: stages done of all, the run's wall time, and the estimated stage seconds still to run divided by
the workers), and with several workers a line every :data:`HEARTBEAT_S` seconds naming the stages running and for
how long. Worker processes run with tqdm's bars off (``TQDM_DISABLE``), so parallel stages do not draw over each other.
"""

from __future__ import annotations

import json
import multiprocessing as mp
import os
import sys
import time
from pathlib import Path
from typing import Callable, NamedTuple

import torch

from admemo.errors import AdmemoError

DEFAULT_SECONDS = 100.0
"""Estimated seconds of a stage that names none."""


class Stage(NamedTuple):
    """One stage of a graph: the stages it needs, what it runs, its estimated seconds (the scheduler's order only)."""

    deps: list[str]
    fn: Callable[[], object]
    seconds: float = DEFAULT_SECONDS


Stages = dict  # {name: Stage, or a (deps, fn) pair}


def estimated_seconds(stage) -> float:
    """A stage's estimated seconds (:data:`DEFAULT_SECONDS` for a plain ``(deps, fn)`` pair)."""
    return float(stage[2]) if len(stage) > 2 else DEFAULT_SECONDS


def stage_graph_of(builders, run) -> Stages:
    """The graph of a reproduction: the stages each of ``builders`` (functions ``run -> {name: Stage}``) makes for
    ``run``, merged in their order (the order of the dict is the scheduler's tie-break)."""
    stages: Stages = {}
    for build_part in builders:
        stages.update(build_part(run))
    return stages


def seconds_of(stages: Stages):
    """name -> estimated seconds of the stages of ``stages``."""
    return lambda name: estimated_seconds(stages[name])


HEARTBEAT_S = 120.0
"""Seconds between the "running: ..." lines of a run with several workers."""


def done(out: Path, name: str) -> bool:
    return (out / "stages" / f"{name}.done").exists()


def _say(text: str) -> None:
    print(f"[reproduce] {text}", flush=True)


def _minutes(s: float) -> str:
    return f"{s / 60:.1f} min"


def progress_line(out: Path, order: list[str], name: str, what: str, started: float, workers: int,
                  seconds=None) -> str:
    """``"7/41 start sft_ours; 12.3 min elapsed, about 38 min left"``: stages done of ``order``, the wall time since
    ``started`` (``time.time()``), and the estimated seconds of the stages not done yet divided by ``workers`` and
    scaled by this run's measured / estimated ratio so far (:func:`_speed`)."""
    seconds = seconds or (lambda n: DEFAULT_SECONDS)
    left = [n for n in order if not done(out, n)]
    k = len(order) - len(left) + (1 if what == "start" else 0)
    rest = sum(seconds(n) for n in left) / max(1, workers) * _speed(out, order, seconds)
    return f"{k}/{len(order)} {what} {name}; {_minutes(time.time() - started)} elapsed, about {_minutes(rest)} left"


def _speed(out: Path, order: list[str], seconds) -> float:
    """Measured / estimated seconds of the stages done so far (1 before any): scales the estimate of what is left
    to this run's preset and machine."""
    meas = est = 0.0
    for n in order:
        m = out / "stages" / f"{n}.done"
        if m.exists():
            try:
                meas += float(json.loads(m.read_text())["seconds"])
                est += seconds(n)
            except (OSError, ValueError, KeyError):
                continue
    return meas / est if est > 0 and meas > 0 else 1.0


def stage_seconds(out: Path, name: str) -> float:
    """The seconds a finished stage took (its ``OUT/stages/NAME.done`` marker)."""
    return json.loads((out / "stages" / f"{name}.done").read_text())["seconds"]


def open_stages(out: Path) -> Path:
    """``OUT/stages`` made, a previous run's ``FAILED`` removed (a rerun resumes); returns the directory."""
    st = out / "stages"
    st.mkdir(parents=True, exist_ok=True)
    (st / "FAILED").unlink(missing_ok=True)
    return st


def run_stage(out: Path, name: str, fn, times: dict, progress=None) -> None:
    """Run ``fn`` unless stage ``name`` is done; record its seconds in ``times`` (the marker's if it was done).
    ``progress``: ``(order, started, workers, seconds)`` for the start / end lines (none: one end line)."""
    marker = out / "stages" / f"{name}.done"
    if marker.exists():
        times[name] = stage_seconds(out, name)
        return
    if progress is not None:
        _say(progress_line(out, progress[0], name, "start", *progress[1:]))
    t = time.perf_counter()
    fn()
    marker.parent.mkdir(parents=True, exist_ok=True)
    tmp = marker.with_suffix(".tmp")
    tmp.write_text(json.dumps({"seconds": time.perf_counter() - t}))
    os.replace(tmp, marker)
    times[name] = time.perf_counter() - t
    if progress is None:
        _say(f"{name}: {times[name]:.1f} s")
    else:
        _say(progress_line(out, progress[0], name, f"done in {times[name]:.0f} s:", *progress[1:]))


def _needed_by(stages: Stages) -> dict[str, list[str]]:
    """Stage name -> the stages that list it as a dependency."""
    needed_by: dict[str, list[str]] = {n: [] for n in stages}
    for n, stage in stages.items():
        for d in stage[0]:
            needed_by.setdefault(d, []).append(n)
    return needed_by


def priority_order(stages: Stages, seconds=None) -> list[str]:
    """Stage names by decreasing level (``seconds(name)``, by default the stage's own estimate, plus the largest level
    of the stages that need it); ties
    keep the dict's order. Raises ValueError on a dependency that is not a stage, or on a cycle."""
    for n, stage in stages.items():
        for d in stage[0]:
            if d not in stages:
                raise ValueError(f"stage {n!r} needs {d!r}, which is not a stage of this run")
    seconds = seconds or seconds_of(stages)
    needed_by = _needed_by(stages)
    level: dict[str, float] = {}
    visiting: set[str] = set()

    def lvl(n: str) -> float:
        if n not in level:
            if n in visiting:
                raise ValueError(f"stage {n!r} depends on itself (a cycle)")
            visiting.add(n)
            level[n] = seconds(n) + max((lvl(m) for m in needed_by[n]), default=0.0)
            visiting.discard(n)
        return level[n]

    index = {n: i for i, n in enumerate(stages)}
    return sorted(stages, key=lambda n: (-lvl(n), index[n]))


def invalidate(out: Path, stages: Stages, names) -> list[str]:
    """Remove the ``.done`` markers of ``names`` and of every stage that needs one of them (transitively), so that
    :func:`run_stages` runs them again; returns the stages whose marker was removed, in the dict's order."""
    needed_by = _needed_by(stages)
    todo, hit = list(names), set()
    while todo:
        n = todo.pop()
        if n not in hit:
            hit.add(n)
            todo.extend(needed_by.get(n, []))
    removed = [n for n in stages if n in hit and done(out, n)]
    for n in removed:
        (out / "stages" / f"{n}.done").unlink()
    return removed


class _OtherWorkerFailed(Exception):
    """Another worker wrote stages/FAILED: take no new stage."""


def _claim(out: Path, name: str) -> bool:
    try:
        fd = os.open(out / "stages" / f"{name}.claim", os.O_CREAT | os.O_EXCL | os.O_WRONLY)
    except FileExistsError:
        return False
    os.write(fd, str(os.getpid()).encode())
    os.close(fd)
    return True


def _work(out: Path, order: list[str], stages: Stages, threads: int, started: float, workers: int,
          seconds=None) -> None:
    """One worker: claim and run ready stages in ``order`` until none is left to claim."""
    from admemo.errors import AdmemoError
    torch.set_num_threads(threads)
    st = out / "stages"
    while True:
        if (st / "FAILED").exists():
            raise _OtherWorkerFailed()
        left = [n for n in order if not done(out, n) and not (st / f"{n}.claim").exists()]
        if not left:
            return
        name = next((n for n in left if all(done(out, d) for d in stages[n][0]) and _claim(out, n)), None)
        if name is None:  # every unclaimed stage needs one that another worker is running
            time.sleep(0.5)
            continue
        try:
            run_stage(out, name, stages[name][1], {}, (order, started, workers, seconds or seconds_of(stages)))
        except BaseException as e:
            msg = " ".join(str(e).split()) or type(e).__name__
            (st / "FAILED").write_text(json.dumps(
                {"stage": name, "error": msg if isinstance(e, AdmemoError) else f"{type(e).__name__}: {msg}",
                 "user_error": isinstance(e, AdmemoError)}))
            raise


def _worker_process(out: Path, order: list[str], stages: Stages, threads: int, started: float, workers: int,
                    seconds=None) -> None:
    """A worker in its own process: bad input (AdmemoError) and another worker's failure end it without a
    traceback (the parent reports them from stages/FAILED); a bug keeps its traceback. Progress bars are off
    (parallel stages would draw over each other); the start / end lines say where the run is."""
    from admemo.errors import AdmemoError
    os.environ["TQDM_DISABLE"] = "1"
    try:
        _work(out, order, stages, threads, started, workers, seconds)
    except _OtherWorkerFailed:
        sys.exit(3)
    except AdmemoError:
        sys.exit(2)


def run_stages(out: Path, stages: Stages, workers: int, seconds=None, ray: str | None = None) -> list[str]:
    """Run every stage of ``stages`` not yet done (module docstring); returns the priority order. A failed stage
    raises :func:`failure` after the other workers have finished their current stage. ``ray``: a Ray cluster
    address; every stage is then a Ray task started when its prerequisites are done, instead of local workers
    (:func:`run_stages_ray`)."""
    st = open_stages(out)
    for c in st.glob("*.claim"):  # left by a killed run
        c.unlink()
    seconds = seconds or seconds_of(stages)
    order = priority_order(stages, seconds)
    started = time.time()
    todo = [n for n in order if not done(out, n)]
    where = f"Ray cluster {ray!r}" if ray is not None else f"{workers} worker{'s' if workers > 1 else ''}"
    _say(f"{len(order) - len(todo)}/{len(order)} stages done before this start; {len(todo)} to run on {where}, "
         f"about {_minutes(sum(seconds(n) for n in todo) / workers)} estimated")
    if ray is not None:
        run_stages_ray(out, stages, order, ray)
    elif workers > 1:
        ctx = mp.get_context("fork")
        procs = [ctx.Process(target=_worker_process, args=(out, order, stages, 1, started, workers, seconds))
                 for _ in range(workers)]
        for pr in procs:
            pr.start()
        _wait(out, procs)
        if any(pr.exitcode != 0 for pr in procs):
            raise failure(out)
        missing = [n for n in order if not done(out, n)]
        if missing:  # a worker that died without a word (killed)
            raise RuntimeError(f"reproduce: stages {missing} did not finish; rerun to resume")
    else:  # a failing stage raises its own exception here (after writing stages/FAILED)
        _work(out, order, stages, torch.get_num_threads(), started, 1, seconds)
    for c in st.glob("*.claim"):
        c.unlink()
    return order


def running(out: Path) -> list[tuple[str, float]]:
    """The stages claimed and not done, with the seconds since their claim (their start)."""
    now = time.time()
    return sorted(((c.stem, now - c.stat().st_mtime) for c in (out / "stages").glob("*.claim")
                   if not done(out, c.stem)), key=lambda x: -x[1])


def _wait(out: Path, procs) -> None:
    """Join the worker processes, with a "running: ..." line every :data:`HEARTBEAT_S` seconds."""
    heartbeat = HEARTBEAT_S
    last = time.time()
    while any(pr.is_alive() for pr in procs):
        for pr in procs:
            pr.join(timeout=min(5.0, heartbeat))
        if time.time() - last >= heartbeat:
            last = time.time()
            now = running(out)
            if now:
                _say("running: " + ", ".join(f"{n} ({_minutes(s)})" for n, s in now))


def failure(out: Path) -> Exception:
    """The exception for a failed run, from ``OUT/stages/FAILED`` (AdmemoError for bad input, else RuntimeError)."""
    from admemo.errors import AdmemoError
    f = out / "stages" / "FAILED"
    try:
        d = json.loads(f.read_text())
    except (OSError, ValueError):
        return RuntimeError("reproduce: a worker failed without recording why (see above); rerun to resume")
    text = f"reproduce: stage {d.get('stage')!r} failed: {d.get('error')}; rerun to resume (finished stages are kept)"
    return AdmemoError(text) if d.get("user_error") else RuntimeError(text + " (its traceback is above)")


# -- reproduce: stages as tasks ---------------------------------------------------------------
def _run_stage_task(out: Path, name: str, fn, *deps) -> str:
    """One stage in a Ray worker (1 torch thread); a failure writes OUT/stages/FAILED as a local worker does."""
    import torch

    torch.set_num_threads(1)
    try:
        run_stage(out, name, fn, {})
    except BaseException as e:
        msg = " ".join(str(e).split()) or type(e).__name__
        (out / "stages" / "FAILED").write_text(json.dumps(
            {"stage": name, "error": msg if isinstance(e, AdmemoError) else f"{type(e).__name__}: {msg}",
             "user_error": isinstance(e, AdmemoError)}))
        raise
    return name


def run_stages_ray(out: Path, stages: dict, order: list[str], address: str | None) -> None:
    """Every stage of ``stages`` as a Ray task, each depending on its prerequisites' tasks (``order``: the
    scheduler's priority order, in which every stage comes after the stages it needs)."""
    from admemo.distributed.ray_tasks import ray_init
    ray = ray_init(address)
    task = ray.remote(num_cpus=1)(_run_stage_task)
    refs: dict = {}
    for name in order:
        deps, fn = stages[name][:2]
        missing = [d for d in deps if d not in refs]
        if missing:
            raise ValueError(f"stage {name!r} comes before the stages it needs ({missing}) in the order")
        refs[name] = task.options(name=f"stage:{name}").remote(out, name, fn, *[refs[d] for d in deps])
    pending, failed = list(refs.values()), False
    while pending:
        finished, pending = ray.wait(pending, num_returns=1)
        for d in finished:
            try:
                ray.get(d)
            except Exception:  # noqa: BLE001 - reported from stages/FAILED below
                failed = True
    if failed:
        raise failure(out)
