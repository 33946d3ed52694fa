"""Figures of a clip: camera frames, bird's-eye view (BEV) with trajectories, speeds, memory and question.

:func:`clip_figure` draws one moment (a keyframe) of a clip: camera frames (:func:`camera_panels`:
the front camera at the previous keyframe and at t0 and the side cameras at t0, or the four
keyframes up to it for a one-camera clip; looked up at or before each time), a BEV (world frame,
centred on the ego, with a scale bar and a legend of every mark) with the ground-truth future and
any predicted trajectories, the speed of each trajectory
against time with the App. B.1 stop threshold, and the text panel: the memory a prompt sees at that
moment (newest first) and the clip's full question (wrapped at word boundaries, never cut).

:func:`choose_keyframe` picks the moment where a reader can see the rows differ: among the
keyframes while the ego waits at the stop line (at or after its arrival, before its departure)
whose ground-truth future shows the departure (ends >= 2 m away; else all waiting keyframes,
else all before the departure), the one where the trajectories (ground truth and predictions)
disagree most (largest mean pairwise waypoint distance); without predictions, the last such
keyframe, i.e. just before the ego goes. Arrival / departure come from the curation's
``meta["arrivals"]`` / ``meta["goes"]`` when present, else from the ego's last stop under the
curation rule (App. D.1).
"""

from __future__ import annotations

import textwrap
from pathlib import Path

import numpy as np

from admemo.metrics.core import MetricsConfig
from admemo.schema.images import decode_frame
from admemo.sim.render import vehicle_color

EGO_LWH_M = MetricsConfig().box_lwh_m
"""The ego box drawn in the BEV: the metrics' ego box (length, width, height, m)."""
MIN_SHOWN_MOVE_M = 2.0
"""A keyframe shows the departure when its ground-truth future ends at least this far from t0's position (m)."""
TEXT_WIDTH = 66
"""Characters per line of the text panel (monospace)."""
TEXT_LINES = 60
"""Lines the text panel holds at its font size; older memory entries are left out first, never the question."""


def ego_wait(clip) -> tuple[float | None, float | None]:
    """(arrival_s, departure_s) of the ego at the stop line on the clip timeline (None when unknown)."""
    arr, go = clip.meta.get("arrivals", {}).get("ego"), clip.meta.get("goes", {}).get("ego")
    if arr is None and go is None:
        from admemo.geometry import CURATION, stop_runs
        runs = stop_runs(clip.ego.speed_mps, CURATION, valid=clip.ego.valid)
        if runs:
            s, e = runs[-1]
            arr = float(clip.ego.t_s[s])
            go = float(clip.ego.t_s[e]) if e < len(clip.ego.t_s) else None
    return arr, go


def _spread(trajs: list[np.ndarray]) -> float:
    """Largest mean distance (m) between two of the (M, 2) trajectories (NaN ones ignored)."""
    ok = [t for t in trajs if t is not None and np.isfinite(t).all()]
    best = 0.0
    for i in range(len(ok)):
        for j in range(i + 1, len(ok)):
            best = max(best, float(np.linalg.norm(ok[i] - ok[j], axis=-1).mean()))
    return best


def choose_keyframe(clip, predictions: dict[str, np.ndarray] | None = None) -> int:
    """Keyframe (position in ``clip.keyframes``) to draw; see the module docstring.

    predictions: name -> (n_keyframes, M, 2) ego-frame waypoints, m (a NaN row = no prediction there).
    """
    n = len(clip.keyframes)
    if n == 0:
        raise ValueError(f"clip {clip.clip_id!r} has no keyframes to draw")
    for name, p in (predictions or {}).items():
        if np.shape(p)[0] != n:
            raise ValueError(f"predictions {name!r}: {np.shape(p)[0]} keyframes, clip {clip.clip_id!r} has {n}")
    t = np.array([clip.ego.t_s[k.index] for k in clip.keyframes])
    arr, go = ego_wait(clip)
    before = t < go if go is not None else np.ones(n, bool)
    waiting = before & (t >= arr) if arr is not None else np.zeros(n, bool)
    departs = np.array([np.linalg.norm(k.future_xy_m[-1]) >= MIN_SHOWN_MOVE_M for k in clip.keyframes])
    cand = next(np.flatnonzero(c) for c in (waiting & departs, waiting, before, np.ones(n, bool)) if c.any())
    if not predictions:
        return int(cand[-1])
    score = [_spread([clip.keyframes[k].future_xy_m] + [np.asarray(p[k]) for p in predictions.values()]) for k in cand]
    best = np.flatnonzero(np.asarray(score) == max(score))
    return int(cand[best[-1]])  # ties (e.g. nothing decoded anywhere): the latest, just before the ego goes


