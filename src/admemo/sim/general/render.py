"""Camera renderer of the general-scene world: the same rig and conventions as the all-way-stop renderer.

The ground is a per-clip texture (0.1 m cells: grass, asphalt, yellow / white markings, sidewalk)
painted once from ``clip.meta["map"]`` and sampled by the precomputed ground rays of each camera;
agents are cuboids, painted far to near per box (distance from the camera to the box's nearest
point; back faces culled), which gives correct occlusion for these non-intersecting convex
objects. The same draw list (:func:`draw_list`) paints agent ids for
:func:`admemo.sim.general.visibility.visible_agents`, so what the frames show and what the
visibility says agree.

Departure from physical size: at 160 x 80 px a 0.3 m lamp is under one pixel past 15 m, so the
front of a traffic light's housing is drawn at least ``LAMP_MIN_PX`` wide (3 lamps stacked, the
lit one bright, the others dark) wherever its lamps face the camera; seen from the side or from
behind, a light is a plain dark box.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
from PIL import Image, ImageDraw

from admemo.schema.clip import AGENT_STATES, CameraFrames, CameraIntrinsics
from admemo.schema.images import encode_png
from admemo.sim.camera import camera_pose, project, to_cam
from admemo.sim.render import ASPHALT, GRASS, SKY, TINY, WHITE, YELLOW, CameraRenderer, vehicle_color

TINY_SIZE = TINY
"""Frame size of the tiny model (width, height) px, as the all-way-stop world."""

FOG_LEVELS = 32
"""Fog is quantised to this many levels so a ground pixel is one lookup (fog level, class) -> colour."""
RES_M = 0.1
"""Ground texture cell, m."""
SIDEWALK = np.array([150, 150, 145])
LAMP_MIN_PX = 3.0
"""Minimum width (px) of a light's lamp column; its height is 3 lamps."""
LAMP_ON = {"red": (255, 40, 30), "yellow": (255, 200, 0), "green": (40, 230, 70)}
LAMP_OFF = {"red": (70, 20, 20), "yellow": (70, 60, 10), "green": (15, 60, 25)}
CLASS_COLOR = {"pedestrian": np.array([225, 120, 60]), "cyclist": np.array([60, 200, 220]),
               "traffic_light": np.array([35, 35, 35]), "truck": np.array([205, 205, 195])}
_FACES = ((4, 5, 6, 7), (0, 1, 5, 4), (1, 2, 6, 5), (2, 3, 7, 6), (3, 0, 4, 7))  # top, front, right, back, left
_SHADE = (1.15, 0.95, 0.75, 0.95, 0.75)


_SCENERY = tuple(tuple(int(x) for x in np.clip(np.array([110, 110, 110]) * sh, 0, 255)) for sh in _SHADE)


@lru_cache(maxsize=4096)
def _shaded(aid: str, cls: str) -> tuple:
    """Face colours (top, front, right, back, left) of an agent."""
    base = agent_color(aid, cls)
    return tuple(tuple(int(x) for x in np.clip(base * sh, 0, 255)) for sh in _SHADE)


