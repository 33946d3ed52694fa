"""Which agents the rig's cameras show at a timeline index, with occlusion: for the rule annotator.

:func:`visible_agents` paints every agent's polygons (the renderer's own draw list,
:func:`admemo.sim.general.render.draw_list`, far to near, light poles included as occluders) into an
id buffer per camera, supersampled ``supersample`` x in each direction so that small, distant agents
get a fractional pixel area rather than 0 or 1, and sums each agent's area over the cameras. A
pedestrian behind a parked truck has 0; a traffic light's area is its lamp column where the lamps
face the camera (drawn at least ``LAMP_MIN_PX`` wide), else its housing.
"""

from __future__ import annotations

import numpy as np
from PIL import Image, ImageDraw

from admemo.sim.camera import default_rig
from admemo.sim.general.render import TINY_SIZE, draw_list, light_scenery


def rig_for(clip, rig=None) -> tuple:
    """The rig to test against: ``rig`` if given, else ``default_rig`` at the clip's frame size (160 x 80
    when it has no frames)."""
    if rig is not None:
        return tuple(rig)
    if clip.cameras:
        k = clip.cameras[0].intrinsics
        return default_rig(k.width, k.height, tuple(c.name for c in clip.cameras))
    return default_rig(*TINY_SIZE)


def visible_agents(clip, t_index: int, rig=None, supersample: int = 4) -> dict[str, float]:
    """Agent id -> visible area (px^2 at the rig's frame size) summed over the rig cameras at ``t_index``.

    Agents not valid at ``t_index`` are absent; valid but hidden or out of view ones have 0.0.
    ``rig``: :class:`~admemo.sim.camera.CameraSpec` tuple (default :func:`rig_for`).
    """
    a = clip.agents
    area = np.zeros(a.num + 2)
    scenery = light_scenery(clip.meta["map"]) if "map" in clip.meta else []
    e = clip.ego
    S = int(supersample)
    for spec in rig_for(clip, rig):
        intr = spec.intrinsics()
        img = Image.new("I", (intr.width * S, intr.height * S), 0)
        d = ImageDraw.Draw(img)
        for j, polys in draw_list(intr, spec.yaw_rad, e.xyz_m[t_index, :2], float(e.yaw_rad[t_index]), a, t_index, scenery):
            fill = j + 1 if j >= 0 else a.num + 1
            for uv, _ in polys:
                d.polygon([(u * S, v * S) for u, v in uv], fill=fill)
        area += np.bincount(np.asarray(img).ravel(), minlength=a.num + 2)[:a.num + 2] / (S * S)
    return {a.ids[j]: float(area[j + 1]) for j in range(a.num) if a.valid[j, t_index]}
