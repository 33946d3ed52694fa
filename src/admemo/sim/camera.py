"""The camera rig of the embedded world: pinhole cameras on the ego, projection and visibility.

Names follow PhysicalAI-AV (the paper's base model sees its cameras). The dataset's cameras are
f-theta lenses with a 120 deg field of view; here each is a **pinhole approximation** with the same
horizontal field of view (a pinhole cannot show 180 deg, and at 120 deg it stretches the image
edges), which is enough to see the crossing traffic memory talks about:

==========================  =======  =========  ======================
name                        yaw      h. FOV     mount (x fwd, y left, z)
==========================  =======  =========  ======================
camera_front_wide_120fov    0 deg    120 deg    (1.7, 0.0, 1.5) m
camera_cross_left_120fov    +70 deg  120 deg    (1.7, 0.9, 1.3) m
camera_cross_right_120fov   -70 deg  120 deg    (1.7, -0.9, 1.3) m
==========================  =======  =========  ======================

Together they cover -130 ... +130 deg around the ego's heading. Default frame size 160 x 80 for
every camera (one size per prompt): a car at the stop line straight ahead covers ~22 px, one at the
left / right stop line 170-230 px (tests/sim/test_camera.py measures it). The yaw of the cross cameras is a
choice (the dataset's exact extrinsics vary per vehicle); docs/allway.md records it.

Camera frame: (forward, right, down); pitch > 0 looks down; yaw > 0 turns the optical axis left.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from admemo.geometry import box_corners_3d
from admemo.schema.clip import CameraIntrinsics

FRONT, CROSS_LEFT, CROSS_RIGHT = "camera_front_wide_120fov", "camera_cross_left_120fov", "camera_cross_right_120fov"
NEAR_M = 0.1


@dataclass(frozen=True)
class CameraSpec:
    """One rig camera: image size (px), horizontal FOV (deg), yaw / pitch (deg), mount on the rig (m).

    ``frames_per_keyframe``: how many of the 10 Hz frames t0-0.3 ... t0 are rendered at each keyframe
    and the VQA frame (4 = every frame; 1 = only t0). A prompt may take at most that many frames
    from this camera (AgentSpec.frames_per_camera); the builder records it in
    ``clip.meta["frames_per_camera"]``.
    """

    name: str
    width: int = 128
    height: int = 64
    hfov_deg: float = 120.0
    yaw_deg: float = 0.0
    mount_xyz_m: tuple[float, float, float] = (1.7, 0.0, 1.5)
    pitch_deg: float = 4.0
    frames_per_keyframe: int = 4

    @property
    def yaw_rad(self) -> float:
        return float(np.radians(self.yaw_deg))

    def intrinsics(self) -> CameraIntrinsics:
        """Pinhole intrinsics and mount (yaw included) as stored in the clip."""
        fx = self.width / 2 / np.tan(np.radians(self.hfov_deg) / 2)
        return CameraIntrinsics(self.width, self.height, float(fx), float(fx), self.width / 2, self.height / 2,
                                tuple(float(v) for v in self.mount_xyz_m), float(np.radians(self.pitch_deg)),
                                yaw_rad=self.yaw_rad)


RIG = {FRONT: (0.0, (1.7, 0.0, 1.5)), CROSS_LEFT: (70.0, (1.7, 0.9, 1.3)), CROSS_RIGHT: (-70.0, (1.7, -0.9, 1.3))}
"""Known cameras: name -> (yaw deg, mount xyz m); all 120 deg horizontal FOV, pitched 4 deg down."""


def check_rig(cfg) -> None:
    """A world config's ``cameras`` (one or more distinct rig cameras) and ``side_frames`` (an integer in 1..4),
    refused through :func:`admemo.checks.fail` (both worlds' configs call it)."""
    from admemo import checks
    from admemo.schema.clip import FRAMES_PER_KEYFRAME
    if not cfg.cameras or len(set(cfg.cameras)) != len(cfg.cameras) or any(c not in RIG for c in cfg.cameras):
        checks.fail(cfg, "cameras", f"distinct rig camera names ({', '.join(RIG)})", tuple(cfg.cameras))
    if isinstance(cfg.side_frames, bool) or not isinstance(cfg.side_frames, int) or \
            not 1 <= cfg.side_frames <= FRAMES_PER_KEYFRAME:
        checks.fail(cfg, "side_frames", f"an integer in 1..{FRAMES_PER_KEYFRAME}", cfg.side_frames)


def default_rig(width: int = 160, height: int = 80, cameras: tuple[str, ...] = (FRONT, CROSS_LEFT, CROSS_RIGHT),
                side_frames: int = 1) -> tuple[CameraSpec, ...]:
    """Rig cameras in the order of ``cameras`` (front first by default, so ``clip.cameras[0]`` is the
    front camera). The front camera gets every frame, the others ``side_frames`` per keyframe."""
    unknown = [c for c in cameras if c not in RIG]
    if unknown or not cameras:
        raise ValueError(f"unknown camera(s) {unknown} (known: {sorted(RIG)})" if unknown else "no cameras")
    if not 1 <= side_frames <= 4:
        raise ValueError(f"side_frames must be 1..4, got {side_frames}")
    return tuple(CameraSpec(c, width, height, 120.0, RIG[c][0], RIG[c][1], 4.0, 4 if c == FRONT else side_frames)
                 for c in cameras)


def camera_pose(intr: CameraIntrinsics, yaw_rad: float, ego_xy, ego_yaw: float):
    """World position (3,) of the camera and cos / sin of its heading (ego yaw + camera yaw)."""
    ce, se = np.cos(ego_yaw), np.sin(ego_yaw)
    mx, my, mz = intr.mount_xyz_m
    pos = np.array([ego_xy[0] + ce * mx - se * my, ego_xy[1] + se * mx + ce * my, mz])
    h = ego_yaw + yaw_rad
    return pos, np.cos(h), np.sin(h)


def to_cam(pts: np.ndarray, cam: np.ndarray, c: float, s: float, pitch_rad: float) -> np.ndarray:
    """World points (P, 3) -> camera (forward, right, down) coordinates (P, 3), m."""
    d = pts - cam
    fwd, left = c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1]
    up = d[:, 2]
    cp, sp = np.cos(pitch_rad), np.sin(pitch_rad)
    return np.stack([fwd * cp - up * sp, -left, -(fwd * sp + up * cp)], 1)


