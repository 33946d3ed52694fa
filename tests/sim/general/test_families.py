"""Each family's defining event, checked from tracks, light states, rendered frames and visibility."""

import numpy as np

from admemo.geometry import track_speeds
from admemo.sim.camera import camera_pose, default_rig, project, to_cam
from admemo.sim.general.render import LAMP_ON, render_frames
from admemo.sim.general.visibility import visible_agents
from admemo.schema.images import decode_image


def _agent(clip, aid):
    return clip.agents.ids.index(aid)


def _lane_w(clip):
    return next(ln["width_m"] for ln in clip.meta["map"]["lanes"] if ln["id"] == clip.meta["ego_lane"])


def test_occluded_pedestrian_is_seen_hidden_by_the_truck_then_reappears(get_scenes):
    for sc, clip in get_scenes("vru", 3, "occluded_ped"):
        ped = next(a for a, c in zip(clip.agents.ids, clip.agents.classes) if c == "pedestrian"
                   and any(e["agent"] == a and e["kind"] == "vru_seen" for e in clip.meta["events"]))
        area = np.array([visible_agents(clip, k).get(ped, np.nan) for k in range(clip.vqa_index + 1)])
        seen = np.flatnonzero(area > 1.0)
        assert len(seen), "never visible"
        hidden = np.flatnonzero((area == 0.0) & (np.arange(len(area)) > seen[0]))
        assert len(hidden), f"{clip.clip_id}: never hidden after being seen"
        again = np.flatnonzero((area > 12.0) & (np.arange(len(area)) > hidden[0]))
        assert len(again), f"{clip.clip_id}: does not reappear"
        # hidden by the parked truck: without it the pedestrian is visible at that time
        j = [i for i, c in enumerate(clip.agents.classes) if c == "truck"]
        assert j
        import dataclasses
        v = clip.agents.valid.copy()
        v[j] = False
        no_truck = dataclasses.replace(clip, agents=dataclasses.replace(clip.agents, valid=v))
        assert visible_agents(no_truck, int(hidden[0]))[ped] > 0
        # the ego keeps yielding while it cannot see the pedestrian: slower at the re-appearance than at first sight
        e = clip.ego.speed_mps
        assert e[again[0]] < e[seen[0]] - 1.0
        assert e[hidden].max() <= e[seen[0]] + 0.1


def test_crossing_vru_makes_the_ego_yield(get_scenes):
    for variant in ("crosswalk_ped", "cyclist"):
        for sc, clip in get_scenes("vru", 2, variant):
            j = next(i for i, c in enumerate(clip.agents.classes) if c in ("pedestrian", "cyclist")
                     and any(e["agent"] == clip.agents.ids[i] and e["kind"] == "vru_enters_road" for e in clip.meta["events"]))
            y = clip.agents.xyz_m[j, :, 1]
            on = clip.agents.valid[j]
            w = _lane_w(clip)
            k_in = int(np.flatnonzero(on & (np.abs(y) < w / 2))[0])  # the VRU is in the ego lane
            ex = clip.ego.xyz_m[k_in, 0]
            assert clip.agents.xyz_m[j, k_in, 0] > ex + 2.4  # ahead of the ego, which has not hit it
            assert clip.ego.speed_mps[k_in] < clip.ego.speed_mps[0] - 2.0


def _lamp_colour(clip, light, k, spec):
    """RGB at the projected centre of a light in a tiny frame (the lamp column is >= 3 px wide)."""
    intr = spec.intrinsics()
    img = decode_image(render_frames(clip, intr, [k], spec.yaw_rad)[0])
    cam, c, s = camera_pose(intr, spec.yaw_rad, clip.ego.xyz_m[k, :2], float(clip.ego.yaw_rad[k]))
    j = _agent(clip, light)
    return img, project(intr, to_cam(clip.agents.xyz_m[j, k][None], cam, c, s, intr.pitch_rad))[0]


def test_light_changes_and_the_lamp_colour_shows_in_the_frame(get_scenes):
    front = default_rig()[0]
    for variant in ("turns_red", "turns_green"):
        for sc, clip in get_scenes("signal_change", 2, variant):
            j = _agent(clip, "light0")
            st = clip.agents.state_names(j)
            ch = [k for k in range(1, clip.vqa_index) if st[k] != st[k - 1]]
            assert ch, "the ego's light never changes in the clip"
            for k in (ch[0] - 1, ch[0] + 1):
                img, (u, v) = _lamp_colour(clip, "light0", k, front)
                patch = img[max(0, int(v) - 6):int(v) + 7, max(0, int(u) - 3):int(u) + 4].reshape(-1, 3).astype(int)
                want = np.array(LAMP_ON[st[k]])
                assert (np.abs(patch - want).max(1) < 30).any(), f"{clip.clip_id} t={k}: no {st[k]} lamp near ({u:.0f}, {v:.0f})"
            if variant == "turns_red":  # the ego stops before the line while red
                red = [k for k in range(len(st)) if st[k] == "red"]
                assert clip.ego.speed_mps[red].min() < 0.3


