"""Schema checks for :class:`~admemo.schema.clip.Clip`. Every failure names clip and field."""

from __future__ import annotations

import numpy as np

from admemo.schema.clip import DT_S, FUTURE_STEPS, Clip, ClipError


def _shape(cid: str, name: str, arr: np.ndarray, shape: tuple) -> None:
    arr = np.asarray(arr)
    ok = arr.ndim == len(shape) and all(s is None or a == s for a, s in zip(arr.shape, shape))
    if not ok:
        want = "(" + ", ".join("*" if s is None else str(s) for s in shape) + ")"
        raise ClipError(cid, name, f"has shape {arr.shape}, expected {want}")


def _finite(cid: str, name: str, arr: np.ndarray, valid: np.ndarray | None = None) -> None:
    """NaN/inf check; with ``valid`` (leading axes of ``arr``) only valid samples must be finite."""
    arr = np.asarray(arr, dtype=float)
    bad = ~np.isfinite(arr)
    if valid is not None:
        lead = valid.ndim
        bad = bad.reshape(bad.shape[:lead] + (int(np.prod(bad.shape[lead:])),)).any(-1) if bad.ndim > lead else bad
        bad = bad & valid.astype(bool)
    if bad.any():
        idx = tuple(int(i) for i in np.argwhere(bad)[0])
        raise ClipError(cid, f"{name}{list(idx)}", "is NaN or infinite")


def validate_clip(clip: Clip) -> None:
    cid = clip.clip_id
    if not cid or not isinstance(cid, str):
        raise ClipError(str(cid), "clip_id", "must be a non-empty string")
    e = clip.ego
    t = np.asarray(e.t_s)
    _shape(cid, "ego.t_s", t, (None,))
    n = len(t)
    if n < 2:
        raise ClipError(cid, "ego.t_s", f"has {n} samples, need at least 2")
    _shape(cid, "ego.xyz_m", e.xyz_m, (n, 3))
    _shape(cid, "ego.yaw_rad", e.yaw_rad, (n,))
    _shape(cid, "ego.speed_mps", e.speed_mps, (n,))
    _shape(cid, "ego.valid", e.valid, (n,))
    _finite(cid, "ego.t_s", t)
    dt = np.diff(t)
    if (dt <= 0).any():
        raise ClipError(cid, f"ego.t_s[{int(np.argmax(dt <= 0)) + 1}]", "is not strictly increasing")
    if np.abs(dt - DT_S).max() > 5e-3:
        raise ClipError(cid, "ego.t_s", f"is not 10 Hz (step {dt.min():.4f}..{dt.max():.4f} s)")
    v = np.asarray(e.valid, bool)
    _finite(cid, "ego.xyz_m", e.xyz_m, v)
    _finite(cid, "ego.yaw_rad", e.yaw_rad, v)
    _finite(cid, "ego.speed_mps", e.speed_mps, v)
    if (np.asarray(e.speed_mps)[v] < 0).any():
        raise ClipError(cid, "ego.speed_mps", "has negative values")

    a = clip.agents
    na = len(a.ids)
    if len(a.classes) != na:
        raise ClipError(cid, "agents.classes", f"has {len(a.classes)} entries for {na} ids")
    if len(set(a.ids)) != na:
        raise ClipError(cid, "agents.ids", "are not unique")
    _shape(cid, "agents.size_lwh_m", a.size_lwh_m, (na, 3))
    _shape(cid, "agents.xyz_m", a.xyz_m, (na, n, 3))
    _shape(cid, "agents.yaw_rad", a.yaw_rad, (na, n))
    _shape(cid, "agents.valid", a.valid, (na, n))
    av = np.asarray(a.valid, bool)
    _finite(cid, "agents.size_lwh_m", a.size_lwh_m)
    if na and (np.asarray(a.size_lwh_m) <= 0).any():
        raise ClipError(cid, "agents.size_lwh_m", "has non-positive sizes")
    _finite(cid, "agents.xyz_m", a.xyz_m, av)
    _finite(cid, "agents.yaw_rad", a.yaw_rad, av)

    names = set()
    for c in clip.cameras:
        f = f"cameras[{c.name!r}]"
        if c.name in names:
            raise ClipError(cid, f, "is a duplicate camera name")
        names.add(c.name)
        ct = np.asarray(c.t_s)
        _shape(cid, f + ".t_s", ct, (None,))
        if len(c.images) != len(ct):
            raise ClipError(cid, f + ".images", f"has {len(c.images)} images for {len(ct)} timestamps")
        _finite(cid, f + ".t_s", ct)
        if (np.diff(ct) <= 0).any():
            raise ClipError(cid, f + ".t_s", "is not strictly increasing")
        for i, img in enumerate(c.images):
            if not isinstance(img, (bytes, bytearray)) or not (img[:8] == b"\x89PNG\r\n\x1a\n" or img[:2] == b"\xff\xd8"):
                raise ClipError(cid, f"{f}.images[{i}]", "is not PNG or JPEG bytes")
        k = c.intrinsics
        if k.width <= 0 or k.height <= 0 or k.fx <= 0 or k.fy <= 0:
            raise ClipError(cid, f + ".intrinsics", "has non-positive size or focal length")

    last = -1
    for i, kf in enumerate(clip.keyframes):
        f = f"keyframes[{i}]"
        if not 0 <= kf.index < n:
            raise ClipError(cid, f + ".index", f"= {kf.index} is outside the timeline [0, {n})")
        if kf.index <= last:
            raise ClipError(cid, f + ".index", "is not after the previous keyframe")
        last = kf.index
        if kf.index + FUTURE_STEPS >= n:
            raise ClipError(cid, f + ".index", f"= {kf.index}: its 6.4 s future runs past the clip end (T={n})")
        if not v[kf.index : kf.index + FUTURE_STEPS + 1].all():
            raise ClipError(cid, f + ".index", "has invalid ego poses in its 6.4 s future")
        _shape(cid, f + ".future_xy_m", kf.future_xy_m, (FUTURE_STEPS, 2))
        _finite(cid, f + ".future_xy_m", kf.future_xy_m)
        if not isinstance(kf.memory, str) or not isinstance(kf.cot, str):
            raise ClipError(cid, f + ".memory/cot", "must be strings")
        if "\n" in kf.memory:
            raise ClipError(cid, f + ".memory", "must be one line (no newline)")
    if clip.vqa_index is not None and not 0 <= clip.vqa_index < n:
        raise ClipError(cid, "vqa_index", f"= {clip.vqa_index} is outside the timeline")

    q = clip.mcq
    if q is not None:
        if len(q.options) < 2:
            raise ClipError(cid, "mcq.options", "needs at least 2 options")
        if not q.correct:
            raise ClipError(cid, "mcq.correct", "is empty")
        for c in q.correct:
            if not 0 <= c < len(q.options):
                raise ClipError(cid, "mcq.correct", f"index {c} is outside the {len(q.options)} options")