def _scale_bar_m(radius_m: float) -> float:
    return 5.0 if radius_m < 20 else 10.0 if radius_m < 45 else 20.0


def row_colours(trajectories: dict) -> dict[str, str]:
    """Colour of each trajectory name: black for the ground truth, C0, C1, ... for the rows in order
    (a row with no trajectory keeps its colour, so the panels and figures agree)."""
    rows = [n for n in trajectories if not n.startswith("ground truth")]
    return {n: "k" if n.startswith("ground truth") else f"C{rows.index(n)}" for n in trajectories}


def draw_bev(ax, clip, index: int, trajectories: dict[str, np.ndarray] | None = None, radius_m: float | None = None):
    """Top-down view at timeline ``index`` (world frame, centred on the ego): boxes, past paths, trajectories.

    trajectories: name -> (M, 2) waypoints in the ego frame at ``index`` (m, 10 Hz); a name starting
    with "ground truth" is drawn dashed black. Dots mark every 1 s, a cross the last waypoint. A
    ``None`` (or non-finite) trajectory is listed in the legend as "no trajectory decoded".
    ``radius_m``: half-width of the view; default fits the trajectories (15 to 45 m).
    """
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch, Polygon
    from mpl_toolkits.axes_grid1.anchored_artists import AnchoredSizeBar

    from admemo.geometry import box_corners_2d
    from admemo.trajectory.frames import ego_to_world

    e = clip.ego
    ex, ey = e.xyz_m[index, :2]
    world = {name: ego_to_world(np.asarray(tr, np.float64), np.array([ex, ey]), e.yaw_rad[index])
             for name, tr in (trajectories or {}).items() if tr is not None and np.isfinite(tr).all()}
    missing = [name for name in (trajectories or {}) if name not in world]
    if radius_m is None:
        reach = max([float(np.abs(w - [ex, ey]).max()) for w in world.values()] + [0.0])
        radius_m = float(np.clip(reach + 6.0, 15.0, 45.0))
    m = clip.meta
    if "lane_width_m" in m:  # the embedded world's two crossing roads (intersection at the origin)
        w = m["lane_width_m"]
        ax.add_patch(Polygon([[-w, -500], [w, -500], [w, 500], [-w, 500]], color="0.85", zorder=0))
        ax.add_patch(Polygon([[-500, -w], [500, -w], [500, w], [-500, w]], color="0.85", zorder=0))
    ax.plot(e.xyz_m[: index + 1, 0], e.xyz_m[: index + 1, 1], color="0.25", lw=1, zorder=2)
    boxes = [("ego", e.xyz_m[index, :2], e.yaw_rad[index], EGO_LWH_M, np.array([40, 40, 40]))]
    a = clip.agents
    for j in range(a.num):
        if a.valid[j, index]:
            col = vehicle_color(a.ids[j])
            boxes.append((a.ids[j], a.xyz_m[j, index, :2], a.yaw_rad[j, index], a.size_lwh_m[j], col))
            v = a.valid[j, : index + 1]
            ax.plot(a.xyz_m[j, : index + 1][v, 0], a.xyz_m[j, : index + 1][v, 1], color=col / 255, lw=0.8, zorder=2)
    for name, xy, yaw, lwh, col in boxes:
        c = box_corners_2d(np.asarray(xy), np.asarray(yaw), float(lwh[0]), float(lwh[1]))
        ax.add_patch(Polygon(c, facecolor=col / 255, edgecolor="k", lw=0.5, zorder=3))
        ax.text(xy[0], xy[1] + max(lwh[:2]) / 2 + 1.2, name, fontsize=6.5, ha="center", zorder=4, clip_on=True,
                bbox=dict(facecolor="white", alpha=0.6, lw=0, pad=0.5))
    handles = [Patch(facecolor="#282828", edgecolor="k", label=f"ego at t0 (box {EGO_LWH_M[0]} x {EGO_LWH_M[1]} m)"),
               Patch(facecolor="0.6", edgecolor="k", label="other vehicles at t0 (colour = id, as in the frames)"),
               Line2D([], [], color="0.25", lw=1, label="past paths up to t0")]
    colours = row_colours(trajectories or {})
    for name, wxy in world.items():
        gt = name.startswith("ground truth")
        col, ls = colours[name], "--" if gt else "-"
        moved = float(np.linalg.norm(wxy[-1] - [ex, ey]))
        label = f"{name} ({moved:.1f} m in {len(wxy) * 0.1:.1f} s)"
        ax.plot(wxy[:, 0], wxy[:, 1], ls=ls, color=col, lw=1.8, zorder=6 if gt else 5, label=label)
        ax.plot(wxy[9::10, 0], wxy[9::10, 1], "o", ms=3, color=col, zorder=6)
        ax.plot(wxy[-1, 0], wxy[-1, 1], "x", ms=7, mew=2, color=col, zorder=7)
        handles.append(Line2D([], [], ls=ls, color=col, lw=1.8, label=label))
    handles += [Line2D([], [], ls="", marker="", label=f"{name}: no trajectory decoded at this keyframe") for name in missing]
    if world:
        handles += [Line2D([], [], ls="", marker="o", ms=3, color="0.3", label="dots: every 1 s after t0"),
                    Line2D([], [], ls="", marker="x", ms=7, mew=2, color="0.3", label="cross: last waypoint (t0 + 6.4 s)")]
    ax.legend(handles=handles, fontsize=6.5, loc="upper center", bbox_to_anchor=(0.5, -0.01), ncol=2, frameon=False)
    bar = _scale_bar_m(radius_m)
    ax.add_artist(AnchoredSizeBar(ax.transData, bar, f"{bar:.0f} m", "lower right", pad=0.4, frameon=True,
                                  size_vertical=0.3, fontproperties={"size": 7}))
    ax.set_xlim(ex - radius_m, ex + radius_m)
    ax.set_ylim(ey - radius_m, ey + radius_m)
    ax.set_aspect("equal")
    ax.set_xticks([])
    ax.set_yticks([])
    return radius_m


