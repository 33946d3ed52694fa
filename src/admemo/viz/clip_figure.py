"""Figures of a clip: camera frames, bird's-eye view (top-down) and the memory timeline."""

from __future__ import annotations

import textwrap
from pathlib import Path

import numpy as np

from admemo.sim.render import decode_image, vehicle_color


def draw_bev(ax, clip, index: int, trajectories: dict[str, np.ndarray] | None = None, radius_m: float = 30.0):
    """Top-down view at timeline ``index`` (world frame, ego-centred): boxes, past paths, trajectories.

    trajectories: name -> (64, 2) waypoints in the ego frame at ``index``.
    """
    from matplotlib.patches import Polygon

    from admemo.metrics.core import box_corners
    from admemo.trajectory.frames import ego_to_world

    e = clip.ego
    ex, ey = e.xyz_m[index, :2]
    m = clip.meta
    if "box_half_m" in m:  # the embedded world's roads
        w = m["lane_width_m"]
        ax.add_patch(Polygon([[-w, -200], [w, -200], [w, 200], [-w, 200]], color="0.8", zorder=0))
        ax.add_patch(Polygon([[-200, -w], [200, -w], [200, w], [-200, w]], color="0.8", zorder=0))
    ax.plot(e.xyz_m[: index + 1, 0], e.xyz_m[: index + 1, 1], color="k", lw=1)
    boxes = [("ego", e.xyz_m[index, :2], e.yaw_rad[index], (4.8, 2.0, 1.7), np.array([40, 40, 40]))]
    a = clip.agents
    for j in range(a.num):
        if a.valid[j, index]:
            boxes.append((a.ids[j], a.xyz_m[j, index, :2], a.yaw_rad[j, index], a.size_lwh_m[j], vehicle_color(a.ids[j])))
            v = a.valid[j, : index + 1]
            ax.plot(a.xyz_m[j, : index + 1][v, 0], a.xyz_m[j, : index + 1][v, 1], color=vehicle_color(a.ids[j]) / 255, lw=0.8)
    for name, xy, yaw, lwh, col in boxes:
        c = box_corners(np.asarray(xy), np.asarray(yaw), tuple(lwh))[:4, :2]
        ax.add_patch(Polygon(c[[0, 1, 3, 2]], color=col / 255, zorder=3))
        ax.text(xy[0], xy[1] + 2.5, name, fontsize=6, ha="center", zorder=4)
    for k, (name, traj) in enumerate((trajectories or {}).items()):
        wxy = ego_to_world(np.asarray(traj), np.array([ex, ey]), e.yaw_rad[index])
        ax.plot(wxy[:, 0], wxy[:, 1], lw=1.5, label=name, zorder=5, color=f"C{k}")
    if trajectories:
        ax.legend(fontsize=6, loc="lower left")
    ax.set_xlim(ex - radius_m, ex + radius_m)
    ax.set_ylim(ey - radius_m, ey + radius_m)
    ax.set_aspect("equal")
    ax.set_xticks([])
    ax.set_yticks([])


def clip_figure(clip, out: Path, n_frames: int = 4, trajectories_at: dict | None = None, at_keyframe: int | None = None) -> Path:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    kfs = clip.keyframes
    pick = np.linspace(0, len(kfs) - 1, n_frames).round().astype(int) if at_keyframe is None else \
        np.clip(np.arange(at_keyframe - n_frames + 1, at_keyframe + 1), 0, len(kfs) - 1)
    cam = clip.camera()
    fig = plt.figure(figsize=(13, 6.5))
    gs = fig.add_gridspec(2, n_frames + 2)
    for i, k in enumerate(pick):
        ax = fig.add_subplot(gs[0, i])
        ax.imshow(decode_image(cam.images[cam.index_at(clip.ego.t_s[kfs[k].index])]))
        ax.set_title(f"keyframe {k} (t={clip.ego.t_s[kfs[k].index]:.1f}s)", fontsize=8)
        ax.axis("off")
    ax = fig.add_subplot(gs[1, :2])
    idx = kfs[pick[-1]].index
    traj = {"ground truth": kfs[pick[-1]].future_xy_m}
    traj.update(trajectories_at or {})
    draw_bev(ax, clip, idx, traj)
    ax.set_title("bird's-eye view", fontsize=8)
    ax = fig.add_subplot(gs[:, n_frames:])
    ax.axis("off")
    t_end = clip.ego.t_s[kfs[pick[-1]].index]
    lines = []
    for k in kfs[: pick[-1] + 1][::-1][:14]:
        lines += textwrap.wrap(f"[-{t_end - clip.ego.t_s[k.index] + 0.4:.1f}s] {k.memory}", 60)
    txt = "\n".join(lines)
    if clip.mcq:
        q = clip.mcq
        txt += "\n\nQ: " + "\n".join(textwrap.wrap(q.question[-160:], 60)) + "\n" + "\n".join(
            f"{q.letter(i)}. {o}" + (" *" if i in q.correct else "") for i, o in enumerate(q.options))
    ax.text(0, 1, txt, va="top", fontsize=6.5, family="monospace")
    ax.set_title("memory (newest first) and question", fontsize=8)
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return Path(out)
