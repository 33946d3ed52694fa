"""A saved model as a closed-loop driver: frames rendered from the episode, one ``generate`` per keyframe.

Prompts are the open-loop driving prompts (:func:`admemo.agent.prompts.build_driving`): the frames of
the agent spec's cameras (the clip's rig: same names, intrinsics and mounts as the dataset, rendered
from the episode's current state by :class:`admemo.sim.render.CameraRenderer`; the latest frames at
t0-0.3 ... t0, camera-major), the 16-pose history of the ego's own driven track, and the memory the
episode wrote (windowed by :func:`admemo.agent.memory.prompt_memory`).
"""

from __future__ import annotations

import numpy as np
import torch

from admemo.agent.grammar import parse_driving
from admemo.agent.memory import MemoryMode, prompt_memory
from admemo.agent.prompts import build_driving, driving_stop
from admemo.agent.spec import AgentSpec
from admemo.closedloop.episode import DriverOutput, Observation
from admemo.defaults import MAX_NEW_TOKENS, TEMPERATURE, TOP_P
from admemo.schema.clip import CameraIntrinsics
from admemo.sim.render import Box, CameraRenderer, vehicle_color


class EpisodeCameras:
    """Renders an episode's rig frames at clip indices (cached per camera and index)."""

    def __init__(self, rig: dict[str, CameraIntrinsics]):
        self.rig = rig
        self._r: dict = {}
        self._cache: dict = {}

    def frame(self, world, name: str, k: int) -> np.ndarray:
        """(H, W, 3) uint8 frame of camera ``name`` at clip index ``k`` (clamped to 0) of ``world``."""
        k = max(0, int(k))
        key = (id(world), name, k)
        if key not in self._cache:
            if (id(world), name) not in self._r:
                intr = self.rig[name]
                self._r[(id(world), name)] = CameraRenderer(intr, world.inter, intr.yaw_rad)
            rec = world.rec
            boxes = [Box(np.array([*rec["xy"][k][j], world.lwh[j, 2] / 2]), float(rec["yaw"][k][j]), world.lwh[j],
                           vehicle_color(vid)) for j, vid in enumerate(world.ids) if rec["valid"][k][j]]
            self._cache[key] = self._r[(id(world), name)].render(rec["ego_xy"][k], float(rec["ego_yaw"][k]), boxes)
        return self._cache[key]

    def prompt_frames(self, world, k: int, names, counts) -> np.ndarray:
        """(F, H, W, 3) camera-major, each camera's ``n`` latest frames oldest first."""
        return np.stack([self.frame(world, name, k - j) for name, n in zip(names, counts) for j in range(n - 1, -1, -1)])

    def forget(self, world) -> None:
        """Drop the cached frames of a finished episode."""
        self._cache = {key: v for key, v in self._cache.items() if key[0] != id(world)}


class PolicyDriver:
    """Any :class:`~admemo.models.base.Policy` with its :class:`AgentSpec` as a closed-loop driver.

    rig: {camera name: intrinsics} of the dataset (``clip.cameras``); the first is the default camera
    when the spec names none."""

    def __init__(self, policy, spec: AgentSpec, rig: dict[str, CameraIntrinsics], temperature: float = TEMPERATURE,
                 top_p: float = TOP_P, max_new_tokens: int = MAX_NEW_TOKENS, generator: torch.Generator | None = None):
        self.policy, self.spec, self.A = policy, spec, spec.action_space
        self.memory_mode, self.reference_kind = spec.memory_mode, spec.reference_kind
        names = spec.cameras if spec.cameras is not None else (next(iter(rig)),)
        missing = [n for n in names if n not in rig]
        if missing:
            from admemo.errors import AdmemoError
            raise AdmemoError(f"the model's cameras {missing} are not in the dataset's rig {list(rig)}")
        self.names, self.counts = names, spec.camera_counts(len(names))
        self.cameras = EpisodeCameras(rig)
        self.temperature, self.top_p, self.max_new_tokens, self.generator = temperature, top_p, max_new_tokens, generator
        # the entries a prompt shows are the episode's own (written, or curated on the fly): window them as "ours"
        self._window_spec = spec if spec.memory_mode is not MemoryMode.reference else spec.replace(memory_mode=MemoryMode.ours)

    def prompt(self, o: Observation):
        frames = self.cameras.prompt_frames(o.world, o.k, self.names, self.counts)
        entries = prompt_memory(self._window_spec, None, len(o.memory), o.memory)
        return build_driving(self.spec, frames, o.history_xy, entries, key=(o.episode, o.k))

    def drive(self, obs: list[Observation]) -> list[DriverOutput]:
        prompts = [self.prompt(o) for o in obs]
        outs = self.policy.generate(prompts, self.temperature, self.top_p, self.max_new_tokens, driving_stop(self.spec),
                                    self.generator)
        res = []
        for o, out in zip(obs, outs):
            p = parse_driving(out.text, self.A.n_tokens, self.A.n_bins)
            tok = np.array(p.traj_ids) if p.traj_ids else None
            res.append(DriverOutput(tok, None if tok is None else self.A.decode(tok, o.ego_speed), p.cot, p.memory,
                                    dict(p.status)))
        return res