def draw_speeds(ax, trajectories: dict[str, np.ndarray], dt: float = 0.1) -> None:
    """Speed (m/s) of each (M, 2) trajectory against time after t0 (s), with the App. B.1 stop threshold."""
    from admemo.geometry import METRICS, speeds_from_waypoints
    colours = row_colours(trajectories)
    for name, tr in trajectories.items():
        if tr is None or not np.isfinite(tr).all():
            continue
        gt = name.startswith("ground truth")
        v = speeds_from_waypoints(np.asarray(tr, np.float64), dt)
        ax.plot(dt * np.arange(1, len(v) + 1), v, ls="--" if gt else "-", color=colours[name], lw=1.5, label=name)
    ax.axhline(METRICS.v_stop_mps, color="0.5", lw=0.8, ls=":")
    ax.text(0.1, METRICS.v_stop_mps, f" stop: < {METRICS.v_stop_mps} m/s for >= {METRICS.min_duration_s} s (App. B.1)",
            fontsize=6, va="bottom", color="0.35")
    ax.set(xlabel="time after t0 (s)", ylabel="speed (m/s)", title="speed of each trajectory")
    ax.set_ylim(bottom=0)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=6, loc="upper left")


def wrap(text: str, width: int = TEXT_WIDTH, indent: str = "") -> list[str]:
    """Lines of at most ``width`` characters, broken at spaces only (a word longer than a line gets its own line)."""
    return textwrap.wrap(text, width, subsequent_indent=indent, break_long_words=False, break_on_hyphens=False) or [""]