def project(intr: CameraIntrinsics, cam_pts: np.ndarray) -> np.ndarray:
    """Camera points (P, 3) with forward > 0 -> pixel coordinates (P, 2) (u right, v down)."""
    f = cam_pts[:, 0]
    return np.stack([intr.cx + intr.fx * cam_pts[:, 1] / f, intr.cy + intr.fy * cam_pts[:, 2] / f], 1)


_EDGES = ((0, 1), (1, 2), (2, 3), (3, 0), (4, 5), (5, 6), (6, 7), (7, 4), (0, 4), (1, 5), (2, 6), (3, 7))


def _hull(p: np.ndarray) -> np.ndarray:
    """Convex hull (counter-clockwise) of 2D points (P, 2), monotone chain."""
    pts = sorted(set(map(tuple, np.round(p, 6))))
    if len(pts) < 3:
        return np.array(pts)

    def half(seq):
        h = []
        for q in seq:
            while len(h) >= 2 and (h[-1][0] - h[-2][0]) * (q[1] - h[-2][1]) - (h[-1][1] - h[-2][1]) * (q[0] - h[-2][0]) <= 0:
                h.pop()
            h.append(q)
        return h[:-1]

    return np.array(half(pts) + half(pts[::-1]))


def _clip_rect(poly: np.ndarray, w: float, h: float) -> np.ndarray:
    """Sutherland-Hodgman clip of a convex polygon (N, 2) to [0, w] x [0, h]."""
    for axis, bound, keep_less in ((0, 0.0, False), (0, w, True), (1, 0.0, False), (1, h, True)):
        if len(poly) == 0:
            return poly
        out = []
        for i in range(len(poly)):
            a, b = poly[i], poly[(i + 1) % len(poly)]
            ina = a[axis] <= bound if keep_less else a[axis] >= bound
            inb = b[axis] <= bound if keep_less else b[axis] >= bound
            if ina:
                out.append(a)
            if ina != inb:
                t = (bound - a[axis]) / (b[axis] - a[axis])
                out.append(a + t * (b - a))
        poly = np.array(out)
    return poly


