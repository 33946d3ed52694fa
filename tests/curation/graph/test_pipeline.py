"""The decision-graph curation with the rule backend on hand-made tracks (tests/curation/graph/scenes.py)."""

import json

import numpy as np
import pytest

from admemo.curation.graph import CurationSkip, curate_clip, make_annotator, select_question, with_memory_variant
from admemo.curation.graph import schemas as s
from admemo.curation.graph.jsonio import check
from admemo.curation.graph.questions import option_holds
from admemo.errors import AdmemoError

from .helpers import Counting
from .scenes import make_clip

MERGED = (["ego keeps its speed; traffic light is red"] + ["ego keeps its speed"] * 3
          + ["ego keeps its speed; pedestrian on the right crosses from the right"]
          + ["ego slows down; pedestrian on the right crosses from the right"] * 4
          + ["ego stops; pedestrian on the right crosses from the right"]
          + ["ego is stopped; pedestrian on the right crosses from the right"] * 5
          + ["ego is stopped; traffic light is green; pedestrian on the right crosses from the right"]
          + ["ego is stopped; pedestrian on the right crosses from the right"] * 2
          + ["ego starts moving; pedestrian on the right has cleared the ego's path"]
          + ["ego speeds up; pedestrian on the right has cleared the ego's path"] * 2 + ["ego speeds up"] * 5)


@pytest.fixture(scope="module")
def curated(tmp_path_factory):
    wd = tmp_path_factory.mktemp("wd")
    ann = Counting()
    return curate_clip(make_clip(), ann, wd), wd / "hand-light", ann


def _out(wd, key, stage):
    return json.loads((wd / key / f"{stage}.json").read_text())


def test_graph_nodes_and_edges_at_a_keyframe(curated):
    clip, wd, _ = curated
    ev = _out(wd, "0051", "evidence")["output"]["evidences"]  # t = 5.1 s: ego stopping at the red light
    assert [(e["id"], e["object_id"], e["text"], e["relevance"]) for e in ev] == [
        ("e1", "tl1", "traffic light is red", "control"),
        ("e2", "p1", "pedestrian on the right crosses from the right", "conflict"),
        ("e3", "c1", "car behind is parked", "context")]
    g = s.DecisionGraph.from_dict(_out(wd, "0051", "graph")["output"])
    assert [(n.id, n.kind) for n in g.nodes] == [("e1", "evidence"), ("e2", "evidence"), ("action", "action")]
    assert [(e.source, e.target, e.category) for e in g.edges] == [("e1", "action", "regulatory"),
                                                                  ("e2", "action", "intentional")]
    assert _out(wd, "0051", "action")["output"] == {"longitudinal": "stop", "lateral": "keep lane",
                                                    "text": "stay stopped"}
    kf = {k.index: k for k in clip.keyframes}
    assert kf[51].cot == "Stay stopped because the traffic light is red and the pedestrian on the right crosses from the right."
    assert kf[99].cot == "Accelerate."


def test_graphs_every_third_keyframe_and_fill_between(curated):
    clip, wd, _ = curated
    idx = [k.index for k in clip.keyframes]
    assert idx == list(range(15, 116, 4)) and clip.vqa_index == 119
    assert clip.meta["graph_keyframes"] == idx[::3]
    for k in idx:
        assert (wd / f"{k:04d}" / "graph.json").exists() == (k in idx[::3])
        assert (wd / f"{k:04d}" / "fill.json").exists() == (k not in idx[::3])


def test_merged_memory_and_unmerged_variant(curated):
    clip, _, _ = curated
    assert [k.memory for k in clip.keyframes] == MERGED == clip.meta["memory_merged"]
    un = clip.meta["memory_unmerged"]
    assert un[1] == "ego keeps its speed; traffic light is red"  # static fact repeated
    assert un[12] == "ego is stopped; traffic light is red; pedestrian ahead crosses from the right"  # per-entry name
    assert un[18] == "ego starts moving; traffic light is green; pedestrian on the left has cleared the ego's path"
    assert clip.meta["memory_variant"] == "merged"
    assert all(3 <= len(m.split()) <= 30 for m in MERGED)