def text_panel(clip, kf: int, width: int = TEXT_WIDTH, max_lines: int = TEXT_LINES) -> str:
    """The memory up to keyframe ``kf`` (newest first, ages relative to it) and the full question with options."""
    q_lines: list[str] = []
    if clip.mcq:
        q = clip.mcq
        t_q = clip.ego.t_s[clip.vqa_index] if clip.vqa_index is not None else float("nan")
        q_lines = [""] + wrap(f"QUESTION (asked at the end of the clip, t = {t_q:.1f} s):", width) + wrap(q.question, width)
        for i, o in enumerate(q.options):
            mark = "  <- correct" if i in q.correct else ""
            q_lines += wrap(f"{q.letter(i)}. {o}{mark}", width, indent="   ")
    kfs = clip.keyframes
    t0 = clip.ego.t_s[kfs[kf].index]
    head = wrap(f"WRITTEN at t0 = {t0:.1f} s (curated): {kfs[kf].memory}", width, indent="   ") + [""] + wrap(
        "MEMORY the prompt at t0 sees (curated, newest first, one entry per earlier keyframe):", width)
    budget = max_lines - len(q_lines) - len(head) - 1
    mem: list[str] = []
    shown = 0
    for k in kfs[:kf][::-1]:
        entry = wrap(f"[-{t0 - clip.ego.t_s[k.index]:.1f}s] {k.memory}", width, indent="   ")
        if len(mem) + len(entry) > budget:
            break
        mem += entry
        shown += 1
    if kf == 0:
        mem.append("(none: first keyframe)")
    elif shown < kf:
        mem.append(f"... {kf - shown} older entries not shown")
    return "\n".join(head + mem + q_lines)


def clip_figure(clip, out: Path, n_frames: int = 4, trajectories_at: dict | None = None, at_keyframe: int | None = None,
                title: str | None = None) -> Path:
    """Draw the figure for keyframe ``at_keyframe`` (default: :func:`choose_keyframe` without predictions).

    trajectories_at: name -> (64, 2) predicted waypoints (ego frame at that keyframe, m), drawn with the
    ground truth. Returns ``out``.
    """
    import matplotlib.pyplot as plt
    fig = make_clip_figure(clip, n_frames, trajectories_at, at_keyframe, title)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return Path(out)


def camera_panels(clip, kf: int, n: int = 4) -> list[tuple]:
    """(camera, time s, is t0) of the ``n`` camera panels at keyframe ``kf``.

    One camera: its frames at the ``n`` keyframes up to ``kf``. Several: the front camera at the
    previous keyframes and at t0, then every other camera at t0 (a side camera shows the cross
    traffic the memory talks about), at most ``n`` panels.
    """
    def t_of(k):
        return float(clip.ego.t_s[clip.keyframes[k].index])

    front = clip.camera()
    others = [c for c in clip.cameras if c.name != front.name][: max(0, n - 1)]
    n_front = n - len(others)
    panels = [(front, t_of(k), k == kf) for k in range(max(0, kf - n_front + 1), kf + 1)]
    return panels + [(c, t_of(kf), True) for c in others]


