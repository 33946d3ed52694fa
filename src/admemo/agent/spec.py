"""The agent's input/output format, :class:`AgentSpec`, with a plain-JSON round trip.

A spec fixes everything a prompt and a response look like: the action space (trajectory token
bins and control stride), the history tokenizer (bins, stride), the memory mode and horizon T,
which curated text the ``reference`` mode feeds, and which cameras and how many frames per
camera the prompt shows. It is saved next to a model (``to_dict``) so a saved model carries its
format.

``to_dict`` writes only plain JSON types (str, int, list, None); ``from_dict`` rebuilds the spec
with :meth:`AgentSpec.for_bins` and refuses unknown keys. A spec whose action space or history
tokenizer is not the one :meth:`AgentSpec.for_bins` builds cannot be saved this way (``to_dict``
raises instead of losing the difference).
"""

from __future__ import annotations

from dataclasses import dataclass

from admemo.agent.grammar import PAPER_ORDER, RESPONSE_ORDERS
from admemo.agent.memory import MemoryMode
from admemo.defaults import WINDOW
from admemo.errors import AdmemoError
from admemo.schema.clip import FRAMES_PER_KEYFRAME
from admemo.trajectory.action_space import HistoryTokenizer, UnicycleActionSpace

REFERENCE_KINDS = ("memory", "cot")
"""What memory mode "reference" feeds: the curated memory entries or the curated CoT."""

SPEC_VERSION = 1
_KEYS = ("version", "memory_mode", "window", "reference_kind", "n_bins", "traj_stride", "hist_stride", "cameras",
         "frames_per_camera", "response_order")


@dataclass(frozen=True)
class AgentSpec:
    """Everything that fixes the agent's input/output format (shared by SFT, RL, eval, deployment)."""

    action_space: UnicycleActionSpace
    history: HistoryTokenizer
    memory_mode: MemoryMode = MemoryMode.ours
    """What the memory block holds (:class:`~admemo.agent.memory.MemoryMode`; its string is accepted)."""
    window: int = WINDOW
    """Memory horizon T (entries)."""
    reference_kind: str = "memory"
    """In memory mode "reference": feed the curated memory ("memory") or the curated CoT ("cot")."""
    cameras: tuple[str, ...] | None = None
    """Camera names whose frames the prompt shows, in this order (camera-major); None = the clip's first camera."""
    frames_per_camera: int | tuple[int, ...] = FRAMES_PER_KEYFRAME
    """Frames per camera in a driving / VQA prompt: the latest at or before t0-(n-1)*0.1 s ... t0. One int for
    every camera, or one count per entry of ``cameras`` (e.g. (4, 1, 1): 4 front frames, the t0 frame of the others)."""
    response_order: str = PAPER_ORDER
    """Order of the driving response's blocks, one of :data:`admemo.agent.grammar.RESPONSE_ORDERS`: the paper's
    (CoT, memory entry, trajectory) or ``cot-traj-mem`` (the entry after the trajectory; not in the paper)."""

    def __post_init__(self):
        try:
            object.__setattr__(self, "memory_mode", MemoryMode(self.memory_mode))
        except ValueError:
            raise ValueError(f"AgentSpec.memory_mode {self.memory_mode!r} not in {[m.value for m in MemoryMode]}") from None
        if self.reference_kind not in REFERENCE_KINDS:
            raise ValueError(f"AgentSpec.reference_kind {self.reference_kind!r} not in {REFERENCE_KINDS}")
        if self.response_order not in RESPONSE_ORDERS:
            raise ValueError(f"AgentSpec.response_order {self.response_order!r} not in {RESPONSE_ORDERS}")
        if not isinstance(self.window, int) or isinstance(self.window, bool) or self.window < 0:
            raise ValueError(f"AgentSpec.window must be an int >= 0 (memory entries), got {self.window!r}")
        if self.cameras is not None:
            cams = tuple(self.cameras) if isinstance(self.cameras, (list, tuple)) else ()
            if not cams or not all(isinstance(c, str) and c for c in cams) or len(set(cams)) != len(cams):
                raise ValueError(f"AgentSpec.cameras must be None or distinct non-empty names, got {self.cameras!r}")
            object.__setattr__(self, "cameras", cams)
        fpc = self.frames_per_camera
        counts = tuple(fpc) if isinstance(fpc, (list, tuple)) else (fpc,)
        if not counts or not all(isinstance(n, int) and not isinstance(n, bool) and n >= 1 for n in counts):
            raise ValueError(f"AgentSpec.frames_per_camera must be an int >= 1 or a tuple of them, got {fpc!r}")
        if isinstance(fpc, (list, tuple)):
            if self.cameras is None or len(counts) != len(self.cameras):
                raise ValueError(f"AgentSpec.frames_per_camera {fpc!r}: one count per camera needs cameras of the same "
                                 f"length, got cameras={self.cameras!r}")
            object.__setattr__(self, "frames_per_camera", counts)

    def camera_counts(self, n_cameras: int = 1) -> tuple[int, ...]:
        """Frames per camera, one count per camera (``n_cameras`` is used when ``cameras`` is None)."""
        fpc = self.frames_per_camera
        if isinstance(fpc, tuple):
            return fpc
        return (fpc,) * (len(self.cameras) if self.cameras is not None else n_cameras)

    @staticmethod
    def for_bins(n_bins: int, traj_stride: int = 1, hist_stride: int = 1,
                 memory_mode: MemoryMode | str = MemoryMode.ours, window: int = WINDOW, reference_kind: str = "memory",
                 cameras: tuple[str, ...] | None = None,
                 frames_per_camera: int | tuple[int, ...] = FRAMES_PER_KEYFRAME,
                 response_order: str = PAPER_ORDER) -> "AgentSpec":
        """The spec of a model with ``n_bins`` token bins and the given control / history strides (samples)."""
        return AgentSpec(UnicycleActionSpace(stride=traj_stride, n_bins=n_bins),
                         HistoryTokenizer(stride=hist_stride, n_bins=n_bins, dx_range=(-0.5 * hist_stride, 3.5 * hist_stride),
                                          dy_range=(-0.5 * hist_stride, 0.5 * hist_stride)), memory_mode, window,
                         reference_kind, cameras, frames_per_camera, response_order)

    def replace(self, **changes) -> "AgentSpec":
        """A copy with some of the ``to_dict`` fields changed (e.g. ``memory_mode``, ``window``)."""
        return AgentSpec.from_dict({**self.to_dict(), **changes})

    def to_dict(self) -> dict:
        """Plain-JSON description (str / int / list / None values); inverse of :meth:`from_dict`."""
        d = {"version": SPEC_VERSION, "memory_mode": self.memory_mode.value, "window": int(self.window),
             "reference_kind": self.reference_kind, "n_bins": int(self.action_space.n_bins),
             "traj_stride": int(self.action_space.stride), "hist_stride": int(self.history.stride),
             "cameras": None if self.cameras is None else list(self.cameras),
             "frames_per_camera": (list(self.frames_per_camera) if isinstance(self.frames_per_camera, tuple)
                                   else int(self.frames_per_camera)),
             "response_order": self.response_order}
        rebuilt = AgentSpec.from_dict(d)
        if rebuilt.action_space != self.action_space or rebuilt.history != self.history:
            raise ValueError("AgentSpec.to_dict: this spec's action space / history tokenizer differ from what "
                             "AgentSpec.for_bins builds, so n_bins / strides alone cannot describe it")
        return d

    @staticmethod
    def from_dict(d: dict) -> "AgentSpec":
        """Rebuild a spec from :meth:`to_dict` output; ValueError naming the key on anything else."""
        if not isinstance(d, dict):
            raise ValueError(f"AgentSpec.from_dict expects a dict, got {type(d).__name__}")
        unknown = sorted(set(d) - set(_KEYS))
        if unknown:
            raise ValueError(f"AgentSpec.from_dict: unknown keys {unknown} (known: {list(_KEYS)})")
        if d.get("version", SPEC_VERSION) != SPEC_VERSION:
            raise ValueError(f"AgentSpec.from_dict: version {d['version']!r} not supported (this is {SPEC_VERSION})")
        for key in ("n_bins", "traj_stride", "hist_stride"):
            if key not in d:
                raise ValueError(f"AgentSpec.from_dict: missing key {key!r}")
            if not isinstance(d[key], int) or isinstance(d[key], bool) or d[key] < 1:
                raise ValueError(f"AgentSpec.from_dict: {key} must be an int >= 1, got {d[key]!r}")
        cams = d.get("cameras")
        if cams is not None and not isinstance(cams, (list, tuple)):
            raise ValueError(f"AgentSpec.from_dict: cameras must be a list of names or null, got {cams!r}")
        fpc = d.get("frames_per_camera", FRAMES_PER_KEYFRAME)
        return AgentSpec.for_bins(d["n_bins"], d["traj_stride"], d["hist_stride"], d.get("memory_mode", MemoryMode.ours),
                                  d.get("window", WINDOW), d.get("reference_kind", "memory"),
                                  None if cams is None else tuple(cams), tuple(fpc) if isinstance(fpc, list) else fpc,
                                  d.get("response_order", PAPER_ORDER))