def test_questions_and_their_answers(curated):
    clip, _, _ = curated
    q = clip.meta["questions"]
    assert clip.meta["question_kind"] == "object" and clip.meta["question_type"] == "easy"
    o = q["object"]
    # the pedestrian's two facts have too few plausible alternatives for a grid (few_distractors), so the ego is asked
    # about (the object question's last resort before the second pass with the whole vocabulary)
    assert o["question"] == "What does the ego do during the clip?"
    assert len(set(o["options"])) == 6 and len(o["correct"]) == 1
    assert o["options"][o["correct"][0]] == "ego is stopped, then starts moving"
    assert clip.mcq.correct == tuple(o["correct"]) and clip.mcq.question == o["question"]
    pa = q["past_anchor"]
    # the light alone (three colours) fits no grid of distractors, so the pedestrian is asked about
    assert pa["question"] == "What links the scene 8.0 seconds ago with the situation 3.2 seconds ago?"
    ped = "pedestrian on the right "
    assert sorted(pa["options"]) == sorted(f"{ped}{p}; later, {ped}{r}" for p in ("crosses from the right",
                                                                                    "waits at the roadside")
                                           for r in ("has cleared the ego's path", "enters the road",
                                                     "moves along the road"))
    assert pa["options"][pa["correct"][0]] == f"{ped}crosses from the right; later, {ped}has cleared the ego's path"
    assert pa["rationale"] == (f"[-8.0s] {ped}crosses from the right; [-3.2s] {ped}has cleared the ego's path. "
                               f"Thus, the answer is {'ABCDEF'[pa['correct'][0]]}.")
    mh = q["multi_hop"]
    assert [mh["options"][i] for i in mh["correct"]] == [
        "ego is stopped while traffic light is red, then ego speeds up while traffic light is green"]
    assert len(set(mh["options"])) == 6
    assert mh["rationale"].endswith(f"Thus, the answer is {'ABCDEF'[mh['correct'][0]]}.")
    hard = select_question(clip, "hard")
    assert hard.meta["question_kind"] == "past_anchor" and hard.meta["question_type"] == "hard"
    assert hard.mcq.options == tuple(pa["options"])


def test_verification_reads_the_memory_text(curated):
    clip, wd, _ = curated
    mem = s.MergedMemory.from_dict(_out(wd, "clip", "merge")["output"]).merged
    ages = tuple(round(0.4 * (len(mem) - i), 6) for i in range(len(mem)))
    pa = clip.meta["questions"]["past_anchor"]
    holds = [option_holds("past_anchor", pa["question"], o, mem, ages) for o in pa["options"]]
    assert [i for i, h in enumerate(holds) if h] == pa["correct"]
    assert not option_holds("object", "", "pedestrian on the right stands in the ego's path", mem, ages)
    assert option_holds("object", "", "traffic light is red", mem, ages)


def test_ablation_without_graph_keeps_every_evidence():
    clip = curate_clip(make_clip(), Counting(), use_graph=False)
    m = clip.meta["memory_merged"]
    assert m[0] == ("ego keeps its speed; traffic light is red; car on the right is parked; "
                    "pedestrian on the right waits at the roadside")
    assert m[1] == "ego keeps its speed; pedestrian on the right waits at the roadside"  # parked car stated once
    assert clip.meta["memory_unmerged"][1].count("car on the right is parked") == 1
    assert "car" not in " ".join(MERGED)  # with the graph, the parked car (off the path) is never in memory
    assert clip.meta["use_graph"] is False


def test_unmerged_keyframe_memory():
    clip = curate_clip(make_clip(), Counting(), merge=False, question="easy")
    assert [k.memory for k in clip.keyframes] == clip.meta["memory_unmerged"]
    assert clip.meta["memory_merged"] == MERGED and list(clip.meta["questions"]) == ["object"]


def test_memory_variant_swap(curated):
    clip = curated[0]
    un = with_memory_variant(clip, "unmerged")
    assert [k.memory for k in un.keyframes] == clip.meta["memory_unmerged"] != MERGED
    assert [k.cot for k in un.keyframes] == [k.cot for k in clip.keyframes] and un.mcq == clip.mcq
    assert un.meta["memory_variant"] == "unmerged" and clip.meta["memory_variant"] == "merged"
    assert [k.memory for k in with_memory_variant(un, "merged").keyframes] == MERGED
    with pytest.raises(ValueError, match="variant must be one of"):
        with_memory_variant(clip, "raw")
    import dataclasses
    bare = dataclasses.replace(clip, meta={k: v for k, v in clip.meta.items() if k != "memory_unmerged"})
    with pytest.raises(ValueError, match=f"clip {clip.clip_id!r}: no unmerged memory"):
        with_memory_variant(bare, "unmerged")


def test_lint_failures_are_regenerated(tmp_path):
    ann = Counting(broken={"build_graph": 1})
    clip = curate_clip(make_clip(), ann, tmp_path)
    assert clip.meta["regenerated"] == {"graph": 1}
    rec = json.loads((tmp_path / "hand-light" / "0015" / "graph.json").read_text())
    assert len(rec["rejected"]) == 1
    probs = rec["rejected"][0]["problems"]
    assert any(p.startswith("invalid_node:") and "'e99'" in p for p in probs)
    assert any(p.startswith("empty_rationale:") for p in probs) and any(p.startswith("unknown_category:") for p in probs)
    assert ("build_graph", tuple(probs)) in ann.feedback  # the second call was told what was wrong
    assert [k.memory for k in clip.keyframes] == MERGED


def test_lint_budget_exhausted_skips_the_clip(tmp_path):
    ann = Counting(broken={"build_graph": 99})
    with pytest.raises(CurationSkip) as e:
        curate_clip(make_clip(), ann, tmp_path)
    assert e.value.reason == "graph_lint" and "keyframe 15" in e.value.detail
    assert ann.calls["build_graph"] == 3
    calls = ann.calls["build_graph"]
    with pytest.raises(CurationSkip) as e2:  # the stored skip is replayed, not recomputed
        curate_clip(make_clip(), ann, tmp_path)
    assert e2.value.reason == "graph_lint" and ann.calls["build_graph"] == calls


