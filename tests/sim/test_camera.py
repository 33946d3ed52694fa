"""Rig cameras: projection, the pixel area of a box (the visibility check), and the renderer agreeing."""

import dataclasses

import numpy as np
import pytest

from admemo.curation.allway import curate_allway
from admemo.sim.camera import CROSS_LEFT, CROSS_RIGHT, FRONT, CameraSpec, box_pixel_bound, default_rig, visible_px
from admemo.sim.geometry import Intersection
from admemo.sim.render import Box, CameraRenderer
from admemo.geometry import box_corners_3d
from tests.curation.test_allway import LEFT, make

FLAT = CameraSpec("c", 160, 80, 120.0, 0.0, (0.0, 0.0, 1.0), 0.0)
EGO = (np.zeros(2), 0.0)  # at the origin, heading +x


def test_pixel_area_of_a_board_facing_the_camera():
    fx = 80 / np.tan(np.radians(60))
    board = (np.array([10.0, 0.0, 1.0]), 0.0, np.array([0.02, 2.0, 1.0]))  # 2 m wide, 1 m high, 10 m ahead
    want = (fx * 2.0 / 9.99) * (fx * 1.0 / 9.99)
    assert visible_px(FLAT, EGO, board) == pytest.approx(want, rel=0.01)
    behind = (np.array([-10.0, 0.0, 1.0]), 0.0, np.array([0.02, 2.0, 1.0]))
    assert visible_px(FLAT, EGO, behind) == 0.0
    half_out = (np.array([10.0, 10 * np.tan(np.radians(60)), 1.0]), 0.0, np.array([0.02, 2.0, 1.0]))  # centred on the edge
    assert visible_px(FLAT, EGO, half_out) == pytest.approx(want / 2, rel=0.05)
    # a box straddling the camera's plane is cut at the near plane, not dropped
    beside = (np.array([0.0, 1.5, 1.0]), 0.0, np.array([4.0, 1.0, 1.0]))
    assert visible_px(FLAT, EGO, beside) > 100


def test_cross_cameras_see_what_the_front_one_cannot():
    rig = default_rig(160, 80)
    left = (np.array([0.0, 12.0, 0.8]), 0.0, np.array([4.5, 1.9, 1.6]))  # 90 deg to the left, 12 m
    px = {c.name: visible_px(c, EGO, left) for c in rig}
    assert px[FRONT] == 0.0 and px[CROSS_RIGHT] == 0.0 and px[CROSS_LEFT] > 100
    right = (np.array([0.0, -12.0, 0.8]), 0.0, np.array([4.5, 1.9, 1.6]))
    assert visible_px(rig[2], EGO, right) > 100 and visible_px(rig[1], EGO, right) == 0.0


def test_bound_is_an_upper_bound():
    rng = np.random.default_rng(0)
    lwh = np.array([4.5, 1.9, 1.6])
    xy, yaw = rng.uniform(-30, 30, (200, 2)), rng.uniform(-np.pi, np.pi, 200)
    corners = box_corners_3d(xy, yaw, lwh, 0.0)
    for cam in default_rig(160, 80):
        ub = box_pixel_bound(cam.intrinsics(), cam.yaw_rad, np.zeros((200, 2)), np.zeros(200), corners)
        exact = [visible_px(cam, EGO, (np.r_[p, 0.8], y, lwh)) for p, y in zip(xy, yaw)]
        assert (ub >= np.array(exact) - 1e-6).all()
        assert (np.array(exact)[ub == 0] == 0).all()


def test_renderer_paints_about_the_projected_area():
    inter = Intersection()
    ego_xy, ego_yaw = np.array([inter.lane_width_m / 2, -25.0]), np.pi / 2
    for spec in default_rig(160, 80):
        r = CameraRenderer(spec.intrinsics(), inter, spec.yaw_rad)
        ang = ego_yaw + spec.yaw_rad
        centre = np.r_[ego_xy + 12 * np.array([np.cos(ang), np.sin(ang)]), 0.8]
        box = Box(centre, 0.3, np.array([4.5, 1.9, 1.6]), np.array([255, 0, 255], np.uint8))
        img = r.render(ego_xy, ego_yaw, [box]).astype(int)
        painted = ((img[..., 0] > 150) & (img[..., 1] < 100) & (img[..., 2] > 150)).sum()  # the shaded magenta faces
        area = visible_px(spec, (ego_xy, ego_yaw), (centre, 0.3, box.lwh))
        assert painted == pytest.approx(area, rel=0.25), spec.name


def test_car_at_each_stop_line_is_more_than_a_few_pixels():
    """Ego at its line; a 4.7 x 1.9 x 1.6 m car at the line of each other approach (default rig size)."""
    inter, lwh = Intersection(), np.array([4.7, 1.9, 1.6])

    def at_line(a):
        p = inter.path(a, "straight")
        xy, h = p.pose(np.array(p.s_line - lwh[0] / 2 - 0.3))
        return xy, float(h)

    ego = at_line(0)
    px = {a: max(visible_px(c, ego, (np.r_[at_line(a)[0], 0.8], at_line(a)[1], lwh)) for c in default_rig())
          for a in (1, 2, 3)}
    assert px[2] >= 16 and px[1] >= 100 and px[3] >= 100, px  # ahead (18 m, head-on), right, left


def test_curation_counts_and_drops_statements_about_unseen_vehicles():
    clip = make({"a": (3.2, 5.0, *LEFT)})
    rig = default_rig()
    seen = curate_allway(clip, rig=rig)
    assert seen.meta["unseen_statements"] < seen.meta["statements"] / 2
    a = clip.agents
    far = dataclasses.replace(a, xyz_m=a.xyz_m + np.array([0.0, -300.0, 0.0]))  # same motion, 300 m away
    far_clip = dataclasses.replace(clip, agents=far)
    with pytest.raises(Exception) as e:  # its arrival is never visible -> not asked -> no question
        curate_allway(far_clip, rig=rig)
    assert getattr(e.value, "reason", None) == "arrival_not_in_memory"
    kept = curate_allway(far_clip, rig=rig, drop_unseen=False)
    assert kept.meta["unseen_statements"] == kept.meta["statements"] > 0
    assert all(k.memory.startswith("ego") for k in kept.keyframes)
