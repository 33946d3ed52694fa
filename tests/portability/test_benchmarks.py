"""LingoQA / WaymoQA loaders on small hand-made files in their real formats (malformed rows named and counted),
Lingo-Judge on a tiny random DeBERTa with a local tokenizer, WaymoQA letter scoring."""

import json

import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from admemo.errors import AdmemoError, MissingFileError
from admemo.portability.benchmarks import (LingoJudge, WaymoQAReport, load_lingoqa, load_waymoqa, score_waymoqa,
                                           waymoqa_frames_path)
from admemo.schema.io import SkipReport

IMGS = [f"images/val/seg1/{i}.jpg" for i in range(5)]


def lingo_file(tmp_path, rows):
    cols = {c: [r[c] for r in rows] for c in ("question_id", "segment_id", "question", "answer", "images")}
    p = tmp_path / "val.parquet"
    pq.write_table(pa.table(cols), p)
    return p


def test_lingoqa_loader_groups_references_and_counts_bad_rows(tmp_path):
    rows = [dict(question_id="q1", segment_id="seg1", question="Is it safe to go?", answer="No, a car is crossing.", images=IMGS),
            dict(question_id="q1", segment_id="seg1", question="Is it safe to go?", answer="No.", images=IMGS),
            dict(question_id="q2", segment_id="seg1", question="What colour is the light?", answer="Red.", images=IMGS),
            dict(question_id="q2", segment_id="seg1", question="What colour is the light?", answer="", images=IMGS),
            dict(question_id="q3", segment_id="seg1", question="Why stop?", answer="A pedestrian.", images=IMGS),
            dict(question_id="q3", segment_id="seg2", question="Why stop?", answer="Someone crosses.", images=IMGS),
            dict(question_id="q4", segment_id="seg1", question="Any cyclists?", answer="Yes.", images=[])]
    rep = SkipReport()
    items = load_lingoqa(lingo_file(tmp_path, rows), report=rep)
    assert [i.question_id for i in items] == ["q1", "q2"]
    assert items[0].references == ["No, a car is crossing.", "No."] and items[1].references == ["Red."]
    assert items[0].images[0] == tmp_path / IMGS[0]
    assert rep.count == 4  # q2's empty answer, both q3 rows (segments disagree), q4 (no images)
    assert any("row 3 (question_id 'q2'): empty or invalid answer" in r for r in rep.reasons)
    assert any("question_id 'q3': rows [4, 5] disagree on segment_id" in r for r in rep.reasons)
    pq.write_table(pa.table({"question_id": ["q"], "question": ["x"]}), tmp_path / "bad.parquet")
    with pytest.raises(AdmemoError, match=r"missing column\(s\) \['segment_id', 'answer', 'images'\]"):
        load_lingoqa(tmp_path / "bad.parquet")
    (tmp_path / "junk.parquet").write_text("not parquet")
    with pytest.raises(AdmemoError, match="junk.parquet: not a readable Parquet file"):
        load_lingoqa(tmp_path / "junk.parquet")
    with pytest.raises(MissingFileError):
        load_lingoqa(tmp_path / "nope.parquet")


