"""``--ray [ADDRESS]``: data-build shards, evaluation batches and the reproduction's stages as Ray tasks.

Ray is the scheduler here (resources, placement, retries of lost workers); admemo only says what the tasks are.
Each task is the function the local path runs (a data shard: ``builder.run_shard``; an eval batch: the rollouts
of :func:`admemo.rollout.engine.run_rollouts`; a stage: :func:`admemo.reproduce.stages.run_stage`, submitted by
:func:`admemo.reproduce.stages.run_stages_ray`) and writes or returns the same thing, so the files a job leaves are the
local path's:

- data: shards are written by the tasks into ``OUT/shards`` (a filesystem every node sees, on a cluster), the
  splits, manifest and card by the driver, as locally: byte-identical to the local build with the same flags.
- eval: each batch of ``clips_per_batch`` clips is a task that loads the model from ``--model`` and returns its
  rollouts; the driver computes every metric and file as locally. Needs ``--sampling-seeds per_request`` (each
  rollout seeded by its clip, rollout and step), so no batch depends on another.
- reproduce: every stage is a task whose dependencies are its prerequisite stages' tasks (Ray starts it when
  they have finished), submitted in the local scheduler's priority order; one CPU and one torch thread each, as
  ``--lanes`` workers (so a Ray run's numbers are those of a ``--lanes 2`` run).

Tasks run with the driver's torch thread count (data, eval) so float results match the local path on the same
machine. ``ADDRESS``: ``default`` (what a bare ``--ray`` means: Ray's own choice, ``RAY_ADDRESS`` or a running
local cluster, else a new one on this machine), ``auto`` (a running cluster, error if none), ``ray://HOST:10001``
(Ray Client) or ``HOST:6379``. Ray is imported only here, only when ``--ray`` is given.
"""

from __future__ import annotations

from admemo.errors import AdmemoError

DEFAULT = "default"
"""The address a bare ``--ray`` stands for."""


def import_ray():
    try:
        import ray
    except ImportError as e:
        raise AdmemoError("--ray needs Ray: pip install 'admemo[dist]' (or pip install ray)") from e
    return ray


def ray_init(address: str | None):
    """Connect to (or start) the Ray cluster ``address`` once per process; returns the ``ray`` module."""
    ray = import_ray()
    if not ray.is_initialized():
        ray.init(address=None if address in (None, "", DEFAULT) else address, include_dashboard=False,
                 log_to_driver=True, configure_logging=False)
    return ray


def _call(fn, job, threads):
    if threads:
        import torch
        torch.set_num_threads(int(threads))
    return fn(job)


def ray_map(fn, jobs: list, address: str | None, threads: int | None = None, on_done=None) -> list:
    """``[fn(job) for job in jobs]`` as Ray tasks (one CPU each), results in job order; ``on_done(result)`` as each
    finishes (progress). A task's exception is raised here (the first one, after every task has ended)."""
    ray = ray_init(address)
    remote = ray.remote(num_cpus=1)(_call)
    fn_ref = ray.put(fn)
    refs = [remote.remote(fn_ref, j, threads) for j in jobs]
    index = {r: i for i, r in enumerate(refs)}
    results: list = [None] * len(refs)
    error = None
    pending = list(refs)
    while pending:
        done, pending = ray.wait(pending, num_returns=1)
        for d in done:
            try:
                results[index[d]] = ray.get(d)
            except Exception as e:  # noqa: BLE001 - the first failure is raised once every task has ended
                error = error or e
                continue
            if on_done is not None:
                on_done(results[index[d]])
    if error is not None:
        raise error
    return results
