"""Camera renderer of the all-way-stop world: pinhole rig cameras on the ego (sim.camera), numpy + PIL.

The ground (asphalt, grass, centre lines, lane edges, stop lines) is ray-cast per pixel onto the
z = 0 plane (the rays are precomputed per camera, so a frame is a handful of vectorised ops);
vehicles (coloured 3D boxes, shaded per face) and stop signs (octagons on poles) are projected
polygons, clipped at the near plane and painted far to near, which gives correct occlusion
for these non-intersecting convex objects.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from PIL import Image, ImageDraw

from admemo.geometry.boxes import box_corners_3d
from admemo.schema.clip import CameraIntrinsics
from admemo.schema.images import encode_png
from admemo.sim.camera import camera_pose, project, to_cam
from admemo.sim.geometry import Intersection

TINY = (160, 80)
"""Frame size for the tiny model (width, height), every rig camera."""
VLM = (448, 256)
"""Frame size for a real VLM backbone."""

PALETTE = np.array([[200, 30, 30], [30, 90, 200], [240, 200, 20], [30, 160, 60], [240, 240, 240],
                    [150, 50, 170], [250, 130, 20], [40, 40, 40], [0, 190, 200], [170, 120, 70]], np.uint8)
SKY, GRASS, ASPHALT = np.array([150, 190, 235]), np.array([95, 135, 70]), np.array([70, 70, 75])
WHITE, YELLOW = np.array([235, 235, 235]), np.array([230, 190, 40])


def make_intrinsics(width: int = TINY[0], height: int = TINY[1], hfov_deg: float = 90.0,
                    mount_xyz_m=(1.0, 0.0, 1.5), pitch_deg: float = 4.0) -> CameraIntrinsics:
    fx = width / 2 / np.tan(np.radians(hfov_deg) / 2)
    return CameraIntrinsics(width, height, float(fx), float(fx), width / 2, height / 2,
                            tuple(float(v) for v in mount_xyz_m), float(np.radians(pitch_deg)))


@dataclass
class Box:
    """A cuboid: centre xyz (3,) m (world), yaw rad, size lwh (3,) m, colour (3,) uint8."""

    xyz: np.ndarray
    yaw: float
    lwh: np.ndarray
    color: np.ndarray


class CameraRenderer:
    """Renders frames (H, W, 3) uint8 for ego poses in a given intersection."""

    def __init__(self, intr: CameraIntrinsics, inter: Intersection, yaw_rad: float | None = None):
        """``yaw_rad``: the camera's yaw on the rig (+ = left); default ``intr.yaw_rad``."""
        self.k, self.inter = intr, inter
        self.yaw = float(intr.yaw_rad if yaw_rad is None else yaw_rad)
        u, v = np.meshgrid(np.arange(intr.width) + 0.5, np.arange(intr.height) + 0.5)
        x_r, y_d = (u - intr.cx) / intr.fx, (v - intr.cy) / intr.fy  # right, down per unit forward
        cp, sp = np.cos(intr.pitch_rad), np.sin(intr.pitch_rad)
        # camera (forward, left, up) = (1, -x_r, -y_d), then pitched down about the left axis
        f, l, up = np.ones_like(x_r), -x_r, -y_d
        self.rays = np.stack([f * cp + up * sp, l, -f * sp + up * cp], -1).reshape(-1, 3)  # rig frame
        # the camera height is fixed, so each ground pixel's ray length t is too: precompute t * ray
        dz = self.rays[:, 2]
        self.down = np.flatnonzero(dz < -1e-4)
        t = -intr.mount_xyz_m[2] / dz[self.down]
        self.tx, self.ty = (t * self.rays[self.down, 0]).astype(np.float32), (t * self.rays[self.down, 1]).astype(np.float32)
        self.fog = np.clip((t - 40.0) / 80.0, 0, 1).astype(np.float32)[:, None]
        sky = (SKY * (0.9 + 0.1 * np.clip(dz, 0, 1))[:, None]).astype(np.uint8)
        self.sky = sky
        self.lut = np.stack([GRASS, ASPHALT, YELLOW, WHITE]).astype(np.float32)  # ground classes

    # -- projection ---------------------------------------------------------------------------
    def _cam_pose(self, ego_xy, ego_yaw):
        return camera_pose(self.k, self.yaw, ego_xy, ego_yaw)

    def _to_cam(self, pts, cam, c, s):
        """World points (P, 3) -> camera (forward, right, down) coordinates (P, 3)."""
        return to_cam(pts, cam, c, s, self.k.pitch_rad)

    def _project(self, cam_pts):
        return project(self.k, cam_pts)

    @staticmethod
    def _clip_near(poly, near=0.1):
        out = []
        n = len(poly)
        for i in range(n):
            a, b = poly[i], poly[(i + 1) % n]
            ina, inb = a[0] >= near, b[0] >= near
            if ina:
                out.append(a)
            if ina != inb:
                t = (near - a[0]) / (b[0] - a[0])
                out.append(a + t * (b - a))
        return np.array(out)

    # -- ground -------------------------------------------------------------------------------
    def _ground(self, cam, c, s) -> np.ndarray:
        gx = cam[0] + c * self.tx - s * self.ty
        gy = cam[1] + s * self.tx + c * self.ty
        I = self.inter
        w, b, sl = I.lane_width_m, I.box_half_m, I.stop_line_dist_m
        ax, ay = np.abs(gx), np.abs(gy)
        cls = ((ax < w) | (ay < w)).astype(np.uint8)  # 0 grass, 1 asphalt
        cls[((ax < 0.12) & (ay > b)) | ((ay < 0.12) & (ax > b))] = 2  # centre lines
        edge = ((np.abs(ax - w + 0.2) < 0.1) & (ay > b)) | ((np.abs(ay - w + 0.2) < 0.1) & (ax > b))
        # stop lines: on the inbound half of each approach, 0.4 m deep, just before the box
        near_line = (ay > sl - 0.4) & (ay < sl) | (ax > sl - 0.4) & (ax < sl)
        stop = near_line & (((gx > 0) & (gx < w) & (gy < 0) & (ay > sl - 0.4) & (ay < sl))
                            | ((gx < 0) & (gx > -w) & (gy > 0) & (ay > sl - 0.4) & (ay < sl))
                            | ((gy > 0) & (gy < w) & (gx > 0) & (ax > sl - 0.4) & (ax < sl))
                            | ((gy < 0) & (gy > -w) & (gx < 0) & (ax > sl - 0.4) & (ax < sl)))
        cls[edge | stop] = 3
        img = self.sky.copy()
        img[self.down] = (self.lut[cls] * (1 - self.fog) + SKY.astype(np.float32) * 0.85 * self.fog).astype(np.uint8)
        return img.reshape(self.k.height, self.k.width, 3)

    # -- objects ------------------------------------------------------------------------------
    _FACES = ((4, 5, 6, 7), (0, 1, 5, 4), (1, 2, 6, 5), (2, 3, 7, 6), (3, 0, 4, 7))  # top, front, right, back, left
    _SHADE = (1.15, 0.95, 0.75, 0.95, 0.75)

    @staticmethod
    def _box_corners(b: Box) -> np.ndarray:
        """(8, 3) corners of a cuboid (xyz = its centre): bottom FL, FR, RR, RL, then the top ones."""
        return box_corners_3d(b.xyz[:2], b.yaw, b.lwh, b.xyz[2] - b.lwh[2] / 2)

    def _signs(self):
        if not hasattr(self, "_sign_cache"):
            I = self.inter
            r, zc = 0.38, 2.1
            ang = np.pi / 8 + np.arange(8) * np.pi / 4
            px, py = I.lane_width_m + 0.9, -I.stop_line_dist_m  # canonical: right of the south approach
            octagon = np.stack([px + r * np.cos(ang), np.full(8, py - 0.02), zc + r * np.sin(ang)], 1)
            pole = np.array([[px - 0.04, py, 0], [px + 0.04, py, 0], [px + 0.04, py, zc], [px - 0.04, py, zc]])
            out = []
            for a in range(4):
                c, s = np.cos(a * np.pi / 2), np.sin(a * np.pi / 2)
                rot = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
                out.append((pole @ rot.T, octagon @ rot.T))
            self._sign_cache = out
        return self._sign_cache

    def render(self, ego_xy, ego_yaw: float, boxes: list[Box]) -> np.ndarray:
        cam, c, s = self._cam_pose(np.asarray(ego_xy, float), float(ego_yaw))
        img = Image.fromarray(self._ground(cam, c, s))
        draw = ImageDraw.Draw(img)
        # gather every polygon's world vertices, transform and project them in one call
        verts, polys = [], []  # polys: (first vertex, count, colour, depth)
        n = 0
        for b in boxes:
            corners = self._box_corners(b)
            cy, sy = np.cos(b.yaw), np.sin(b.yaw)
            l, w, h = b.lwh
            bx, by, bz = b.xyz
            # outward normals and face centres: top, front, right, back, left
            normals = ((0.0, 0.0, 1.0), (cy, sy, 0.0), (sy, -cy, 0.0), (-cy, -sy, 0.0), (-sy, cy, 0.0))
            half = (h / 2, l / 2, w / 2, l / 2, w / 2)
            for face, shade, nrm, hd in zip(self._FACES, self._SHADE, normals, half):
                fx, fy, fz = bx + nrm[0] * hd, by + nrm[1] * hd, bz + nrm[2] * hd
                dx, dy, dz = cam[0] - fx, cam[1] - fy, cam[2] - fz
                if nrm[0] * dx + nrm[1] * dy + nrm[2] * dz <= 0:
                    continue  # back face
                verts.append(corners[list(face)])
                polys.append((n, 4, tuple(int(v) for v in np.clip(b.color * shade, 0, 255)), (dx * dx + dy * dy + dz * dz) ** 0.5))
                n += 4
        for pole, octagon in self._signs():
            d = float(np.linalg.norm(octagon[0] - cam))
            verts += [pole, octagon]
            polys.append((n, 4, (120, 120, 120), d + 0.01))
            polys.append((n + 4, 8, (200, 20, 25), d))
            n += 12
        cc = self._to_cam(np.concatenate(verts), cam, c, s)
        front = cc[:, 0] >= 0.1
        uv_all = self._project(np.where(front[:, None], cc, 1.0)).tolist()
        front = front.tolist()
        W, H = self.k.width, self.k.height
        for i0, cnt, col, _ in sorted(polys, key=lambda p: -p[3]):
            f = front[i0:i0 + cnt]
            if not any(f):
                continue
            if all(f):
                uv = uv_all[i0:i0 + cnt]
            else:
                cp = self._clip_near(cc[i0:i0 + cnt])
                if len(cp) < 3:
                    continue
                uv = np.clip(self._project(cp), -4 * W, 5 * W).tolist()
            us, vs = [p[0] for p in uv], [p[1] for p in uv]
            if max(us) < 0 or min(us) > W or max(vs) < 0 or min(vs) > H:
                continue
            draw.polygon([(min(max(u, -4 * W), 5 * W), min(max(v, -4 * H), 5 * H)) for u, v in uv], fill=col)
        return np.asarray(img)


