"""The streaming agent for deployment: one call per frame, memory kept inside.

    agent = StreamingAgent(load_policy("runs/rl/model"))  # memory mode and window T from the model's AgentSpec
    out = agent.step(frames, past_xy)            # frames (F, H, W, 3) uint8 as the spec's cameras, past_xy (16, 2) ego frame
    out.traj_xy, out.memory, out.cot             # (64, 2) m, or None when it did not decode
    agent.answer(question, options, frames)      # -> option index or None
    agent.write_memory(frame)                    # memory-writing mode: one frame + past memory -> memory

Keyframes are every ``keyframe_every`` calls (4 = 0.4 s at 10 Hz); on intermediate frames the agent
drives with the memory of the previous keyframe and discards the memory it writes (Sec. 3.1).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from admemo.agent.grammar import ANS_END, MEM_END, parse_answer, parse_driving
from admemo.agent.memory import MemoryMode, prompt_memory, written_entry
from admemo.agent.prompts import AgentSpec, build_driving, build_memwrite, build_vqa, driving_stop
from admemo.defaults import MAX_NEW_TOKENS, TEMPERATURE, TOP_P


@dataclass
class StepOutput:
    traj_xy: np.ndarray | None
    memory: str | None
    cot: str | None
    status: dict
    keyframe: bool


class StreamingAgent:
    def __init__(self, policy, memory_mode: MemoryMode | str | None = None, window: int | None = None,
                 temperature: float = TEMPERATURE, top_p: float = TOP_P, keyframe_every: int = 4, seed: int = 0,
                 max_new_tokens: int = MAX_NEW_TOKENS):
        """memory_mode / window: None = from the model's saved ``agent_spec`` (else "ours" / T = WINDOW).

        ``spec.cameras`` / ``spec.frames_per_camera`` say which frames :meth:`step` expects, camera-major."""
        c = policy.config
        self.policy = policy.eval()
        base = getattr(policy, "agent_spec", None) or AgentSpec.for_bins(c.n_bins, c.traj_stride, c.hist_stride)
        mode = MemoryMode(memory_mode or (base.memory_mode if getattr(policy, "agent_spec", None) else MemoryMode.ours))
        if mode is MemoryMode.reference:
            raise ValueError("StreamingAgent: memory mode 'reference' needs curated memory, which a live stream lacks; "
                             "use 'ours', 'cot' or 'none'")
        self.spec = base.replace(memory_mode=mode, window=base.window if window is None else window)
        self.temperature, self.top_p, self.every, self.max_new = temperature, top_p, keyframe_every, max_new_tokens
        self.gen = torch.Generator().manual_seed(seed)
        self.memory: list[str | None] = []
        self._calls = 0
        self.last_text: str | None = None

    def reset(self) -> None:
        self.memory, self._calls = [], 0

    def _memory(self) -> list[str | None]:
        return prompt_memory(self.spec, None, len(self.memory), self.memory)

    def _gen(self, prompt, stop):
        return self.policy.generate([prompt], self.temperature, self.top_p, self.max_new, (stop,), self.gen)[0]

    def step(self, frames: np.ndarray, past_xy: np.ndarray) -> StepOutput:
        keyframe = self._calls % self.every == 0
        self._calls += 1
        out = self._gen(build_driving(self.spec, np.asarray(frames), np.asarray(past_xy), self._memory()), driving_stop(self.spec)[0])
        A = self.spec.action_space
        p = parse_driving(out.text, A.n_tokens, A.n_bins)
        v0 = float(self.spec.history.current_speed(np.asarray(past_xy)))
        traj = A.decode(np.array(p.traj_ids), v0) if p.traj_ids else None
        if keyframe and self.spec.memory_mode.feeds_own_entries:
            self.memory.append(written_entry(self.spec, p.cot, p.memory))  # None: an empty slot
            del self.memory[:-max(self.spec.window, 1)]  # only the last T entries can be shown again
        return StepOutput(traj, p.memory, p.cot, p.status, keyframe)

    def answer(self, question: str, options, frames: np.ndarray) -> int | None:
        out = self._gen(build_vqa(self.spec, np.asarray(frames), self._memory(), question, options), ANS_END)
        p = parse_answer(out.text, len(options))
        return ord(p.answer) - ord("A") if p.answer else None

    def write_memory(self, frame: np.ndarray) -> str | None:
        out = self._gen(build_memwrite(self.spec, np.asarray(frame), self._memory()), MEM_END)
        text = self.last_text = out.text  # the raw response (memory-writing tools record it)
        i, j = text.find("<|mem_start|>"), text.find(MEM_END)
        mem = text[i + len("<|mem_start|>"):j].strip() if 0 <= i < j else None
        self.memory.append(mem)
        del self.memory[:-max(self.spec.window, 1)]
        return mem
