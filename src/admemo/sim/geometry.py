"""Geometry of a 4-way all-way-stop intersection and its lane paths.

World frame: intersection centre at the origin, right-hand traffic. Approach ``a`` in 0..3 comes
from the south, east, north, west (counter-clockwise): its vehicles head north, west, south,
east. The vehicle on the right of approach ``a`` is on approach ``(a + 1) % 4``.
The box (conflict area) is the square ``|x|, |y| <= box_half_m``; each approach has its stop line
``stop_offset_m`` before the box edge.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

MANEUVERS = ("straight", "left", "right")


@dataclass(frozen=True)
class Intersection:
    lane_width_m: float = 3.5
    corner_radius_m: float = 4.0
    stop_offset_m: float = 1.5
    approach_len_m: float = 70.0
    exit_len_m: float = 150.0

    @property
    def box_half_m(self) -> float:
        return self.lane_width_m + self.corner_radius_m

    @property
    def stop_line_dist_m(self) -> float:
        """Distance of every stop line from the centre along its approach."""
        return self.box_half_m + self.stop_offset_m

    @staticmethod
    def sample(rng: np.random.Generator) -> "Intersection":
        return Intersection(lane_width_m=float(rng.uniform(3.0, 4.0)), corner_radius_m=float(rng.uniform(3.0, 6.0)),
                            stop_offset_m=float(rng.uniform(0.5, 3.0)), approach_len_m=float(rng.uniform(40, 55)))

    def path(self, approach: int, maneuver: str, step_m: float = 0.1) -> "Path":
        """Lane-centre path of a vehicle from the far end of ``approach`` through the box."""
        w, b = self.lane_width_m, self.box_half_m
        h = w / 2
        start = np.array([h, -b - self.approach_len_m])
        seg_in = _line(start, np.array([h, -b]), step_m)
        if maneuver == "straight":
            mid = _line(np.array([h, -b]), np.array([h, b]), step_m)
            out_dir = np.array([0.0, 1.0])
        elif maneuver == "right":  # centre (b, -b), radius b - h, ends heading +x at y = -h
            mid = _arc(np.array([b, -b]), b - h, np.pi, np.pi / 2, step_m)
            out_dir = np.array([1.0, 0.0])
        elif maneuver == "left":  # centre (-b, -b), radius b + h, ends heading -x at y = +h
            mid = _arc(np.array([-b, -b]), b + h, 0.0, np.pi / 2, step_m)
            out_dir = np.array([-1.0, 0.0])
        else:
            raise ValueError(f"unknown maneuver {maneuver!r}; one of {MANEUVERS}")
        seg_out = mid[-1] + out_dir * np.arange(step_m, self.exit_len_m, step_m)[:, None]
        pts = np.concatenate([seg_in, mid[1:], seg_out])
        c, s = np.cos(approach * np.pi / 2), np.sin(approach * np.pi / 2)
        pts = pts @ np.array([[c, s], [-s, c]])  # rotate the canonical (south) approach
        s_line = self.approach_len_m - self.stop_offset_m
        s_box_in = self.approach_len_m
        s_box_out = self.approach_len_m + (len(mid) - 1) * step_m
        return Path(pts, s_line, s_box_in, s_box_out)


def _line(a, b, step):
    n = max(2, int(np.ceil(np.linalg.norm(b - a) / step)) + 1)
    return a + (b - a) * np.linspace(0, 1, n)[:, None]


def _arc(centre, radius, a0, a1, step):
    n = max(3, int(np.ceil(abs(a1 - a0) * radius / step)) + 1)
    ang = np.linspace(a0, a1, n)
    return centre + radius * np.stack([np.cos(ang), np.sin(ang)], 1)


@dataclass(frozen=True)
class Path:
    """Polyline ``pts`` (P, 2) with arc-length lookups. ``s_line``: arc length of the stop line;
    ``s_box_in`` / ``s_box_out``: where the path enters / leaves the box (m)."""

    pts: np.ndarray
    s_line: float
    s_box_in: float
    s_box_out: float

    def __post_init__(self):
        d = np.linalg.norm(np.diff(self.pts, axis=0), axis=1)
        object.__setattr__(self, "cum", np.concatenate([[0.0], np.cumsum(d)]))

    @property
    def length(self) -> float:
        return float(self.cum[-1])

    def pose(self, s):
        """Position (..., 2) and heading (...) at arc length(s) ``s`` (clipped to the path)."""
        cum = self.cum
        s = np.clip(s, 0, cum[-1])
        i = np.clip(np.searchsorted(cum, s) - 1, 0, len(cum) - 2)
        f = ((s - cum[i]) / np.maximum(cum[i + 1] - cum[i], 1e-9))[..., None]
        p = self.pts[i] * (1 - f) + self.pts[i + 1] * f
        d = self.pts[i + 1] - self.pts[i]
        return p, np.arctan2(d[..., 1], d[..., 0])

    def box_points(self) -> np.ndarray:
        """Path points inside the box (for conflict tests)."""
        return self.pts[(self.cum >= self.s_box_in) & (self.cum <= self.s_box_out)]


def paths_conflict(a: Path, b: Path, clearance_m: float = 2.5) -> bool:
    """Do two paths come within ``clearance_m`` of each other inside the box?"""
    pa, pb = a.box_points()[::5], b.box_points()[::5]
    d = np.linalg.norm(pa[:, None] - pb[None], axis=-1)
    return bool(d.min() < clearance_m) if d.size else False


def conflict_clear_s(a: Path, b: Path, clearance_m: float = 2.5) -> float | None:
    """Arc length (m) on ``a`` past which ``a`` stays more than ``clearance_m`` away from ``b``'s path
    inside the box (a vehicle on ``a`` whose rear has passed it no longer blocks ``b``); None when the
    paths do not conflict."""
    sel = (a.cum >= a.s_box_in) & (a.cum <= a.s_box_out)
    pa, sa, pb = a.pts[sel][::5], a.cum[sel][::5], b.box_points()[::5]
    if not len(pa) or not len(pb):
        return None
    close = np.linalg.norm(pa[:, None] - pb[None], axis=-1).min(1) < clearance_m
    return float(sa[np.flatnonzero(close)[-1]]) if close.any() else None
