"""Frame sequences for memory writing: a clip file, a folder of images, or a video file.

Every source gives timestamped frames of one or more cameras; :func:`resample` picks, for each
time ``t_k = t_first + k / rate_hz`` up to the last frame, the latest frame stamped at or before
``t_k`` (never a later one), as the agent's prompts do. A source yields ``(t_s, frames)`` with
``frames`` (F, H, W, 3) uint8, one frame per camera (F = 1 for image folders and videos).

Timestamps (s):
- clip file: the cameras' own ``t_s``; sampling starts at the clip's first keyframe (so 2.5 Hz hits
  every keyframe, where the embedded world renders all its cameras; a clip without keyframes starts
  at its first frame); with several cameras the times come from the first and
  every camera gives its latest frame at or before each time (``FRAME_TOL_S`` older at most, else
  the clip's error); the selected cameras must have one frame size.
- image folder: files with a .png / .jpg / .jpeg / .bmp suffix, sorted by name, at ``fps`` (the
  i-th image at ``i / fps``).
- video: each decoded frame's presentation time (PyAV, ``frame.time``), shifted so the first is 0.
- WaymoQA mosaics, ``DIR:TOKEN``: the official flat layout ``DIR/{TOKEN}_{idx:03d}.jpg``
  (:mod:`admemo.portability.waymoqa_official`), ordered by the index, frame ``idx`` at ``idx / 10`` s
  (the Waymo frame index, 10 Hz), shifted so the first is 0.

Choices not in the paper: the rate default 2.5 Hz is the paper's WaymoQA run and the agent's
0.4 s keyframe spacing; the prompt labels memory entries 0.4 s apart whatever the rate.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from admemo.errors import AdmemoError, MissingFileError
from admemo.schema.clip import FRAME_SLACK_S

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp")
VIDEO_SUFFIXES = (".mp4", ".mov", ".mkv", ".avi", ".webm")
DEFAULT_RATE_HZ = 2.5
TIME_EPS_S = FRAME_SLACK_S  # a frame stamped within this of t counts as "at" t (float timestamps from fps / pts)


def sample_times(t_s: np.ndarray, rate_hz: float, t_start: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Source frame times (N,) increasing, s -> (times (M,), index (M,) of the latest frame at or before each).

    times: t_start + k / rate_hz for k = 0, 1, ... while <= t_last (+ TIME_EPS_S); t_start defaults to
    the first frame's time (and is never before it)."""
    t_s = np.asarray(t_s, float)
    if rate_hz <= 0 or not np.isfinite(rate_hz):
        raise AdmemoError(f"rate_hz must be a positive number, got {rate_hz}")
    if not len(t_s):
        return np.zeros(0), np.zeros(0, np.int64)
    if np.any(np.diff(t_s) <= 0):
        raise AdmemoError("frame timestamps must increase strictly")
    t0 = t_s[0] if t_start is None else max(float(t_start), float(t_s[0]))
    n = max(0, int(np.floor((t_s[-1] - t0) * rate_hz + 1e-6)) + 1)
    times = t0 + np.arange(n) / rate_hz
    idx = np.searchsorted(t_s, times + TIME_EPS_S, side="right") - 1
    return np.round(times, 6), idx


@dataclass
class FrameSource:
    """Timestamped frames of one input. ``t_s`` (N,) s; ``load(i)`` -> (F, H, W, 3) uint8; ``describe``
    names the input (recorded in the memory file's header, checked on resume)."""

    t_s: np.ndarray
    load: object
    describe: dict
    t_start: float | None = None  # first sampled time (clips: the first keyframe), None = the first frame

    def resample(self, rate_hz: float = DEFAULT_RATE_HZ) -> Iterator[tuple[float, np.ndarray]]:
        times, idx = sample_times(self.t_s, rate_hz, self.t_start)
        for t, i in zip(times, idx):
            yield float(t), self.load(int(i))

    def n_samples(self, rate_hz: float = DEFAULT_RATE_HZ) -> int:
        return len(sample_times(self.t_s, rate_hz, self.t_start)[0])


def clip_source(path: str | Path, clip_id: str | None = None, cameras: list[str] | None = None) -> FrameSource:
    """Frames of one clip of a clip file (``clip_id`` None: the file's first clip, named in ``describe``).

    cameras: None = the clip's first camera; times are the first camera's frame times."""
    from admemo.schema.clip import FRAME_TOL_S
    from admemo.schema.io import read_clip, read_clips
    from admemo.schema.images import decode_frame
    path = Path(path)
    if not path.exists():
        raise MissingFileError(f"{path}: no such clip file")
    clip = read_clip(path, clip_id) if clip_id else next(iter(read_clips(path)), None)
    if clip is None:
        raise AdmemoError(f"{path}: holds no clips")
    names = list(cameras) if cameras else [clip.cameras[0].name]
    have = [c.name for c in clip.cameras]
    missing = [n for n in names if n not in have]
    if missing:
        raise AdmemoError(f"{path}: clip {clip.clip_id!r} has no camera {missing} (it has {have})")
    cams = [clip.camera(n) for n in names]
    t0 = np.asarray(cams[0].t_s, float)

    def load(i: int) -> np.ndarray:  # other cameras: their latest frame at or before the first camera's t (lazy)
        ix = [i] + [int(c.indices_at_or_before(t0[i], FRAME_TOL_S, clip.clip_id)[0])  # its slack covers rounding
                    for c in cams[1:]]
        imgs = [decode_frame(clip.clip_id, c, j) for c, j in zip(cams, ix)]
        if len({im.shape for im in imgs}) > 1:
            raise AdmemoError(f"{path}: clip {clip.clip_id!r}: cameras {names} have different frame sizes")
        return np.stack(imgs)
    start = float(clip.ego.t_s[clip.keyframes[0].index]) if clip.keyframes else None
    return FrameSource(t0, load, {"kind": "clip", "path": str(path), "clip_id": clip.clip_id, "cameras": names}, start)


