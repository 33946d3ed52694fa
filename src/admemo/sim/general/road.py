"""Maps of the general-scene world: lanes (reference paths), surfaces, markings, stop lines, crosswalks, lights.

Two layouts, both right-hand traffic:

- :func:`straight_road`: a straight road along +x. Lane ``"ego"`` (y = 0) is the ego's, ``"left"``
  (y = +w, same direction) exists when ``n_same == 2``, then the oncoming lane ``"oncoming"`` (heading
  -x) and a parking strip ``"parking"`` (y = -w/2 - 1.25) on the right. Same-direction lanes share
  the arc-length origin (s = x - X0), so arc lengths compare across them.
- :func:`junction`: the 4-way intersection of :class:`admemo.sim.geometry.Intersection` (approach
  ``a`` = 0..3 from the south, east, north, west), lane ids ``"a{a}_{straight|left|right}"``, stop
  lines, a crosswalk on every arm between the stop line and the box, optional far-side traffic lights.

:meth:`RoadMap.to_meta` is ``clip.meta["map"]`` (JSON; docs/general.md): the renderer and the
ground-truth helpers read only that, so a stored clip can be re-rendered and re-labelled.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from admemo.sim.geometry import Intersection, Path

X0, X1 = -60.0, 320.0
"""Extent of the straight road along x, m."""
SIDEWALK_M = 3.5


@dataclass(frozen=True)
class Lane:
    """A lane: reference path (lane centre, driving direction), width m, kind drive|oncoming|parking."""

    id: str
    path: Path
    width_m: float
    kind: str = "drive"


@dataclass
class RoadMap:
    """Everything the world, the renderer and the ground truth need to know about the road (metres)."""

    lanes: dict[str, Lane]
    surfaces: list[tuple[str, np.ndarray]] = field(default_factory=list)  # (road|sidewalk, polygon (N, 2))
    markings: list[tuple[str, np.ndarray]] = field(default_factory=list)  # (solid_white|dashed_white|solid_yellow, pts)
    stop_lines: list[dict] = field(default_factory=list)  # {"id", "lane", "pts": (2, 2)}
    crosswalks: list[dict] = field(default_factory=list)  # {"id", "polygon": (4, 2), "axis": "x"|"y"}
    lights: list[dict] = field(default_factory=list)  # {"id", "xyz_m", "facing_rad", "stop_line", "lanes"}
    conflict_zones: list[dict] = field(default_factory=list)  # {"id", "polygon", "lanes"}

    def to_meta(self, lane_step_m: float = 1.0) -> dict:
        """JSON-serialisable map (lane polylines resampled every ``lane_step_m``)."""
        def pts(a):
            return np.round(np.asarray(a, float), 3).tolist()

        lanes = []
        for ln in self.lanes.values():
            s = np.append(np.arange(0.0, ln.path.length, lane_step_m), ln.path.length)
            lanes.append({"id": ln.id, "pts": pts(ln.path.pose(s)[0]), "width_m": ln.width_m, "kind": ln.kind})
        return {"lanes": lanes,
                "surfaces": [{"kind": k, "polygon": pts(p)} for k, p in self.surfaces],
                "markings": [{"kind": k, "pts": pts(p)} for k, p in self.markings],
                "stop_lines": [dict(d, pts=pts(d["pts"])) for d in self.stop_lines],
                "crosswalks": [dict(d, polygon=pts(d["polygon"])) for d in self.crosswalks],
                "lights": [dict(d, xyz_m=[float(v) for v in d["xyz_m"]]) for d in self.lights],
                "conflict_zones": [dict(d, polygon=pts(d["polygon"])) for d in self.conflict_zones]}


def rect(x0, y0, x1, y1) -> np.ndarray:
    return np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], float)


def line_path(a, b, step_m: float = 0.5) -> Path:
    a, b = np.asarray(a, float), np.asarray(b, float)
    n = max(2, int(np.ceil(np.linalg.norm(b - a) / step_m)) + 1)
    return Path(a + (b - a) * np.linspace(0, 1, n)[:, None], np.inf, np.inf, np.inf)


def straight_road(w: float, n_same: int = 1, crosswalk_x: float | None = None, parking: bool = True) -> RoadMap:
    """Straight road along +x (lane width ``w`` m, ``n_same`` = 1 or 2 lanes in the ego's direction)."""
    lanes = {"ego": Lane("ego", line_path((X0, 0.0), (X1, 0.0)), w)}
    if n_same == 2:
        lanes["left"] = Lane("left", line_path((X0, w), (X1, w)), w)
    y_on = n_same * w
    lanes["oncoming"] = Lane("oncoming", line_path((X1, y_on), (X0, y_on)), w, "oncoming")
    y_lo = -w / 2 - (2.5 if parking else 0.0)
    y_hi = y_on + w / 2
    if parking:
        lanes["parking"] = Lane("parking", line_path((X0, -w / 2 - 1.25), (X1, -w / 2 - 1.25)), 2.5, "parking")
    m = RoadMap(lanes)
    m.surfaces = [("road", rect(X0, y_lo, X1, y_hi)), ("sidewalk", rect(X0, y_lo - SIDEWALK_M, X1, y_lo)),
                  ("sidewalk", rect(X0, y_hi, X1, y_hi + SIDEWALK_M))]
    xs = np.array([X0, X1])
    edge_r = -w / 2 + (0.0 if parking else 0.15)
    m.markings = [("solid_white", np.stack([xs, np.full(2, edge_r)], 1)),
                  ("solid_white", np.stack([xs, np.full(2, y_hi - 0.15)], 1)),
                  ("solid_yellow", np.stack([xs, np.full(2, y_on - w / 2)], 1))]
    if n_same == 2:
        m.markings.append(("dashed_white", np.stack([xs, np.full(2, w / 2)], 1)))
    if crosswalk_x is not None:
        poly = rect(crosswalk_x - 1.5, y_lo, crosswalk_x + 1.5, y_hi)
        m.crosswalks.append({"id": "crosswalk0", "polygon": poly, "axis": "y"})
        m.conflict_zones.append({"id": "crosswalk0", "polygon": poly, "lanes": list(lanes)})
    return m


def junction(inter: Intersection, lights: bool = True) -> RoadMap:
    """The 4-way intersection ``inter`` with lane paths for every approach and maneuver."""
    from admemo.sim.geometry import MANEUVERS

    lanes = {f"a{a}_{man}": Lane(f"a{a}_{man}", inter.path(a, man), inter.lane_width_m)
             for a in range(4) for man in MANEUVERS}
    w, b, sl, L = inter.lane_width_m, inter.box_half_m, inter.stop_line_dist_m, inter.approach_len_m + inter.box_half_m
    E = max(L, inter.exit_len_m)
    m = RoadMap(lanes)
    m.surfaces = [("road", rect(-w, -E, w, E)), ("road", rect(-E, -w, E, w))]
    for sx in (-1, 1):
        for sy in (-1, 1):  # sidewalk L-shapes at the four corners, as two strips each
            m.surfaces.append(("sidewalk", _srect(sx * w, sy * b, sx * (w + SIDEWALK_M), sy * E)))
            m.surfaces.append(("sidewalk", _srect(sx * b, sy * w, sx * E, sy * (w + SIDEWALK_M))))
    box = rect(-b, -b, b, b)
    m.conflict_zones.append({"id": "box", "polygon": box, "lanes": list(lanes)})
    for a in range(4):
        c, s = np.cos(a * np.pi / 2), np.sin(a * np.pi / 2)
        R = np.array([[c, -s], [s, c]])
        rot = lambda p: np.asarray(p, float) @ R.T  # noqa: E731 - canonical south arm -> arm a
        m.markings.append(("solid_yellow", rot([[0.0, -E], [0.0, -b]])))
        m.markings.append(("solid_white", rot([[w - 0.15, -E], [w - 0.15, -b]])))
        m.markings.append(("solid_white", rot([[-w + 0.15, -E], [-w + 0.15, -b]])))
        m.stop_lines.append({"id": f"stop{a}", "lane": f"a{a}_straight", "pts": rot([[0.0, -sl], [w, -sl]])})
        cw = rot(rect(-w, -b - 3.5, w, -b - 0.5))
        m.crosswalks.append({"id": f"crosswalk{a}", "polygon": cw, "axis": "y" if a % 2 == 0 else "x"})
        m.conflict_zones.append({"id": f"crosswalk{a}", "polygon": cw, "lanes": [f"a{a}_{x}" for x in MANEUVERS]})
        if lights:  # far side, over the approach's lane, facing the approaching traffic
            p = rot([[w / 2, b + 1.0]])[0]
            m.lights.append({"id": f"light{a}", "xyz_m": [p[0], p[1], 5.0], "facing_rad": float(a * np.pi / 2 - np.pi / 2),
                             "stop_line": f"stop{a}", "lanes": [f"a{a}_{x}" for x in MANEUVERS]})
    return m


def _srect(x0, y0, x1, y1) -> np.ndarray:
    return rect(min(x0, x1), min(y0, y1), max(x0, x1), max(y0, y1))
