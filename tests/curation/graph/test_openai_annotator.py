"""The openai annotator against a real local HTTP server (tests/vlm/replay_server.py): every stage's request and
answer mapping, linted regeneration, re-asks, and resumption after kill -9."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytest.importorskip("openai")

from admemo.blocks import build
from admemo.curation.graph import schemas as s  # noqa: E402
from admemo.curation.graph.annotators import make_annotator  # noqa: E402
from admemo.curation.graph.annotators.base import GroundTruth  # noqa: E402
from admemo.curation.graph.stages import keyframe_images, ref_of  # noqa: E402
from admemo.errors import AdmemoError  # noqa: E402
from admemo.sim.camera import FRONT  # noqa: E402
from admemo.vlm import InvalidOutput, VLMConfig, request_key  # noqa: E402
from tests.vlm.annotate_worker import INDEX, detections, fake_clip  # noqa: E402
from tests.vlm.conftest import KEY, KEY_ENV  # noqa: E402
from tests.vlm.replay_server import ReplayServer, malformed, message_text, ok  # noqa: E402
from tests.vlm.stage_replies import stage_responder, stage_value  # noqa: E402

ROOT = Path(__file__).resolve().parents[3]


@pytest.fixture
def server():
    srv = ReplayServer(default=stage_responder())
    yield srv
    srv.close()


@pytest.fixture
def annotator(server, tmp_path, monkeypatch):
    monkeypatch.setenv(KEY_ENV, KEY)

    def make(**kw):
        d = dict(endpoint=server.url, model="replay-vlm", api_key_env=KEY_ENV, timeout_s=1.0, max_retries=1,
                 backoff_s=0.01, concurrency=2, cache_dir=tmp_path / "cache")
        d.update(kw)
        return make_annotator("openai", **d)
    return make


@pytest.fixture
def kf():
    c = fake_clip(0)
    return c, GroundTruth(c, INDEX), ref_of(c, INDEX), keyframe_images(c, INDEX)


def schema_of(req):
    return req["body"]["response_format"]["json_schema"]


def test_every_stage_maps_indexed_objects_back_to_ids(server, annotator, kf):
    clip, gt, ref, images = kf
    ann = annotator()
    assoc = ann.associate(s.AssociationInput(ref, images, detections()), gt)
    assert [o.id for o in assoc.objects] == ["a0", "a1"] and assoc.objects[1].distance_m == 11.0
    req = server.requests[-1]
    assert schema_of(req)["name"] == "associate"
    assert schema_of(req)["schema"]["properties"]["objects"]["items"]["properties"]["id"]["enum"] == ["#1", "#2"]
    text = message_text(req["body"])
    assert "#1: car" in text and "a0" not in text and "a1" not in text  # real ids never reach the model
    urls = [p["image_url"]["url"] for p in req["body"]["messages"][1]["content"] if p["type"] == "image_url"]
    from admemo.vlm import image_data_url
    assert len(urls) == 1 and urls[0] != image_data_url(images[0].png)  # boxes drawn on the frame
    ev = ann.gather(s.EvidenceInput(ref, images, assoc.objects, 3.0), gt)
    assert [(e.id, e.object_id) for e in ev.evidences] == [("e1", "a0"), ("e2", "a1")]
    act = ann.act(s.ActionInput(ref, images, ev.evidences, s.MotionLabel("slow", "keep lane")), gt)
    assert (act.longitudinal, act.lateral) == ("slow", "keep lane")
    assert "longitudinal 'slow', lateral 'keep lane'" in message_text(server.requests[-1]["body"])
    g = ann.build_graph(s.GraphInput(ref, ev.evidences, act), gt)
    assert {e.source for e in g.edges} == {"e1", "e2"}
    assert schema_of(server.requests[-1])["schema"]["properties"]["edges"]["items"]["properties"]["source"]["enum"] \
        == ["e1", "e2", "action"]
    d = ann.describe(s.DescribeInput(ref, images, assoc.objects, ev.evidences, act, g, "slows down", ("e2",)), gt)
    assert [(st.subject, st.noun, st.predicate) for st in d.statements] == [("ego", "ego", "slows down"),
                                                                           ("a1", "car ahead", "is stopped")]
    assert d.index == INDEX and d.cot
    f = ann.fill(s.FillInput(ref, images, d, None, "keeps its speed"), gt)
    assert [st.subject for st in f.statements] == ["ego", "a1"] and f.statements[1].noun == "car ahead"
    mem = (s.MemoryEntry(15, "ego slows down; car ahead brakes", ()), s.MemoryEntry(19, "ego is stopped", ()))
    q = ann.write_question(s.QuestionInput(clip.clip_id, "multi_hop", mem, (1.6, 1.2), (g,)), gt)
    assert q.kind == "multi_hop" and len(q.options) == 6 and q.correct == (0,)
    qtext = message_text(server.requests[-1]["body"])
    assert "[-1.2s] ego is stopped\n[-1.6s] ego slows down" in qtext and "Frame time: now" in qtext
    v = ann.verify_question(s.VerifyInput(clip.clip_id, mem, (1.6, 1.2), q), gt)
    assert v.holds == (True, False, False, False, False, False) and v.supported
    assert ann.client.accounting.totals()["requests"] == len(server.requests) == 8


def test_vlm_grounding_and_tracks_grounding(server, annotator, kf):
    clip, gt, ref, images = kf
    g = annotator(ground_with="vlm").ground(s.GroundingInput(ref, images), gt)
    assert g.detections[0].boxes[0].camera == FRONT
    assert f"{FRONT}: 8x4 px" in message_text(server.requests[-1]["body"])

    class Tracks:  # the detector role: grounding from tracks, no request
        def ground(self, inp, gt):
            return s.Grounding(detections())
    n = len(server.requests)
    assert annotator(grounder=Tracks()).ground(s.GroundingInput(ref, images), gt).detections == detections()
    default = annotator().ground(s.GroundingInput(ref, images), gt)  # the rule annotator's grounding
    from admemo.curation.graph.annotators.rule import RuleAnnotator
    assert default == RuleAnnotator().ground(s.GroundingInput(ref, images), gt) and len(server.requests) == n
    with pytest.raises(AdmemoError, match="ground_with"):
        annotator(ground_with="yolo")
    with pytest.raises(AdmemoError, match="--endpoint"):
        make_annotator("openai", model="m")


def test_malformed_and_invalid_output_is_regenerated_then_replayed(server, annotator, kf):
    clip, gt, ref, images = kf
    good = stage_value("associate", {"properties": {"objects": {"items": {"properties": {"id": {"enum": ["#1", "#2"]}}}}}})
    bad_id = {"objects": [dict(good["objects"][0]), dict(good["objects"][0])]}  # #1 twice, #2 missing
    server.script = [malformed("<html>"), ok("the objects are cars"), ok(bad_id), ok(good)]
    inp = s.AssociationInput(ref, images, detections())
    ann = annotator(attempts=4)
    out = ann.associate(inp, gt)
    assert [o.id for o in out.objects] == ["a0", "a1"] and len(server.requests) == 4
    bodies = [r["body"] for r in server.requests]
    assert "seed" not in bodies[0] and [b["seed"] for b in bodies[1:]] == [1, 2, 3]
    assert bodies[0]["temperature"] == 0.0 and bodies[2]["temperature"] == 0.7
    assert "entity #1 given 2 times" in bodies[3]["messages"][-1]["content"]
    assert ann.client.stats["malformed"] == 1 and ann.client.stats["invalid"] == 2
    again = annotator(attempts=4)  # a restart: the bad replies are cached too, so the same sequence replays
    assert again.associate(inp, gt) == out and len(server.requests) == 5  # only the malformed one is re-asked
    server.script = [ok("nope")] * 3
    with pytest.raises(InvalidOutput, match=r"gen-0-000000/15/act: no valid output after 3 attempts") as e:
        annotator().act(s.ActionInput(ref, images, (), s.MotionLabel("stop", "keep lane")), gt)
    assert isinstance(e.value, AdmemoError) and e.value.content == "nope" and KEY not in str(e.value)


def test_same_input_asked_again_is_a_new_request_and_replays_in_order(server, annotator, kf):
    clip, gt, ref, images = kf
    inp = s.ActionInput(ref, images, (), s.MotionLabel("slow", "keep lane"), ("lateral was wrong",))
    a = annotator()
    a.act(inp, gt)
    a.act(inp, gt)  # the pipeline re-asks: must not get the cached answer of the first ask
    assert len(server.requests) == 2 and server.requests[1]["body"]["seed"] == 3
    assert "rejected: lateral was wrong" in message_text(server.requests[0]["body"])
    b = annotator()
    b.act(inp, gt)
    b.act(inp, gt)
    assert len(server.requests) == 2 and b.client.stats["cache_hits"] == 2


def test_resume_after_kill9_loses_no_finished_clip(tmp_path, monkeypatch):
    """A worker curating 5 clips (4 stages each) is SIGKILLed mid-way; the rerun sends only the missing requests."""
    n_clips = 5
    cache, work = tmp_path / "cache", tmp_path / "work"
    env = dict(os.environ, **{KEY_ENV: KEY}, PYTHONPATH=str(ROOT))
    with ReplayServer(default=stage_responder(delay_s=0.05)) as srv:
        cmd = [sys.executable, "-m", "tests.vlm.annotate_worker", srv.url, str(cache), str(work), str(n_clips)]
        p = subprocess.Popen(cmd, cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
        t0 = time.monotonic()
        while len(srv.requests) < 9 and p.poll() is None and time.monotonic() - t0 < 60:
            time.sleep(0.01)
        assert p.poll() is None, p.stderr.read().decode()[-2000:]
        os.kill(p.pid, signal.SIGKILL)
        p.wait()
        cached_after_kill = {f.stem for f in cache.glob("*.json")}
        done_after_kill = {d.parent.name for d in work.glob("*/done")}
        n1 = len(srv.requests)
        assert 1 <= len(done_after_kill) < n_clips and len(cached_after_kill) >= 8
        r = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=120)
        assert r.returncode == 0, r.stderr[-2000:]
        stats = json.loads(r.stdout.strip().splitlines()[-1])
        rerun = [request_key(srv.url, q["body"]) for q in srv.requests[n1:]]
    all_keys = {f.stem for f in cache.glob("*.json")}
    # 3 stages see each clip's own frames; build_graph (text only) gets equal inputs in every clip: 1 request
    assert len(all_keys) == 3 * n_clips + 1 and {d.parent.name for d in work.glob("*/done")} == {
        fake_clip(i).clip_id for i in range(n_clips)}
    assert sorted(rerun) == sorted(all_keys - cached_after_kill)  # only the missing requests, each once
    assert stats["requests"] == len(rerun) and stats["stage_loads"] >= 4 * len(done_after_kill)
    files = [f for f in tmp_path.rglob("*") if f.is_file()]
    assert len(files) > 4 * n_clips and all(KEY not in f.read_text() for f in files)  # cache, stage files


def test_config_object_and_accounting(server, annotator, kf, monkeypatch):
    clip, gt, ref, images = kf
    from admemo.curation.graph.annotators.openai import OpenAIAnnotator
    monkeypatch.setenv(KEY_ENV, KEY)
    ann = OpenAIAnnotator(build(VLMConfig, base_url=server.url, model="replay-vlm", api_key_env=KEY_ENV, price_prompt_per_mtok=1e5))
    ann.act(s.ActionInput(ref, images, (), s.MotionLabel("slow", "keep lane")), gt)
    t = ann.client.accounting.totals()
    assert t["requests"] == 1 and t["cost_usd"] == pytest.approx(10 * 1e5 / 1e6)
    assert ann.client.accounting.calls[0].label == "gen-0-000000/15/act"


def test_no_objects_means_no_statements_allowed(server, annotator, kf):
    clip, gt, ref, images = kf
    act = s.FinalAction("keep", "keep lane", "keep speed")
    d = annotator().describe(s.DescribeInput(ref, images, (), (), act, None, "keeps its speed", ()), gt)
    assert [st.subject for st in d.statements] == ["ego"]
    sch = schema_of(server.requests[-1])["schema"]
    assert sch["properties"]["statements"]["maxItems"] == 0
    server.script = [ok({"index": 0, "statements": [{"subject": "", "noun": "", "predicate": "brakes", "static": False}],
                         "cot": "x"}), ok({"index": 0, "statements": [], "cot": "Nothing matters."})]
    d = annotator().describe(s.DescribeInput(ref, images, (), (), act, None, "slows down", ()), gt)
    assert d.cot == "Nothing matters." and "0 items" not in d.cot
    assert "more than 0" in server.requests[-1]["body"]["messages"][-1]["content"]


def test_whole_clip_through_the_pipeline_then_rerun_sends_nothing(server, annotator, tmp_path):
    """curate_clip with the openai annotator on a hand-made queue (the stub's memory, "is stopped", is true of it,
    so the memory linter passes); a rerun reads the stage files (0 requests), and a rerun with the stage files
    gone is answered by the cache (0 requests)."""
    from admemo.curation.graph.pipeline import curate_clip
    from tests.curation.graph.scenes import queue_clip
    clip = queue_clip()
    first = annotator()
    out = curate_clip(clip, first, tmp_path / "work")
    n = len(server.requests)
    calls = len(first.client.accounting.calls)  # requests + equal requests answered by the cache in the same run
    assert n > 10 and out.meta["annotator"] == "openai" and out.mcq is not None
    assert all(kf.memory.startswith("ego ") for kf in out.keyframes)
    names = {schema_of(r)["name"] for r in server.requests}
    assert {"associate", "gather", "act", "build_graph", "describe", "fill", "verify"} <= names
    assert curate_clip(clip, annotator(), tmp_path / "work") == out and len(server.requests) == n
    again = annotator()
    assert curate_clip(clip, again, tmp_path / "work2") == out and len(server.requests) == n
    assert first.client.stats["requests"] == n and calls > n
    assert again.client.stats["cache_hits"] == calls and again.client.accounting.totals()["requests"] == 0