def vehicle_color(track_id: str) -> np.ndarray:
    """A stable colour per track id (so a vehicle looks the same in every frame)."""
    h = sum((i + 1) * ord(ch) for i, ch in enumerate(track_id))
    return PALETTE[h % len(PALETTE)]


def render_frames(clip, inter: Intersection, intr: CameraIntrinsics, indices, yaw_rad: float | None = None) -> list[bytes]:
    """PNG frames of one rig camera (yaw ``yaw_rad`` on the rig) at timeline ``indices`` (from tracks only)."""
    r = CameraRenderer(intr, inter, yaw_rad)
    a = clip.agents
    colors = [vehicle_color(i) for i in a.ids]
    out = []
    for k in indices:
        boxes = [Box(a.xyz_m[j, k], float(a.yaw_rad[j, k]), a.size_lwh_m[j], colors[j])
                 for j in range(a.num) if a.valid[j, k]]
        out.append(encode_png(r.render(clip.ego.xyz_m[k, :2], float(clip.ego.yaw_rad[k]), boxes)))
    return out


def render_rig(clip, inter: Intersection, rig) -> tuple[tuple, dict[str, int]]:
    """Frames of every rig camera (:class:`~admemo.sim.camera.CameraSpec`) for a curated clip.

    Each camera gets its ``frames_per_keyframe`` latest 10 Hz frames at every keyframe and at the
    VQA frame (4: every frame from the first keyframe's t0-0.3 s on). Returns (CameraFrames per
    camera in rig order, {camera name: frames per keyframe}) for ``clip.meta["frames_per_camera"]``.
    """
    from admemo.schema.clip import CameraFrames

    times = [kf.index for kf in clip.keyframes] + [clip.vqa_index]
    cams, fpc = [], {}
    for spec in rig:
        n = spec.frames_per_keyframe
        idx = sorted({k - j for k in times for j in range(n) if k - j >= 0})
        intr = spec.intrinsics()
        cams.append(CameraFrames(spec.name, clip.ego.t_s[idx], tuple(render_frames(clip, inter, intr, idx, spec.yaw_rad)), intr))
        fpc[spec.name] = n
    return tuple(cams), fpc