def spec_for(model, memory_mode: MemoryMode | str, window: int, reference_kind: str = "memory") -> AgentSpec:
    """The agent format of ``model`` (its config's trajectory bins and strides) with this memory mode and window."""
    c = model.config
    return AgentSpec.for_bins(c.n_bins, c.traj_stride, c.hist_stride, memory_mode, window, reference_kind)


def resolve_eval_spec(policy, cfg) -> AgentSpec:
    """The :class:`AgentSpec` to evaluate with: the model's saved spec with the flags given on top (``cfg``: an
    evaluation config with ``model``, ``memory_mode``, ``horizon`` and ``reference_kind``, as ``admemo eval`` and
    ``admemo eval-closed-loop`` have).

    Without a saved spec (a model saved before admemo_model.json, or a base model) the memory mode and
    horizon must be given; the format (bins, strides) then comes from the model's config as before."""
    saved = getattr(policy, "agent_spec", None)
    if saved is None:
        missing = [f"--{f.replace('_', '-')}" for f in ("memory_mode", "horizon") if getattr(cfg, f) is None]
        if missing:
            raise AdmemoError(f"{cfg.model}: the model records no agent format (no agent_spec in admemo_model.json); "
                              f"pass {' and '.join(missing)}")
        return spec_for(policy, cfg.memory_mode, cfg.horizon, cfg.reference_kind or "memory")
    mode = MemoryMode(cfg.memory_mode or saved.memory_mode)
    kind = cfg.reference_kind
    if kind is None:  # curated text of the kind the model was trained to see
        kind = saved.memory_mode.entry_kind if mode is MemoryMode.reference and saved.memory_mode is not MemoryMode.reference \
            else saved.reference_kind
    return saved.replace(memory_mode=mode, window=saved.window if cfg.horizon is None else cfg.horizon, reference_kind=kind)
