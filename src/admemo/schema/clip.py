"""Typed driving clips at 10 Hz.

A :class:`Clip` holds everything the library reads: the ego track, other agents' cuboid tracks,
camera frames, keyframes with their curated labels and the clip's multiple-choice question.
All poses are in one fixed *world* frame of the clip (x, y, z in m, yaw in rad, counter-clockwise
from +x); labels that live in the ego frame at a keyframe say so in their name.

Shapes: ``T`` timeline samples (10 Hz), ``A`` agents, ``F`` frames of one camera, ``M`` = 64 future
waypoints. Every array of poses has a validity mask; invalid samples are masked, never dropped.

Validation (:meth:`Clip.validate`) raises :class:`ClipError`, whose message names the clip and the
field, e.g. ``clip 'aws-000012': ego.xyz[37] is NaN``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

DT_S = 0.1
"""Timeline step (s): tracks are sampled at 10 Hz."""
KEYFRAME_STRIDE = 4
"""Keyframes are every 4 samples = 0.4 s."""
FUTURE_STEPS = 64
"""Future horizon in samples (6.4 s)."""
HISTORY_STEPS = 16
"""History in samples (1.6 s: t0-1.5 s ... t0)."""
FRAMES_PER_KEYFRAME = 4
"""Camera input per keyframe: frames at t0-0.3 s ... t0."""


class ClipError(ValueError):
    """A clip that breaks the schema. The message names the clip and the field."""

    def __init__(self, clip_id: str, field_name: str, problem: str):
        self.clip_id, self.field_name, self.problem = clip_id, field_name, problem
        super().__init__(f"clip {clip_id!r}: {field_name} {problem}")


@dataclass(frozen=True)
class EgoTrack:
    """Ego poses on the clip timeline.

    t_s: (T,) timestamps, s, strictly increasing, 10 Hz.
    xyz_m: (T, 3) rig-origin position in the world frame, m.
    yaw_rad: (T,) heading, rad.
    speed_mps: (T,) speed, m/s (>= 0).
    valid: (T,) bool.
    """

    t_s: np.ndarray
    xyz_m: np.ndarray
    yaw_rad: np.ndarray
    speed_mps: np.ndarray
    valid: np.ndarray


@dataclass(frozen=True)
class AgentTracks:
    """Other road users as cuboid tracks on the ego timeline.

    ids: (A,) track ids (str). classes: (A,) class names ("car", "pedestrian", ...).
    size_lwh_m: (A, 3) length, width, height, m.
    xyz_m: (A, T, 3) cuboid centre, world frame, m. yaw_rad: (A, T). valid: (A, T) bool.
    """

    ids: tuple[str, ...]
    classes: tuple[str, ...]
    size_lwh_m: np.ndarray
    xyz_m: np.ndarray
    yaw_rad: np.ndarray
    valid: np.ndarray

    @property
    def num(self) -> int:
        return len(self.ids)

    @staticmethod
    def empty(num_t: int) -> "AgentTracks":
        return AgentTracks((), (), np.zeros((0, 3)), np.zeros((0, num_t, 3)), np.zeros((0, num_t)),
                           np.zeros((0, num_t), bool))


@dataclass(frozen=True)
class CameraIntrinsics:
    """Pinhole intrinsics (pixels) and the mount on the ego rig (m, rad; pitch > 0 looks down)."""

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    mount_xyz_m: tuple[float, float, float] = (1.5, 0.0, 1.5)
    pitch_rad: float = 0.0


@dataclass(frozen=True)
class CameraFrames:
    """Frames of one camera. t_s: (F,) increasing; images: F encoded PNG/JPEG byte strings."""

    name: str
    t_s: np.ndarray
    images: tuple[bytes, ...]
    intrinsics: CameraIntrinsics

    def index_at(self, t_s: float, tol_s: float = 1e-3) -> int:
        """Index of the frame at time ``t_s`` (within ``tol_s``); KeyError if there is none."""
        i = int(np.argmin(np.abs(self.t_s - t_s))) if len(self.t_s) else -1
        if i < 0 or abs(self.t_s[i] - t_s) > tol_s:
            raise KeyError(f"camera {self.name!r} has no frame at t={t_s:.3f}s")
        return i


@dataclass(frozen=True)
class Keyframe:
    """One keyframe and its curated labels.

    index: position on the clip timeline (ego.t_s[index] is t0).
    memory: reference memory entry written at this keyframe (text).
    cot: reference chain of thought (text).
    future_xy_m: (64, 2) ground-truth future, ego frame at t0 (x forward, y left), m.
    """

    index: int
    memory: str
    cot: str
    future_xy_m: np.ndarray


@dataclass(frozen=True)
class MCQ:
    """Multiple-choice question asked at the end of the clip.

    correct: indices into ``options`` that are right (several when events tie).
    """

    question: str
    options: tuple[str, ...]
    correct: tuple[int, ...]
    rationale: str = ""

    @staticmethod
    def letter(i: int) -> str:
        return chr(ord("A") + i)


@dataclass(frozen=True)
class Clip:
    """A driving clip. ``keyframes`` are the driving steps; the VQA step is ``vqa_index``."""

    clip_id: str
    ego: EgoTrack
    agents: AgentTracks
    cameras: tuple[CameraFrames, ...]
    keyframes: tuple[Keyframe, ...]
    mcq: MCQ | None = None
    vqa_index: int | None = None
    meta: dict = field(default_factory=dict)

    @property
    def num_t(self) -> int:
        return len(self.ego.t_s)

    def camera(self, name: str | None = None) -> CameraFrames:
        if not self.cameras:
            raise KeyError(f"clip {self.clip_id!r} has no camera")
        if name is None:
            return self.cameras[0]
        for c in self.cameras:
            if c.name == name:
                return c
        raise KeyError(f"clip {self.clip_id!r} has no camera {name!r}")

    def validate(self) -> "Clip":
        """Check shapes, finiteness, ordering and label ranges; raise ClipError naming the field."""
        from admemo.schema.validate import validate_clip

        validate_clip(self)
        return self