def _area(poly: np.ndarray) -> float:
    if len(poly) < 3:
        return 0.0
    x, y = poly[:, 0], poly[:, 1]
    return float(abs(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))) / 2)


def box_pixel_area(intr: CameraIntrinsics, yaw_rad: float, ego_pose, corners: np.ndarray) -> float:
    """Pixels (px^2) that a box with world corners (8, 3) covers in the image (no occlusion).

    ``ego_pose``: (ego xy (2,), ego yaw rad). The box is cut at the near plane (0.1 m), projected,
    and its silhouette (convex hull) is clipped to the image.
    """
    cam, c, s = camera_pose(intr, yaw_rad, ego_pose[0], ego_pose[1])
    cc = to_cam(np.asarray(corners, float), cam, c, s, intr.pitch_rad)
    f = cc[:, 0]
    if (f < NEAR_M).all():
        return 0.0
    pts = [cc[f >= NEAR_M]]
    for a, b in _EDGES:
        if (f[a] >= NEAR_M) != (f[b] >= NEAR_M):
            t = (NEAR_M - f[a]) / (f[b] - f[a])
            pts.append((cc[a] + t * (cc[b] - cc[a]))[None])
    uv = project(intr, np.concatenate(pts))
    w, h = intr.width, intr.height
    if uv[:, 0].max() < 0 or uv[:, 0].min() > w or uv[:, 1].max() < 0 or uv[:, 1].min() > h:
        return 0.0
    return _area(_clip_rect(_hull(uv), w, h))


def box_pixel_bound(intr: CameraIntrinsics, yaw_rad: float, ego_xy: np.ndarray, ego_yaw: np.ndarray,
                    corners: np.ndarray) -> np.ndarray:
    """Upper bound (F,) of :func:`box_pixel_area` for F poses at once: the area of the projected corners'
    bounding rectangle clipped to the image (inf where a corner is behind the near plane: use the
    exact function there). ego_xy (F, 2) m, ego_yaw (F,) rad, corners (F, 8, 3) m."""
    ego_xy, ego_yaw = np.asarray(ego_xy, float), np.asarray(ego_yaw, float)
    ce, se = np.cos(ego_yaw), np.sin(ego_yaw)
    mx, my, mz = intr.mount_xyz_m
    cam = np.stack([ego_xy[:, 0] + ce * mx - se * my, ego_xy[:, 1] + se * mx + ce * my], 1)
    h = ego_yaw + yaw_rad
    c, s = np.cos(h)[:, None], np.sin(h)[:, None]
    d = corners[..., :2] - cam[:, None]
    fwd, left, up = c * d[..., 0] + s * d[..., 1], -s * d[..., 0] + c * d[..., 1], corners[..., 2] - mz
    cp, sp = np.cos(intr.pitch_rad), np.sin(intr.pitch_rad)
    f, down = fwd * cp - up * sp, -(fwd * sp + up * cp)
    ok = (f >= NEAR_M).all(1)
    fs = np.where(f >= NEAR_M, f, 1.0)
    u, v = intr.cx + intr.fx * -left / fs, intr.cy + intr.fy * down / fs
    du = np.clip(u.max(1), 0, intr.width) - np.clip(u.min(1), 0, intr.width)
    dv = np.clip(v.max(1), 0, intr.height) - np.clip(v.min(1), 0, intr.height)
    behind = (f < NEAR_M).all(1)
    return np.where(ok, du * dv, np.where(behind, 0.0, np.inf))


def visible_px(cam: CameraSpec, ego_pose, box) -> float:
    """Pixel area of ``box`` = (centre xyz (3,), yaw rad, size lwh (3,)) in rig camera ``cam``."""
    xyz, yaw, lwh = box
    corners = box_corners_3d(np.asarray(xyz, float)[:2], float(yaw), lwh, float(xyz[2]) - float(lwh[2]) / 2)
    return box_pixel_area(_intrinsics(cam), cam.yaw_rad, ego_pose, corners)


@lru_cache(maxsize=64)
def _intrinsics(cam: CameraSpec) -> CameraIntrinsics:
    return cam.intrinsics()
