"""``--ray`` on a local Ray cluster (``ray.init(num_cpus=2)``): the same files as the local path."""

import json
from pathlib import Path

import pytest

from admemo.blocks import build
from admemo.errors import AdmemoError

ray = pytest.importorskip("ray")


@pytest.fixture(scope="module")
def cluster():
    ray.init(num_cpus=2, include_dashboard=False, configure_logging=False)
    yield "default"
    ray.shutdown()


def _files(root: Path, skip=()) -> dict:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file() and p.name not in skip}


@pytest.mark.slow
def test_data_build_as_ray_tasks_is_byte_identical(cluster, tmp_path):
    from admemo.data.allway import BuildConfig, build
    kw = dict(clips=3, seed=5, shard_size=2, workers=2)  # two shards per round: two tasks, two pool workers
    build(BuildConfig(out=tmp_path / "local", **kw))
    build(BuildConfig(out=tmp_path / "ray", ray=cluster, **kw))
    local, remote = _files(tmp_path / "local", ("run.json",)), _files(tmp_path / "ray", ("run.json",))
    assert sorted(local) == sorted(remote) and "sft.parquet" in local and any(k.startswith("shards/") for k in local)
    assert [k for k in local if local[k] != remote[k]] == []
    # the run records (admemo.runid) differ in the one field that says how the build ran
    rec = [json.loads((tmp_path / d / "run.json").read_text())["config"] for d in ("local", "ray")]
    assert [k for k in rec[0] if rec[0][k] != rec[1][k]] == ["ray"]


@pytest.mark.slow
def test_eval_batches_as_ray_tasks_give_identical_results(cluster, tiny_data, tiny_model_factory, tmp_path):
    from admemo.eval.evaluate import EvalConfig, evaluate
    tiny_model_factory().save_pretrained(tmp_path / "m")
    kw = dict(model=tmp_path / "m", data=tiny_data, memory_mode="ours", horizon=4, max_clips=2, clips_per_batch=1,
              rollouts=2, max_new_tokens=6, bootstrap=20, sampling_seeds="per_request")
    evaluate(build(EvalConfig, out=tmp_path / "local", **kw))
    evaluate(build(EvalConfig, out=tmp_path / "ray", ray=cluster, **kw))
    local, remote = _files(tmp_path / "local", ("eval_config.json",)), _files(tmp_path / "ray", ("eval_config.json",))
    assert sorted(local) == sorted(remote) and "predictions.npz" in local and "metrics.json" in local
    assert [k for k in local if local[k] != remote[k]] == []


def test_stages_as_ray_tasks_follow_dependencies_and_report_failures(cluster, tmp_path):
    from admemo.reproduce.stages import done, run_stages
    out = tmp_path / "r"

    def write(name, *need):
        return lambda: (out / f"{name}.txt").write_text(
            name + "".join((out / f"{n}.txt").read_text() for n in need))  # fails if a dependency has not run

    stages = {"a": ([], write("a")), "b": (["a"], write("b", "a")), "c": (["a"], write("c", "a")),
              "d": (["b", "c"], write("d", "b", "c"))}
    run_stages(out, stages, 1, ray=cluster)
    assert (out / "d.txt").read_text() == "dbaca" and all(done(out, n) for n in stages)
    again = dict(stages, e=(["d"], lambda: (_ for _ in ()).throw(AdmemoError("bad input in e"))))
    with pytest.raises(AdmemoError, match="stage 'e' failed: bad input in e"):
        run_stages(out, again, 1, ray=cluster)
    assert json.loads((out / "stages" / "FAILED").read_text())["stage"] == "e"


@pytest.mark.slow
def test_pai_conversion_as_ray_tasks_is_byte_identical(cluster, tmp_path):
    pytest.importorskip("av")
    from admemo.data.pai.build import PaiConfig, build_pai
    from tests.data.pai.fixture import allway_clip, circle_clip, write_fixture
    root = write_fixture(tmp_path / "pai", [allway_clip("aws-a", short=True), circle_clip()])
    build_pai(PaiConfig(root=root, out=tmp_path / "local", shard_size=1))
    build_pai(PaiConfig(root=root, out=tmp_path / "ray", shard_size=1, ray=cluster))
    local, remote = _files(tmp_path / "local"), _files(tmp_path / "ray")
    assert sorted(local) == sorted(remote) and [k for k in local if local[k] != remote[k]] == []
    assert json.loads(local["manifest.json"])["clips"] == 1 and any(k.startswith("shards/") for k in local)
