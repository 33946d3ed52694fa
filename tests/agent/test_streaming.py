from admemo.agent.streaming import StreamingAgent
from admemo.agent.prompts import ClipFrames
from admemo.schema import read_clips
from admemo.trajectory import history_xy


def test_streaming_agent_keeps_memory_per_keyframe(tiny_model_factory, tiny_data):
    m = tiny_model_factory()
    clip = next(read_clips(tiny_data / "test.parquet"))
    frames = ClipFrames(clip)
    agent = StreamingAgent(m, "ours", window=8, max_new_tokens=8)
    k0 = clip.keyframes[0].index
    outs = [agent.step(frames.at(k0 + t), history_xy(clip, k0 + t)) for t in range(6)]
    assert [o.keyframe for o in outs] == [True, False, False, False, True, False]
    assert len(agent.memory) == 2  # intermediate frames reuse the keyframe memory
    ans = agent.answer(clip.mcq.question, clip.mcq.options, frames.at(clip.vqa_index))
    assert ans is None or 0 <= ans < len(clip.mcq.options)
    agent.write_memory(frames.at(k0, 1)[0])
    assert len(agent.memory) == 3
    agent.reset()
    assert agent.memory == []


def test_streaming_agent_refuses_reference_and_keeps_only_the_window(tiny_model_factory, tiny_data):
    import pytest
    m = tiny_model_factory()
    with pytest.raises(ValueError, match="reference"):
        StreamingAgent(m, "reference")
    clip = next(read_clips(tiny_data / "test.parquet"))
    frames = ClipFrames(clip)
    agent = StreamingAgent(m, "ours", window=2, max_new_tokens=4, keyframe_every=1)
    k0 = clip.keyframes[0].index
    for t in range(4):
        agent.step(frames.at(k0 + t), history_xy(clip, k0 + t))
    assert len(agent.memory) == 2  # older entries can never be shown again (T = 2)


def test_streaming_agent_reads_the_models_format(tiny_model_factory):
    from admemo.agent.spec import AgentSpec
    m = tiny_model_factory()
    c = m.config
    m.agent_spec = AgentSpec.for_bins(c.n_bins, c.traj_stride, c.hist_stride, "cot", 3)
    a = StreamingAgent(m)
    assert (a.spec.memory_mode, a.spec.window) == ("cot", 3)
    b = StreamingAgent(m, "none", window=7)  # flags override the saved format
    assert (b.spec.memory_mode, b.spec.window, b.spec.action_space) == ("none", 7, m.agent_spec.action_space)