def agent_color(aid: str, cls: str) -> np.ndarray:
    c = CLASS_COLOR.get(cls)
    if c is None:
        return vehicle_color(aid)
    if cls == "truck":  # trucks differ a little per id, cars take the all-way palette
        return np.clip(c.astype(int) - (vehicle_color(aid).astype(int) // 6), 0, 255).astype(np.uint8)
    return c


class Ground:
    """Class texture of a map around a region (x0, y0, x1, y1) m; ``sample`` gives class ids (0 grass,
    1 asphalt, 2 yellow line, 3 white line / crosswalk / stop line, 4 sidewalk)."""

    def __init__(self, m: dict, region):
        x0, y0, x1, y1 = region
        self.x0, self.y0 = x0, y0
        W, H = int(np.ceil((x1 - x0) / RES_M)), int(np.ceil((y1 - y0) / RES_M))
        img = Image.new("L", (W, H), 0)
        d = ImageDraw.Draw(img)
        px = lambda p: [((x - x0) / RES_M, (y - y0) / RES_M) for x, y in p]  # noqa: E731
        for s in m["surfaces"]:
            d.polygon(px(s["polygon"]), fill=1 if s["kind"] == "road" else 4)
        for cw in m["crosswalks"]:
            p = np.asarray(cw["polygon"])
            (a0, b0), (a1, b1) = p.min(0), p.max(0)
            if cw["axis"] == "y":
                for y in np.arange(b0 + 0.25, b1 - 0.25, 1.0):
                    d.polygon(px([(a0, y), (a1, y), (a1, y + 0.5), (a0, y + 0.5)]), fill=3)
            else:
                for x in np.arange(a0 + 0.25, a1 - 0.25, 1.0):
                    d.polygon(px([(x, b0), (x + 0.5, b0), (x + 0.5, b1), (x, b1)]), fill=3)
        for mk in m["markings"]:
            fill = 2 if "yellow" in mk["kind"] else 3
            pts = np.asarray(mk["pts"], float)
            for a, b in zip(pts[:-1], pts[1:]):
                if mk["kind"].startswith("dashed"):
                    L = float(np.linalg.norm(b - a))
                    for u in np.arange(0.0, L, 9.0):
                        d.line(px([a + (b - a) * u / L, a + (b - a) * min(u + 3.0, L) / L]), fill=fill, width=2)
                else:
                    d.line(px([a, b]), fill=fill, width=2)
        for sl in m["stop_lines"]:
            d.line(px(sl["pts"]), fill=3, width=4)
        self.tex = np.asarray(img)
        lut = np.stack([GRASS, ASPHALT, YELLOW, WHITE, SIDEWALK]).astype(np.float32)
        fog = np.linspace(0, 1, FOG_LEVELS)[:, None, None]
        self.lut = (lut[None] * (1 - fog) + SKY.astype(np.float32) * 0.85 * fog).astype(np.uint8)  # (levels, 5, 3)

    def sample(self, gx: np.ndarray, gy: np.ndarray) -> np.ndarray:
        ix = ((gx - self.x0) * (1 / RES_M)).astype(np.int32)
        iy = ((gy - self.y0) * (1 / RES_M)).astype(np.int32)
        H, W = self.tex.shape
        ok = (ix >= 0) & (ix < W) & (iy >= 0) & (iy < H)
        return np.where(ok, self.tex[np.clip(iy, 0, H - 1), np.clip(ix, 0, W - 1)], 0)


def ground_for(clip, margin_m: float = 80.0) -> Ground:
    """The ground texture of a clip's map around the ego's whole track (+- ``margin_m``)."""
    xy = clip.ego.xyz_m[clip.ego.valid, :2]
    surf = np.concatenate([np.asarray(s["polygon"]) for s in clip.meta["map"]["surfaces"]])
    lo = np.maximum(xy.min(0) - margin_m, surf.min(0))
    hi = np.minimum(xy.max(0) + margin_m, surf.max(0))
    return Ground(clip.meta["map"], (lo[0], lo[1], hi[0], hi[1]))


@lru_cache(maxsize=16)
def _rays(intr: CameraIntrinsics):
    """Ground rays of a camera (the all-way renderer's): offsets (tx, ty) on z = 0, fog, sky, ground pixel ids."""
    r = CameraRenderer.__new__(CameraRenderer)
    CameraRenderer.__init__(r, intr, None)
    levels = np.round(r.fog[:, 0] * (FOG_LEVELS - 1)).astype(np.int32)
    return r.tx, r.ty, levels, r.sky, r.down


def draw_list(intr: CameraIntrinsics, yaw_rad: float, ego_xy, ego_yaw: float, agents, k: int, scenery=()):
    """Polygons to paint for agents at timeline index ``k``, far to near.

    Returns [(agent index or -1 for scenery, [(polygon [(u, v), ...] px, rgb tuple), ...]), ...] in painting order.
    ``scenery``: extra boxes (xyz, yaw, lwh) such as light poles. Boxes outside the camera's field of
    view (by their bounding circle) are left out before any projection.
    """
    cam, c, s = camera_pose(intr, yaw_rad, np.asarray(ego_xy, float), float(ego_yaw))
    live = np.flatnonzero(agents.valid[:, k])
    xyz = np.concatenate([agents.xyz_m[live, k].reshape(-1, 3), np.array([b[0] for b in scenery], float).reshape(-1, 3)])
    yaw = np.concatenate([agents.yaw_rad[live, k], np.array([b[1] for b in scenery], float)])
    lwh = np.concatenate([agents.size_lwh_m[live].reshape(-1, 3), np.array([b[2] for b in scenery], float).reshape(-1, 3)])
    jj = np.concatenate([live, -np.ones(len(scenery), int)])
    d = xyz[:, :2] - cam[:2]
    fwd, lat = c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1]
    rad = 0.5 * np.hypot(lwh[:, 0], lwh[:, 1])
    half = np.arctan(intr.width / 2 / intr.fx)
    keep = (fwd > -rad) & (np.abs(lat) * np.cos(half) - fwd * np.sin(half) < rad) & (np.hypot(fwd, lat) < 150.0)
    if not keep.any():
        return []
    xyz, yaw, lwh, jj, d = xyz[keep], yaw[keep], lwh[keep], jj[keep], d[keep]
    cy, sy = np.cos(yaw), np.sin(yaw)
    lx, ly = -(cy * d[:, 0] + sy * d[:, 1]), -(-sy * d[:, 0] + cy * d[:, 1])  # camera in each box's frame
    hl, hw, hh = lwh[:, 0] / 2, lwh[:, 1] / 2, lwh[:, 2] / 2
    near = np.hypot(lx - np.clip(lx, -hl, hl), ly - np.clip(ly, -hw, hw))
    depth = np.hypot(near, cam[2] - np.clip(cam[2], xyz[:, 2] - hh, xyz[:, 2] + hh))
    ox = np.stack([hl, hl, -hl, -hl], 1)
    oy = np.stack([hw, -hw, -hw, hw], 1)
    cx, cyy = xyz[:, :1] + cy[:, None] * ox - sy[:, None] * oy, xyz[:, 1:2] + sy[:, None] * ox + cy[:, None] * oy
    B = len(xyz)
    corners = np.empty((B, 8, 3))
    corners[:, :4, 0], corners[:, 4:, 0] = cx, cx
    corners[:, :4, 1], corners[:, 4:, 1] = cyy, cyy
    corners[:, :4, 2], corners[:, 4:, 2] = (xyz[:, 2] - hh)[:, None], (xyz[:, 2] + hh)[:, None]
    cc = to_cam(corners.reshape(-1, 3), cam, c, s, intr.pitch_rad).reshape(B, 8, 3)
    front = cc[..., 0] >= 0.1
    uv_all = project(intr, np.where(front[..., None], cc, 1.0).reshape(-1, 3)).reshape(B, 8, 2)
    W, H = intr.width, intr.height
    vis = np.stack([cam[2] > xyz[:, 2] + hh, lx > hl, ly < -hw, lx < -hl, ly > hw], 1).tolist()
    uv_l, front_l, lit = uv_all.tolist(), front.tolist(), (lx > hl).tolist()
    out = []
    for b in np.argsort(-depth, kind="stable").tolist():
        j = int(jj[b])
        cls = agents.classes[j] if j >= 0 else "scenery"
        cols = _shaded(agents.ids[j], cls) if j >= 0 else _SCENERY
        polys = []
        ub, fb = uv_l[b], front_l[b]
        for f, face in enumerate(_FACES):
            if not vis[b][f]:
                continue
            n_front = fb[face[0]] + fb[face[1]] + fb[face[2]] + fb[face[3]]
            if n_front == 4:
                uv = [ub[i] for i in face]
            elif n_front == 0:
                continue
            else:
                fc = CameraRenderer._clip_near(cc[b, list(face)])
                if len(fc) < 3:
                    continue
                uv = np.clip(project(intr, fc), -4 * W, 5 * W).tolist()
            us, vs = [p[0] for p in uv], [p[1] for p in uv]
            if max(us) < 0 or min(us) > W or max(vs) < 0 or min(vs) > H:
                continue
            polys.append(([(min(max(u, -4 * W), 5 * W), min(max(v, -4 * H), 5 * H)) for u, v in uv], cols[f]))
        if cls == "traffic_light" and lit[b] and agents.states is not None:
            polys += _lamps(intr, cc[b], AGENT_STATES[int(agents.states[j, k])])
        if polys:
            out.append((j, polys))
    return out


def _lamps(intr, cc: np.ndarray, state: str) -> list:
    """The light's front face (corners 0, 1, 5, 4 of its box) as a lamp column at least LAMP_MIN_PX wide."""
    f = cc[[0, 1, 5, 4]]
    if (f[:, 0] < 0.5).any():
        return []
    uv = project(intr, f)
    (u0, v0), (u1, v1) = uv.min(0), uv.max(0)
    cu, cv = (u0 + u1) / 2, (v0 + v1) / 2
    w = max(u1 - u0, LAMP_MIN_PX)
    h = max(v1 - v0, 3 * w)
    cu, cv, w, h = float(cu), float(cv), float(w), float(h)
    out = [([(cu - w / 2, cv - h / 2), (cu + w / 2, cv - h / 2), (cu + w / 2, cv + h / 2), (cu - w / 2, cv + h / 2)],
            (20, 20, 20))]
    for i, name in enumerate(("red", "yellow", "green")):
        top = cv - h / 2 + i * h / 3
        col = LAMP_ON[name] if name == state else LAMP_OFF[name]
        out.append(([(cu - w / 2, top), (cu + w / 2, top), (cu + w / 2, top + h / 3), (cu - w / 2, top + h / 3)], col))
    return out


def light_scenery(m: dict) -> list:
    """Poles and mast arms of the map's lights: boxes (xyz centre, yaw, lwh)."""
    out = []
    for L in m["lights"]:
        x, y, z = L["xyz_m"]
        f = L["facing_rad"]
        side = np.array([np.cos(f + np.pi / 2), np.sin(f + np.pi / 2)])  # the right, for traffic facing the lamps
        reach = 2.6  # the pole stands on the sidewalk beyond a lane of <= 3.8 m
        px, py = x + side[0] * reach, y + side[1] * reach
        out.append(((px, py, (z + 0.6) / 2), f, (0.2, 0.2, z + 0.6)))
        out.append((((x + px) / 2, (y + py) / 2, z + 0.55), f + np.pi / 2, (reach, 0.12, 0.12)))
    return out


class GeneralRenderer:
    """Frames (H, W, 3) uint8 of one rig camera for a clip of the general world."""

    def __init__(self, clip, intr: CameraIntrinsics, yaw_rad: float | None = None, ground: Ground | None = None):
        self.clip, self.k = clip, intr
        self.yaw = float(intr.yaw_rad if yaw_rad is None else yaw_rad)
        self.ground = ground or ground_for(clip)
        self.tx, self.ty, self.fog, self.sky, self.down = _rays(intr)
        self.scenery = light_scenery(clip.meta["map"])

    def render(self, k: int) -> np.ndarray:
        e = self.clip.ego
        cam, c, s = camera_pose(self.k, self.yaw, e.xyz_m[k, :2], float(e.yaw_rad[k]))
        gx = cam[0] + c * self.tx - s * self.ty
        gy = cam[1] + s * self.tx + c * self.ty
        img = self.sky.copy()
        img[self.down] = self.ground.lut[self.fog, self.ground.sample(gx, gy)]
        im = Image.fromarray(img.reshape(self.k.height, self.k.width, 3))
        draw = ImageDraw.Draw(im)
        for _, polys in draw_list(self.k, self.yaw, e.xyz_m[k, :2], float(e.yaw_rad[k]), self.clip.agents, k,
                                  self.scenery):
            for uv, col in polys:
                draw.polygon(uv, fill=col)
        return np.asarray(im)


def render_frames(clip, intr: CameraIntrinsics, indices, yaw_rad: float | None = None, ground: Ground | None = None) -> list[bytes]:
    """PNG frames of one rig camera at timeline ``indices``."""
    r = GeneralRenderer(clip, intr, yaw_rad, ground)
    return [encode_png(r.render(k)) for k in indices]


def render_rig(clip, rig) -> tuple[tuple, dict[str, int]]:
    """Frames of every rig camera at each keyframe and the VQA frame (as :func:`admemo.sim.render.render_rig`:
    each camera its ``frames_per_keyframe`` latest 10 Hz frames). Returns (CameraFrames per camera,
    {camera name: frames per keyframe})."""
    times = [kf.index for kf in clip.keyframes] + [clip.vqa_index]
    ground = ground_for(clip)
    cams, fpc = [], {}
    for spec in rig:
        n = spec.frames_per_keyframe
        idx = sorted({k - j for k in times for j in range(n) if k - j >= 0})
        intr = spec.intrinsics()
        cams.append(CameraFrames(spec.name, clip.ego.t_s[idx], tuple(render_frames(clip, intr, idx, spec.yaw_rad, ground)), intr))
        fpc[spec.name] = n
    return tuple(cams), fpc
