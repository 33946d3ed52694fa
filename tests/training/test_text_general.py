"""Generated general-driving text (the curation's own merge, question writers and verifier) for text pretraining."""

import numpy as np

from admemo.agent.spec import AgentSpec
from admemo.curation.graph import schemas as s
from admemo.curation.graph.grammar import EGO, PREDICATES, class_of, parse_entry
from admemo.curation.graph.questions import entry_ages, option_holds
from admemo.eval.general.memory import NAMES
from admemo.eval.general.reading import read_option
from admemo.training.text_general import (answer_breakdown, draw_general, general_batch, general_episode, heldout_report,
                                          memwrite_sample, vqa_sample)

SPEC = AgentSpec.for_bins(16, 8, 5, "reference", 30)


def test_episodes_are_in_the_grammar_and_their_questions_verify():
    rng = np.random.default_rng(0)
    kinds = set()
    for which in ("easy", "hard", "hard", "hard"):
        ep, kind = draw_general(rng, (8, 24), which)
        kinds.add(kind)
        assert s.QUESTION_TYPE[kind] == which and len(ep.memory) >= 8
        for e in ep.entries:
            st = parse_entry(e, NAMES)
            assert list(st)[0] == EGO and len(st) == len(e.split("; "))  # every statement parses, ego first
            assert all(p in PREDICATES[class_of(n)] for n, p in st.items())
        d = ep.questions[kind]
        holds = [option_holds(kind, d.question, o, ep.memory, entry_ages(len(ep.memory))) for o in d.options]
        assert [i for i, h in enumerate(holds) if h] == sorted(d.correct) and len(d.options) == s.N_OPTIONS
        # the reader's ceiling answers it from the entry texts alone
        from admemo.schema.clip import MCQ
        assert read_option(ep.entries, MCQ(d.question, d.options, d.correct), kind) in d.correct
    assert kinds & {"past_anchor", "multi_hop"}


def test_an_episode_without_a_question_of_a_kind_leaves_that_kind_out():
    # the question builders raise NoQuestion when the memory supports none (a short episode whose ego never
    # changes its motion has no multi-hop question): the episode leaves the kind out instead of failing
    left_out = 0
    for seed in range(40):
        ep = general_episode(np.random.default_rng(seed), 4, ("object", "past_anchor", "multi_hop"))
        assert set(ep.questions) <= {"object", "past_anchor", "multi_hop"}
        left_out += len(ep.questions) < 3
    assert left_out > 0


def test_samples_are_the_sft_formats_and_batches_are_deterministic():
    rng = np.random.default_rng(1)
    ep, kind = draw_general(rng, (8, 12), "hard")
    p, t = vqa_sample(SPEC, ep, kind)
    assert p.images is None and "Question: " in p.text and ep.questions[kind].question in p.text
    assert t.startswith("<|answer_start|> [-") and t.rstrip().endswith("<|answer_end|>") and "Answer: " in t
    p, t = memwrite_sample(SPEC, ep, 3)
    assert p.text.endswith("Write memory.\n") and ep.entries[2] in p.text and ep.entries[3] not in p.text.split("[-0.4s]")[0]
    assert t == f"<|mem_start|> {ep.entries[3]} <|mem_end|>"
    a = general_batch(np.random.default_rng([0, 1, 7]), SPEC, 6, 2, (8, 12), 0.5)
    b = general_batch(np.random.default_rng([0, 1, 7]), SPEC, 6, 2, (8, 12), 0.5)
    assert [x[1] for x in a] == [x[1] for x in b]
    assert all(x[1].startswith("<|mem_start|>") for x in a[:2]) and all(x[1].startswith("<|answer_start|>") for x in a[2:])


def _hard_mcq():
    from admemo.schema.clip import MCQ
    ep, kind = draw_general(np.random.default_rng(1), (8, 12), "hard")
    d = ep.questions[kind]
    return MCQ(d.question, d.options, d.correct), vqa_sample(SPEC, ep, kind)[1]


def test_answer_breakdown_reads_the_restated_option_its_letter_and_the_citations():
    from admemo.schema.clip import MCQ
    q, target = _hard_mcq()
    c = q.correct[0]
    r = answer_breakdown(target, q, target)  # the target itself: all right
    assert r["parsed"] and r["correct"] and r["restated_option"] == c and r["restated_letter"] == MCQ.letter(c)
    assert r["letter_matches_restated"] and r["cites_exact"]
    wrong = MCQ.letter((c + 1) % 6)
    r = answer_breakdown(target.replace(f"Answer: {MCQ.letter(c)}", f"Answer: {wrong}"), q, target)
    assert r["parsed"] and not r["correct_letter"] and r["restated_option"] == c and not r["letter_matches_restated"]
    assert r["correct"]  # scored by the restated option (agent.prompts.answer_choice)
    cites = target.split("so: ")[0].split("<|answer_start|>")[1].strip()
    old = f"<|answer_start|> [-9.9s] x; so: {q.options[c]}. Answer: {MCQ.letter(c)} <|answer_end|>"  # E3b's form
    r = answer_breakdown(old, q, target)
    assert r["restated_option"] == c and r["restated_letter"] is None and r["letter_matches_restated"]
    assert not r["cites_exact"] and cites.startswith("[-")
    r = answer_breakdown("<|answer_start|> so: a car flies (B). Answer: B <|answer_end|>", q, target)
    assert r["restated"] == "a car flies" and r["restated_option"] is None and not r["letter_matches_restated"]
    r = answer_breakdown("garbage", q, target)
    assert not r["parsed"] and not r["correct"] and r["restated"] is None


class _FirstOption:
    """A stand-in model that always restates the first listed option and answers its letter."""

    def generate(self, prompts, temperature, top_p, max_new_tokens, stop):
        from types import SimpleNamespace
        outs = []
        for p in prompts:
            first = p.text.split("Options:\n")[1].strip().split("\n")[0]
            outs.append(SimpleNamespace(text=f"<|answer_start|> [-0.4s] x; so: {first}. Answer: A <|answer_end|>"))
        return outs


def test_heldout_report_counts_the_reading_of_every_answer():
    rep = heldout_report(_FirstOption(), SPEC, 4, 0, (8, 12), writing=False, keep_answers=True)
    for which in ("easy", "hard"):
        rd, rows = rep[f"reading_{which}"], rep[f"answers_{which}"]
        assert len(rows) == 4 and rd["parsed"] == 1.0 and rd["restated_is_option"] == 1.0
        assert rd["letter_matches_restated"] == 1.0 and rd["cites_exact"] == 0.0 and rd["answer_letters"]["A"] == 4
        assert rep[f"mcq_acc_{which}"] == np.mean([0 in r["correct_options"] for r in rows])
