"""Scene families of the general-scene world, their scene categories, the world config, ``simulate``.

The paper (App. "Which Scene Does AD-Memo Benefit the Most?") sorts general-driving clips into 15
categories, :data:`SCENE_CATEGORIES`. The embedded world generates 7 families where the past
matters for the present; each maps to one category (:data:`FAMILY_SCENE`):

========================  ============================  =====================================================
family                    clip.meta["scene"]            what the past holds (the defining event)
========================  ============================  =====================================================
lead_brake                lead_vehicle_following        the lead braked (and stopped); the ego slows behind it
cut_in                    cut_in                        a faster car from the left lane enters the ego lane
vru                       vru                           a pedestrian / cyclist crosses; one variant is hidden by
                                                        a parked truck after being seen, and the ego keeps yielding
signal_change             traffic_control_compliance    the ego's light changes (green -> yellow -> red, or
                                                        red -> green); the ego stops / moves off accordingly
parked_nudge              nudge_static_obstacle         a parked car sticks into the lane; the ego nudges left,
                                                        after oncoming traffic has passed
unprotected_left          turning_maneuver              the ego waits in the box for oncoming cars, then turns
blind_spot_lane_change    lane_change                   a car the ego passed sits in its blind spot; the lane
                                                        change waits until it has gone by
========================  ============================  =====================================================

Departure from the paper: its categories are assigned to real clips by an LLM; here the family
fixes the category, and only 7 of the 15 categories occur.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from admemo.sim.general.scenes_junction import SignalChange, UnprotectedLeft
from admemo.sim.general.scenes_road import BlindSpotLaneChange, CutIn, LeadBrake, ParkedNudge
from admemo.sim.general.scenes_vru import CrossingVRU
from admemo.sim.general.world import Scenario, SceneSkip

SCENE_CATEGORIES = ("turning_maneuver", "speed_control", "merging", "lane_change", "cut_in", "nudge_maneuver",
                    "nudge_static_obstacle", "vru", "intersection_navigation", "lane_keeping_curve",
                    "lead_vehicle_following", "traffic_control_compliance", "lane_keeping", "stop_for_vehicle", "others")
"""The paper's 15 scene categories (snake_case), the vocabulary of ``clip.meta["scene"]``."""

SCENES = {c.family: c for c in (LeadBrake, CutIn, CrossingVRU, SignalChange, ParkedNudge, UnprotectedLeft,
                                BlindSpotLaneChange)}
FAMILIES = tuple(SCENES)
"""Scene families of the embedded world (``clip.meta["family"]``)."""
FAMILY_SCENE = {"lead_brake": "lead_vehicle_following", "cut_in": "cut_in", "vru": "vru",
                "signal_change": "traffic_control_compliance", "parked_nudge": "nudge_static_obstacle",
                "unprotected_left": "turning_maneuver", "blind_spot_lane_change": "lane_change"}
"""Family -> scene category (one of SCENE_CATEGORIES)."""
assert set(FAMILY_SCENE) == set(FAMILIES) and set(FAMILY_SCENE.values()) <= set(SCENE_CATEGORIES)


@dataclass(frozen=True)
class GeneralWorldConfig:
    """Randomisation of the general-scene world (speeds m/s, counts of keyframes)."""

    families: tuple[str, ...] = FAMILIES
    """Families to sample (uniformly)."""
    cruise_mps: tuple[float, float] = (8.0, 13.0)
    """Cruise speed range of the ego and most traffic, m/s."""
    keyframes: tuple[int, int] = (18, 24)
    """Keyframes per clip (0.4 s apart; the paper's clips have ~21); the VQA frame follows the last."""
    cameras: tuple[str, ...] = ("camera_front_wide_120fov", "camera_cross_left_120fov", "camera_cross_right_120fov")
    """Rig cameras to render (sim.camera.RIG; the first is clip.cameras[0])."""
    side_frames: int = 1
    """Frames per keyframe of the cameras other than the front one (1 = t0 only, 4 = every frame)."""

    def __post_init__(self):
        bad = [f for f in self.families if f not in SCENES]
        if bad or not self.families:
            from admemo.errors import AdmemoError
            raise AdmemoError(f"unknown scene families {bad} (known: {list(FAMILIES)})" if bad else "no families")
        from admemo import checks
        from admemo.limits import MAX_SPEED_MPS
        from admemo.sim.camera import check_rig
        checks.unit_range(self, "cruise_mps", 0.0, MAX_SPEED_MPS, strict_lo=True)
        checks.unit_range(self, "keyframes", 2, 200)  # the VQA frame follows the last; a clip of 200 is 80 s
        check_rig(self)


def simulate(seed: int, cfg: GeneralWorldConfig | None = None, family: str | None = None) -> Scenario:
    """Simulate one scene (family drawn from ``cfg.families`` unless given); raises SceneSkip when the
    family's defining event does not happen inside the clip."""
    cfg = cfg or GeneralWorldConfig()
    rng = np.random.default_rng(seed)
    fam = family or cfg.families[int(rng.integers(len(cfg.families)))]
    try:
        return SCENES[fam](rng, cfg).run(seed)
    except SceneSkip as e:
        raise SceneSkip(f"{e.reason}:{fam}", e.detail) from None


def scene_of(family: str) -> str:
    return FAMILY_SCENE[family]