def test_action_disagreeing_with_the_future_is_regenerated_then_skipped():
    ann = Counting(broken={"act": 1})
    curate_clip(make_clip(), ann, question="easy")
    assert ann.calls["act"] == 9 + 1  # 9 graph keyframes, one re-ask
    with pytest.raises(CurationSkip) as e:
        curate_clip(make_clip(), Counting(broken={"act": 3}), question="easy")
    assert e.value.reason == "action_mismatch" and "disagrees with the ground-truth future" in e.value.detail


def test_invalid_evidences_are_regenerated():
    ann = Counting(broken={"gather": 1})
    clip = curate_clip(make_clip(), ann, question="easy")
    assert clip.meta["regenerated"] == {"evidence": 1} and ann.calls["gather"] == 10
    assert ann.feedback[0] == ("gather", ("evidence id 'e1' is used 2 times",))
    assert [k.memory for k in clip.keyframes] == MERGED


def test_unverified_question_is_regenerated():
    ann = Counting(broken={"write_question": 1})
    clip = curate_clip(make_clip(), ann, question="easy")
    assert ann.calls["write_question"] == 2 and clip.meta["regenerated"] == {"question": 1}
    with pytest.raises(CurationSkip) as e:
        curate_clip(make_clip(), Counting(broken={"write_question": 3}), question="easy")
    assert e.value.reason == "no_question" and "question_unverified" in e.value.detail


def test_resume_reads_finished_stages_back(tmp_path):
    first = Counting()
    a = curate_clip(make_clip(), first, tmp_path)
    assert first.calls["ground"] == 26 and first.calls["build_graph"] == 9 and first.calls["fill"] == 17 and first.calls["merge"] == 1
    again = Counting()
    b = curate_clip(make_clip(), again, tmp_path)
    assert sum(again.calls.values()) == 0
    assert [k.memory for k in b.keyframes] == [k.memory for k in a.keyframes] and b.mcq == a.mcq
    part = Counting()
    curate_clip(make_clip(), part, tmp_path, recompute_from="graph")
    assert part.calls["ground"] == part.calls["act"] == 0
    assert part.calls["build_graph"] == 9 and part.calls["describe"] == 9 and part.calls["merge"] == 1
    with pytest.raises(ValueError):
        curate_clip(make_clip(), part, tmp_path, recompute_from="nonsense")


def test_changed_input_is_recomputed(tmp_path):
    curate_clip(make_clip(), Counting(), tmp_path)
    ann = Counting()
    clip = curate_clip(make_clip(with_ped=False), ann, tmp_path, question="easy")
    assert ann.calls["ground"] == 26  # same stage inputs (no frames), but the tracks changed
    assert ann.calls["merge"] == 1 and "pedestrian" not in " ".join(k.memory for k in clip.keyframes)


SCHEMAS = {"grounding": (s.GroundingInput, s.Grounding), "association": (s.AssociationInput, s.Association),
           "evidence": (s.EvidenceInput, s.Evidences), "action": (s.ActionInput, s.FinalAction),
           "graph": (s.GraphInput, s.DecisionGraph), "describe": (s.DescribeInput, s.MemoryDraft),
           "fill": (s.FillInput, s.MemoryDraft), "merge": (s.MergeInput, s.MergedMemory)}


def test_stored_stage_files_validate_against_their_schemas(curated):
    _, wd, _ = curated
    n = 0
    for p in sorted(wd.rglob("*.json")):
        rec = json.loads(p.read_text())
        if rec["stage"] == "question":
            pairs = [(s.QuestionInput, rec["input"]), (s.QuestionDraft, rec["output"]["draft"]),
                     (s.Verification, rec["output"]["verification"])]
        else:
            i_cls, o_cls = SCHEMAS[rec["stage"]]
            pairs = [(i_cls, rec["input"]), (o_cls, rec["output"])]
        for cls, inst in pairs:
            assert check(inst, cls.json_schema()) == [], (p, cls.__name__)
            assert cls.from_dict(inst).to_dict() == inst
            n += 1
    assert n == 2 * (9 * 6 + 17 * 2 + 1) + 3 * 3  # 9 graph keyframes, 17 filled, merge, 3 questions
    bad = json.loads((wd / "0051" / "graph.json").read_text())["output"]
    bad["edges"][0]["category"] = "because"
    del bad["nodes"][0]["label"]
    assert check(bad, s.DecisionGraph.json_schema()) == [
        "$.nodes[0]: missing 'label'",
        "$.edges[0].category: 'because' is not one of ['causal', 'temporal', 'intentional', 'regulatory', 'spatial']"]


def test_too_short_and_unknown_annotator():
    clip = make_clip()
    import dataclasses
    with pytest.raises(CurationSkip) as e:
        curate_clip(dataclasses.replace(clip, keyframes=clip.keyframes[:1]), Counting())
    assert e.value.reason == "too_short"
    with pytest.raises(AdmemoError, match="unknown annotator 'nope'"):
        make_annotator("nope")
    assert make_annotator("rule").name == "rule"
    assert np.isfinite(clip.keyframes[0].future_xy_m).all()