def image_dir_source(path: str | Path, fps: float = 10.0) -> FrameSource:
    """Images of a folder, sorted by file name, the i-th at i / fps seconds."""
    path = Path(path)
    files = sorted(p for p in path.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
    if not files:
        raise AdmemoError(f"{path}: no images ({', '.join(IMAGE_SUFFIXES)}) in this folder")
    if fps <= 0:
        raise AdmemoError(f"fps must be positive, got {fps}")
    return FrameSource(np.arange(len(files)) / fps, lambda i: _read_image(files[i]),
                       {"kind": "images", "path": str(path), "fps": fps, "n_images": len(files)})


def video_source(path: str | Path) -> FrameSource:
    """Frames of a video file decoded with PyAV (all frames are decoded once, kept as RGB arrays).

    Memory: N x H x W x 3 bytes; fine for clips of seconds to minutes at driving-camera sizes."""
    try:
        import av
    except ImportError as e:
        raise AdmemoError("reading a video needs PyAV: pip install av") from e
    path = Path(path)
    frames, times = [], []
    try:
        with av.open(str(path)) as box:
            stream = box.streams.video[0]
            for fr in box.decode(stream):
                t = fr.time if fr.time is not None else len(times) / float(stream.average_rate or 1)
                frames.append(fr.to_ndarray(format="rgb24"))
                times.append(float(t))
    except (av.error.FFmpegError, IndexError) as e:
        raise AdmemoError(f"{path}: not a readable video ({e})") from e
    if not frames:
        raise AdmemoError(f"{path}: the video has no frames")
    t = np.asarray(times) - times[0]
    order = np.argsort(t, kind="stable")  # decode order is presentation order for our encoders; be safe
    t, frames = t[order], [frames[i] for i in order]
    return FrameSource(t, lambda i: frames[i][None], {"kind": "video", "path": str(path), "n_frames": len(frames)})


def mosaic_source(root: str | Path, token: str) -> FrameSource:
    """WaymoQA's flat mosaics of one token (``root/{token}_{idx:03d}.jpg``), frame idx at idx / 10 s."""
    from admemo.portability.waymoqa_official import FRAME_HZ, mosaic_frames
    pairs = mosaic_frames(root, token)
    if not pairs:
        raise MissingFileError(f"{root}: no WaymoQA mosaics {token}_<index>.jpg for token {token!r}")
    idx = np.array([i for i, _ in pairs], float)
    if np.any(np.diff(idx) <= 0):
        raise AdmemoError(f"{root}: token {token!r} has two mosaics with one index ({sorted(set(idx.tolist()))[:5]}...)")
    files = [p for _, p in pairs]
    return FrameSource((idx - idx[0]) / FRAME_HZ, lambda i: _read_image(files[i]),
                       {"kind": "waymoqa_mosaics", "path": str(root), "token": token, "n_images": len(files)})


def _read_image(path: Path) -> np.ndarray:
    """(1, H, W, 3) uint8; the size is read from the PNG / JPEG header first, so a decompression bomb (an image
    beyond admemo.limits' maximum) is refused without being decoded."""
    from PIL import Image, UnidentifiedImageError

    from admemo.limits import image_size_problem
    from admemo.schema.validate import image_size
    try:
        with open(path, "rb") as f:
            size = image_size(f.read(1 << 16))
        why = image_size_problem(*size, min_side=1) if size is not None else None
        if why is not None:
            raise AdmemoError(f"{path}: {why}")
        with Image.open(path) as im:
            return np.array(im.convert("RGB"))[None]
    except (OSError, UnidentifiedImageError, ValueError, SyntaxError, EOFError, Image.DecompressionBombError) as e:
        raise AdmemoError(f"{path}: not a readable image ({type(e).__name__}: {e})") from e


def open_source(spec: str, fps: float = 10.0, cameras: list[str] | None = None) -> FrameSource:
    """``CLIP_FILE[:CLIP_ID]`` (a .parquet file), an image folder, a video file, or ``DIR:TOKEN`` (WaymoQA's flat
    mosaics ``DIR/{TOKEN}_{idx:03d}.jpg``) -> its frames."""
    p = Path(spec)
    if p.is_dir():
        return image_dir_source(p, fps)
    if p.suffix.lower() in VIDEO_SUFFIXES:
        if not p.exists():
            raise MissingFileError(f"{p}: no such video file")
        return video_source(p)
    file, _, cid = spec.partition(":") if not p.exists() else (spec, "", "")
    if cid and Path(file).is_dir():
        return mosaic_source(file, cid)
    if Path(file).suffix.lower() != ".parquet":
        raise AdmemoError(f"{spec}: not a clip file (.parquet[:CLIP_ID]), an image folder or a video "
                          f"({', '.join(VIDEO_SUFFIXES)})")
    return clip_source(file, cid or None, cameras)