def test_cut_in_vehicle_enters_the_ego_lane_and_the_ego_slows(get_scenes):
    for sc, clip in get_scenes("cut_in", 3):
        w = _lane_w(clip)
        aid = next(e["agent"] for e in clip.meta["events"] if e["kind"] == "cut_in_starts")
        j = _agent(clip, aid)
        y = clip.agents.xyz_m[j, :, 1]
        assert abs(y[0] - w) < 0.2  # starts in the left lane
        k_in = int(np.flatnonzero(np.abs(y) < w / 2)[0])
        assert k_in <= clip.vqa_index
        dx = clip.agents.xyz_m[j, k_in, 0] - clip.ego.xyz_m[k_in, 0]
        assert 0 < dx < 25  # just ahead of the ego
        acc = np.diff(clip.ego.speed_mps) / 0.1
        assert acc[k_in:k_in + 30].min() < -0.3


def test_lead_brakes_and_ego_slows(get_scenes):
    for sc, clip in get_scenes("lead_brake", 3):
        aid = next(e["agent"] for e in clip.meta["events"] if e["kind"] == "lead_brakes")
        j = _agent(clip, aid)
        v_lead = track_speeds(clip.agents.xyz_m[j, :, :2])
        k_b = int(np.flatnonzero(np.diff(v_lead) / 0.1 < -2.0)[0])
        assert k_b < clip.vqa_index
        e = clip.ego.speed_mps
        assert e[k_b:].min() < 0.7 * e[k_b]
        gap = np.linalg.norm(clip.agents.xyz_m[j, :, :2] - clip.ego.xyz_m[:, :2], axis=1)
        assert gap.min() > (clip.agents.size_lwh_m[j, 0] + 4.8) / 2  # no collision


def test_parked_car_forces_a_lateral_nudge(get_scenes):
    for sc, clip in get_scenes("parked_nudge", 3):
        w = _lane_w(clip)
        aid = next(e["agent"] for e in clip.meta["events"] if e["kind"] == "ego_nudges")
        j = _agent(clip, aid)
        ox, oy = clip.agents.xyz_m[j, 0, :2]
        assert oy + clip.agents.size_lwh_m[j, 1] / 2 > -w / 2 + 0.3  # it sticks into the ego lane
        ex, ey = clip.ego.xyz_m[:, 0], clip.ego.xyz_m[:, 1]
        beside = np.abs(ex - ox) < clip.agents.size_lwh_m[j, 0] / 2
        assert beside.any()
        assert ey[beside].min() > 0.3
        right_edge = ey[beside] - 1.0
        assert (right_edge > oy + clip.agents.size_lwh_m[j, 1] / 2 + 0.3).all()  # lateral clearance
        assert abs(ey[0]) < 0.05


def test_oncoming_traffic_makes_the_ego_wait_before_the_left_turn(get_scenes):
    for sc, clip in get_scenes("unprotected_left", 3):
        e = clip.ego
        dyaw = np.abs(np.unwrap(e.yaw_rad) - e.yaw_rad[0])
        k_turn = int(np.flatnonzero(dyaw > np.radians(30))[0])
        stopped = np.flatnonzero(e.speed_mps[:k_turn] < 0.5)
        assert len(stopped) >= 5, "no wait before the turn"
        k0, k1 = stopped[0], stopped[-1]
        # an oncoming car (heading opposite to the ego's initial heading) passes close in front during the wait
        passed = False
        for j, c in enumerate(clip.agents.classes):
            if c != "car":
                continue
            yaw = clip.agents.yaw_rad[j, k0:k1 + 1]
            opp = np.cos(yaw - e.yaw_rad[0]) < -0.9
            d = np.linalg.norm(clip.agents.xyz_m[j, k0:k1 + 1, :2] - e.xyz_m[k0, :2], axis=1)
            passed |= bool((opp & (d < 12) & clip.agents.valid[j, k0:k1 + 1]).any())
        assert passed


def test_blind_spot_vehicle_delays_the_lane_change(get_scenes):
    for sc, clip in get_scenes("blind_spot_lane_change", 3):
        w = _lane_w(clip)
        ev = {e["kind"]: e for e in clip.meta["events"]}
        j = _agent(clip, ev["lane_change_start"]["agent"])
        k_want = int(round(ev["ego_wants_lane_change"]["t_s"] / 0.1))
        ey = clip.ego.xyz_m[:, 1]
        k_lc = int(np.flatnonzero(ey > 0.3)[0])
        assert k_lc - k_want >= 5 and k_lc <= clip.vqa_index + 64
        dx_want = clip.agents.xyz_m[j, k_want, 0] - clip.ego.xyz_m[k_want, 0]
        assert abs(clip.agents.xyz_m[j, k_want, 1] - w) < 0.3 and -10 < dx_want < 2  # alongside / behind-left
        cams = visible_agents(clip, k_want)
        dx_lc = clip.agents.xyz_m[j, k_lc, 0] - clip.ego.xyz_m[k_lc, 0]
        assert dx_lc > 4.0  # it has gone by when the ego moves over
        assert ey.max() > w - 0.3
        assert cams[clip.agents.ids[j]] < 12.0 or dx_want > -3  # in the blind spot it is (almost) unseen
