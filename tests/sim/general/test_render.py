"""Renderer and visibility of the general world: frames, rig conventions, occlusion, determinism."""

import dataclasses

import numpy as np

from admemo.sim.camera import default_rig
from admemo.sim.general.render import render_frames, render_rig
from admemo.sim.general.visibility import visible_agents
from admemo.schema.images import decode_image


def test_render_rig_frames_validate_and_are_deterministic(get_scenes):
    sc, clip = get_scenes("signal_change", 1)[0]
    rig = default_rig()
    cams, fpc = render_rig(clip, rig)
    c2 = dataclasses.replace(clip, cameras=cams, meta=dict(clip.meta, frames_per_camera=fpc)).validate()
    assert [c.name for c in c2.cameras] == [s.name for s in rig] and fpc[rig[0].name] == 4 and fpc[rig[1].name] == 1
    img = decode_image(cams[0].images[0])
    assert img.shape == (80, 160, 3)
    assert render_frames(clip, rig[0].intrinsics(), [20]) == render_frames(clip, rig[0].intrinsics(), [20])


def test_vehicle_ahead_is_drawn_and_visible(get_scenes):
    sc, clip = get_scenes("lead_brake", 1)[0]
    lead = next(e["agent"] for e in clip.meta["events"] if e["kind"] == "lead_brakes")
    vis = visible_agents(clip, 20)
    assert vis[lead] > 12.0
    front = default_rig()[0]
    with_lead = decode_image(render_frames(clip, front.intrinsics(), [20])[0])
    v = clip.agents.valid.copy()
    v[clip.agents.ids.index(lead)] = False
    gone = dataclasses.replace(clip, agents=dataclasses.replace(clip.agents, valid=v))
    without = decode_image(render_frames(gone, front.intrinsics(), [20])[0])
    changed = (np.abs(with_lead.astype(int) - without.astype(int)).sum(-1) > 0).sum()
    assert abs(changed - vis[lead]) < 0.5 * vis[lead] + 10  # the renderer and the visibility agree
    assert lead not in visible_agents(gone, 20)