def make_clip_figure(clip, n_frames: int = 4, trajectories_at: dict | None = None, at_keyframe: int | None = None,
                     title: str | None = None):
    """The matplotlib ``Figure`` that :func:`clip_figure` saves."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    kfs = clip.keyframes
    kf = choose_keyframe(clip) if at_keyframe is None else int(at_keyframe)
    if not 0 <= kf < len(kfs):
        raise ValueError(f"clip {clip.clip_id!r}: keyframe {kf} out of range (it has {len(kfs)})")
    fig = plt.figure(figsize=(16, 8.2))
    gs = fig.add_gridspec(2, 3, width_ratios=[1.25, 1.1, 1.35], height_ratios=[1, 1])
    if not 1 <= n_frames <= 6:
        raise ValueError(f"n_frames must be 1..6 camera panels, got {n_frames}")
    sub = gs[0, 1].subgridspec((n_frames + 1) // 2, 2, wspace=0.05, hspace=0.25)
    arr, go = ego_wait(clip)
    for i, (cam, t, is_t0) in enumerate(camera_panels(clip, kf, n_frames)):
        ax = fig.add_subplot(sub[i // 2, i % 2])
        j = int(cam.indices_at_or_before([t], clip_id=clip.clip_id)[0])  # never a later frame
        ax.imshow(decode_frame(clip.clip_id, cam, j))
        short = cam.name.removeprefix("camera_").removesuffix("_120fov")
        ax.set_title(f"{short}, t = {t:.1f} s" + (" (t0)" if is_t0 else ""), fontsize=7,
                     fontweight="bold" if is_t0 else "normal")
        ax.axis("off")
    t0 = clip.ego.t_s[kfs[kf].index]
    traj = {"ground truth": kfs[kf].future_xy_m, **(trajectories_at or {})}
    ax = fig.add_subplot(gs[:, 0])
    draw_bev(ax, clip, kfs[kf].index, traj)
    wait = "" if arr is None else f"; ego arrived {arr:.1f} s" + ("" if go is None else f", departs {go:.1f} s")
    ax.set_title(f"bird's-eye view at t0 = {t0:.1f} s\n(world frame, x right, y up, centred on the ego{wait})", fontsize=8)
    draw_speeds(fig.add_subplot(gs[1, 1]), traj)
    ax = fig.add_subplot(gs[:, 2])
    ax.axis("off")
    txt, size = text_panel(clip, kf, 50, 44), 8.8  # large print while it fits, else the dense layout
    if "older entries not shown" in txt:
        txt, size = text_panel(clip, kf), 6.6
    ax.text(0, 1, txt, va="top", ha="left", fontsize=size, family="monospace", transform=ax.transAxes)
    fig.suptitle(title or f"clip {clip.clip_id}, keyframe {kf} of {len(kfs)}", fontsize=10)
    fig.tight_layout()
    return fig


def qualitative_figure(clip, predictions: dict[str, np.ndarray], out: Path) -> Path:
    """The paper-style qualitative figure: the moment where the rows differ most (:func:`choose_keyframe`).

    predictions: row name -> (n_keyframes, 64, 2) one trajectory per keyframe of ``clip`` (e.g. each
    row's most likely rollout), ego frame, m; NaN rows where a row has none.
    """
    kf = choose_keyframe(clip, predictions)
    at = {name: np.asarray(p[kf]) if np.isfinite(p[kf]).all() else None for name, p in predictions.items()}
    return clip_figure(clip, out, trajectories_at=at, at_keyframe=kf,
                       title=f"clip {clip.clip_id}: most likely trajectory of each row at keyframe {kf} "
                             f"(where the rows differ most while the ego waits)")


def most_likely_trajectories(pred: dict, rows: np.ndarray) -> np.ndarray:
    """(len(rows), M, 2) the most likely rollout (highest total log-probability among the decoded ones)
    of each of the predictions-file ``rows`` (keys ``pred_xy`` (N, K, M, 2), ``logp`` (N, K),
    ``pred_valid`` (N, K)); NaN where no rollout of a row decoded with a finite log-probability."""
    xy = np.asarray(pred["pred_xy"], np.float64)[rows]
    lp = np.asarray(pred["logp"], np.float64)[rows]
    valid = np.asarray(pred["pred_valid"], bool)[rows] if "pred_valid" in pred else np.ones(lp.shape, bool)
    lp = np.where(valid & np.isfinite(lp), lp, -np.inf)
    out = xy[np.arange(len(rows)), np.argmax(lp, 1)]
    out[~np.isfinite(lp).any(1)] = np.nan
    return out
