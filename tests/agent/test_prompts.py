import numpy as np

from admemo.agent.grammar import IMAGE
from admemo.agent.memory import prompt_memory
from admemo.agent.prompts import (AgentSpec, ClipFrames, answer_target, driving_prompt, driving_target, memwrite_prompt,
                                  vqa_prompt)
from admemo.schema import read_clips


def test_prompts_for_every_mode_and_memory_mode(tiny_data):
    clip = next(read_clips(tiny_data / "test.parquet"))
    fr = ClipFrames(clip)
    k = 5
    for mode in ("none", "cot", "ours", "reference"):
        spec = AgentSpec.for_bins(128, 8, 5, mode, window=3)
        entries = prompt_memory(spec, clip, k)
        p = driving_prompt(spec, clip, fr, k, entries)
        assert p.text.startswith(IMAGE * 4 + "<|traj_history_start|>") and p.text.endswith("Drive.\n")
        assert p.images.shape[0] == 4
        if mode == "none":
            assert "Memory:" not in p.text and entries == []
        else:
            lines = [ln for ln in p.text.split("\n") if ln.startswith("[-")]
            assert [ln.split("]")[0] for ln in lines] == ["[-0.4s", "[-0.8s", "[-1.2s"]  # newest first, window 3
            src = clip.keyframes[k - 1].cot if mode == "cot" else clip.keyframes[k - 1].memory
            assert lines[0] == f"[-0.4s] {src}"
        q = vqa_prompt(spec, clip, fr, entries)
        assert "Question:" in q.text and "Options: A." in q.text
        m = memwrite_prompt(spec, clip, fr, k, entries)
        assert m.text.startswith(IMAGE + "\n") and m.images.shape[0] == 1
    spec = AgentSpec.for_bins(128, 8, 5, "ours")
    t = driving_target(spec, clip, k)
    assert t.count("<i") == spec.action_space.n_tokens and clip.keyframes[k].memory in t
    assert driving_target(spec, clip, k, "").count("<|mem_start|>  <|mem_end|>") == 1  # baselines: empty memory
    assert answer_target(clip).endswith("<|answer_end|>")


def test_sample_count_matches_built_samples(tiny_data):
    from admemo.training.samples import clip_samples, count_samples
    clip = next(read_clips(tiny_data / "sft.parquet"))
    for mode in ("none", "cot", "ours"):
        spec = AgentSpec.for_bins(128, 8, 5, mode, window=3)
        for c1 in (0.0, 1.0):
            assert count_samples(spec, clip, c1) == len(clip_samples(spec, clip, c1))


def test_mcq_target_ends_its_rationale_with_the_chosen_option():
    from admemo.agent.prompts import mcq_target
    from admemo.schema.clip import MCQ
    allway = MCQ("Who first?", ("left car arrives earlier", "ego arrives earlier", "within 0.5 s"), (1,),
                 "[-2.0s] ego arrives; [-1.2s] left car arrives; so ego > left car: ego arrives earlier. Thus, the answer is B.")
    assert mcq_target(allway) == ("<|answer_start|> [-2.0s] ego arrives; [-1.2s] left car arrives; so ego > left car: "
                                  "ego arrives earlier. Answer: B <|answer_end|>")  # already restated: unchanged
    graph = MCQ("What links the scene 2.4 seconds ago with the situation 0.8 seconds ago?",
                ("car ahead brakes; later, car ahead is stopped", "car ahead leads the ego; later, car ahead brakes"), (1,),
                "[-2.4s] car ahead leads the ego; [-0.8s] car ahead brakes. Thus, the answer is B.")
    assert mcq_target(graph) == ("<|answer_start|> [-2.4s] car ahead leads the ego; [-0.8s] car ahead brakes; so: car ahead "
                                 "leads the ego; later, car ahead brakes (B). Answer: B <|answer_end|>")
    # and the prompt lists a decision-graph question's options with the letter after each, the all-way's before
    from admemo.agent.prompts import build_vqa
    spec = AgentSpec.for_bins(16, 8, 5, "none")
    text = build_vqa(spec, np.zeros((0, 1, 1, 3), np.uint8), [], graph.question, graph.options).text
    assert text.endswith("Options:\ncar ahead brakes; later, car ahead is stopped (A)\ncar ahead leads the ego; later, "
                         "car ahead brakes (B)\n")
    text = build_vqa(spec, np.zeros((0, 1, 1, 3), np.uint8), [], allway.question, allway.options).text
    assert text.endswith("Options: A. left car arrives earlier B. ego arrives earlier C. within 0.5 s\n")


def test_answer_choice_scores_the_restated_option_of_decision_graph_questions():
    """Hand-made replies: a decision-graph answer counts the option it restates word for word (as listed, its ``(X)``
    and spacing aside), else its letter; an all-way answer counts its letter only."""
    from admemo.agent.prompts import answer_choice, mcq_target
    from admemo.schema.clip import MCQ
    opts = ("car ahead brakes; later, car ahead is stopped", "car ahead leads the ego; later, car ahead brakes",
            "car ahead leads the ego; later, car ahead is stopped")
    q = MCQ("What links the scene 2.4 seconds ago with the situation 0.8 seconds ago?", opts, (1,),
            "[-2.4s] car ahead leads the ego; [-0.8s] car ahead brakes. Thus, the answer is B.")
    ask = lambda text: answer_choice(text, q.question, q.options)  # noqa: E731
    target = mcq_target(q)
    assert ask(target).chosen == 1 and ask(target).letter == 1 and ask(target).restated == 1
    bound_wrong = target.replace("(B). Answer: B", "(A). Answer: A")  # right text, wrong letter: the text counts
    assert (ask(bound_wrong).letter, ask(bound_wrong).restated, ask(bound_wrong).chosen) == (0, 1, 1)
    spaced = "<|answer_start|> so:  car ahead brakes;  later, car ahead is stopped. Answer: C <|answer_end|>"
    assert ask(spaced).chosen == 0  # the E3b form (no letter), spacing collapsed
    for text in ("<|answer_start|> so: car ahead leads the ego (B). Answer: C <|answer_end|>",  # a prefix of two options
                 "<|answer_start|> so: car ahead brakes; later, car ahead is stopped; or B. Answer: C <|answer_end|>",
                 "<|answer_start|> [-0.8s] car ahead brakes. Answer: C <|answer_end|>"):  # nothing restated
        assert ask(text).restated == -1 and ask(text).chosen == 2
    assert ask("garbage").chosen == -1
    allway = MCQ("Who first?", ("left car arrives earlier", "ego arrives earlier", "within 0.5 s"), (1,), "")
    text = "<|answer_start|> so: ego arrives earlier. Answer: A <|answer_end|>"
    assert answer_choice(text, allway.question, allway.options).chosen == 0  # the all-way world scores the letter