def test_lingo_judge_input_truncation_and_max_over_references(judge_dir, tmp_path):
    import torch
    j = LingoJudge(judge_dir)
    assert j.text("Is it SAFE?", "No.", "Yes") == "[cls]\nquestion: is it safe?\nanswer: no.\nstudent: yes"
    enc = j.encode([j.text("q", "a", "car " * 500)])
    assert enc["input_ids"].shape[1] == 128  # truncated at 128 tokens
    assert j.scores([("IS IT SAFE?", "NO.", "YES")]) == j.scores([("is it safe?", "no.", "yes")])  # lower-cased
    rows = [dict(question_id="q1", segment_id="s", question="Is it safe to go?", answer="No, a car is crossing.", images=IMGS),
            dict(question_id="q1", segment_id="s", question="Is it safe to go?", answer="No.", images=IMGS),
            dict(question_id="q2", segment_id="s", question="What colour is the light?", answer="Red.", images=IMGS)]
    items = load_lingoqa(lingo_file(tmp_path, rows))
    preds = ["No, a car is crossing.", "Yes, red."]
    res = j.judge(items, preds)
    s = j.scores([(items[0].question, r, preds[0]) for r in items[0].references])
    assert res[0][0] == pytest.approx(max(s), abs=1e-6) and res[0][1] == (max(s) > 0)
    with torch.no_grad():  # the decision is the sign of the max logit
        head = j.model.classifier
        head.weight.zero_()
        head.bias.fill_(0.5)
        assert [c for _, c in j.judge(items, preds)] == [True, True]
        head.bias.fill_(-0.5)
        assert [c for _, c in j.judge(items, preds)] == [False, False]
    with pytest.raises(ValueError, match="2 LingoQA items but 1 predictions"):
        j.judge(items, preds[:1])


def waymo_lines():
    ok = dict(token="seg-a", type="video", question="What does the ego do after the bus?", category="prediction",
              options=["stops", "turns left", "keeps going"], answer_index=2)
    return [json.dumps(ok),
            json.dumps({**ok, "token": "seg-b", "category": "planning", "answer_index": 0}),
            json.dumps({**ok, "type": "image"}),
            "{not json",
            json.dumps([1, 2]),
            json.dumps({k: v for k, v in ok.items() if k != "category"}),
            json.dumps({**ok, "type": "lidar"}),
            json.dumps({**ok, "answer_index": 3}),
            json.dumps({**ok, "answer_index": True}),
            json.dumps({**ok, "options": ["only one"]}),
            ""]


def test_waymoqa_loader_keeps_video_questions_and_counts_bad_lines(tmp_path):
    p = tmp_path / "waymoqa.jsonl"
    p.write_text("\n".join(waymo_lines()) + "\n")
    rep = WaymoQAReport()
    items = load_waymoqa(p, rep)
    assert [(i.token, i.line, i.answer_index) for i in items] == [("seg-a", 1, 2), ("seg-b", 2, 0)]
    assert rep.image_questions == 1 and rep.count == 7
    text = " | ".join(rep.reasons)
    for want in ("line 4: not JSON", "line 5: not a JSON object", "line 6: missing field(s) ['category']",
                 "line 7: type 'lidar'", "line 8: answer_index 3 is not an index"):
        assert want in text
    with pytest.raises(MissingFileError):
        load_waymoqa(tmp_path / "none.jsonl")
    (tmp_path / "frames" / "seg-a").mkdir(parents=True)
    (tmp_path / "frames" / "seg-b.mp4").write_bytes(b"")
    assert waymoqa_frames_path(tmp_path / "frames", "seg-a") == tmp_path / "frames" / "seg-a"
    assert waymoqa_frames_path(tmp_path / "frames", "seg-b").name == "seg-b.mp4"
    with pytest.raises(MissingFileError, match="seg-c"):
        waymoqa_frames_path(tmp_path / "frames", "seg-c")


def test_waymoqa_scoring_by_letter_extraction_per_category(tmp_path):
    p = tmp_path / "w.jsonl"
    p.write_text("\n".join(waymo_lines()[:2]) + "\n" + json.dumps(dict(token="seg-c", type="video", question="q?",
                 category="prediction", options=["a", "b"], answer_index=1)) + "\n")
    items = load_waymoqa(p)
    r = score_waymoqa(items, ["The answer is C.", "B", "I am not sure"])
    assert r["correct"] == 1 and r["n"] == 3 and r["unparsed"] == 1 and r["accuracy"] == pytest.approx(1 / 3)
    assert r["per_category"] == {"planning": {"accuracy": 0.0, "n": 1}, "prediction": {"accuracy": 0.5, "n": 2}}
