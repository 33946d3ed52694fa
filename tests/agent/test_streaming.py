import numpy as np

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
