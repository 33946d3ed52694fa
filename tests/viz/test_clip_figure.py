"""The qualitative figure: the moment it picks, trajectories in the BEV, scale bar and legend, the full question."""

from __future__ import annotations

import dataclasses
import re

import numpy as np
import pytest

from admemo.schema import read_clips
from admemo.trajectory.frames import ego_to_world
from admemo.viz.clip_figure import TEXT_WIDTH, choose_keyframe, ego_wait, make_clip_figure, qualitative_figure, text_panel


@pytest.fixture(scope="module")
def clip(tiny_data):
    clips = list(read_clips(tiny_data / "test.parquet")) + list(read_clips(tiny_data / "rl.parquet"))
    return max(clips, key=lambda c: c.meta.get("cowait_s", 0))


def _gt(clip):
    return np.stack([k.future_xy_m for k in clip.keyframes])


def _wait_candidates(clip):
    arr, go = ego_wait(clip)
    t = np.array([clip.ego.t_s[k.index] for k in clip.keyframes])
    departs = np.linalg.norm(_gt(clip)[:, -1], axis=-1) >= 2.0
    return np.flatnonzero((t >= arr) & (t < go) & departs)


def test_choose_keyframe_just_before_the_ego_goes_and_where_rows_differ(clip):
    arr, go = clip.meta["arrivals"]["ego"], clip.meta["goes"]["ego"]
    cand = _wait_candidates(clip)
    assert len(cand) >= 2
    k = choose_keyframe(clip)  # no predictions: the last waiting keyframe, just before the departure
    assert k == cand[-1] and arr <= clip.ego.t_s[clip.keyframes[k].index] < go
    assert clip.ego.t_s[clip.keyframes[k + 1].index] >= go
    gt = _gt(clip)
    other = gt.copy()
    j = cand[0]
    other[j] += 3.0  # this row departs from the ground truth only at keyframe j ...
    far = gt.copy()
    far[0] += 50.0  # ... and another only before the ego arrives (not a candidate)
    assert choose_keyframe(clip, {"a": gt, "b": other, "c": far}) == j
    with pytest.raises(ValueError, match="keyframes"):
        choose_keyframe(clip, {"a": gt[:-1]})


def test_figure_shows_trajectories_scale_bar_legend_and_full_question(clip, tmp_path):
    from mpl_toolkits.axes_grid1.anchored_artists import AnchoredSizeBar

    gt = _gt(clip)
    stay = np.zeros_like(gt)
    preds = {"row A": gt + 0.2, "row B": stay}
    k = choose_keyframe(clip, preds)
    fig = make_clip_figure(clip, trajectories_at={n: p[k] for n, p in preds.items()}, at_keyframe=k)
    bev = next(ax for ax in fig.axes if ax.get_title().startswith("bird's-eye view"))
    idx = clip.keyframes[k].index
    want = ego_to_world(preds["row A"][k], clip.ego.xyz_m[idx, :2], clip.ego.yaw_rad[idx])
    lines = {ln.get_label(): ln for ln in bev.get_lines()}
    row_a = next(ln for lab, ln in lines.items() if lab.startswith("row A"))
    np.testing.assert_allclose(np.c_[row_a.get_xdata(), row_a.get_ydata()], want)
    assert any(lab.startswith("ground truth") for lab in lines)
    x0, x1 = bev.get_xlim()
    assert x0 < want[:, 0].min() and want[:, 0].max() < x1  # the trajectory is inside the view
    bars = [a for a in bev.artists if isinstance(a, AnchoredSizeBar)]
    assert len(bars) == 1 and bars[0].txt_label.get_text().endswith(" m")
    legend = [t.get_text() for t in bev.get_legend().get_texts()]
    for needle in ("ego at t0", "other vehicles", "past paths", "ground truth", "row A", "row B", "every 1 s", "last waypoint"):
        assert any(needle in t for t in legend), needle
    speeds = next(ax for ax in fig.axes if ax.get_ylabel() == "speed (m/s)")
    assert speeds.get_xlabel() == "time after t0 (s)"
    text = " ".join(t.get_text() for ax in fig.axes for t in ax.texts)
    flat = " ".join(text.split())
    assert " ".join(clip.mcq.question.split()) in flat  # the whole question, no word cut
    for o in clip.mcq.options:
        assert " ".join(o.split()) in flat
    out = qualitative_figure(clip, preds, tmp_path / "q.png")
    assert out.stat().st_size > 20_000


def test_text_panel_wraps_at_words_and_keeps_the_question(clip):
    long_word = "x" * (TEXT_WIDTH + 10)
    q = clip.mcq.question + " " + " ".join(["arrival-order"] * 40) + " " + long_word
    kfs = tuple(dataclasses.replace(k, memory=f"{k.memory} " + "the left car waits at its stop line " * 5) for k in clip.keyframes)
    c = dataclasses.replace(clip, mcq=dataclasses.replace(clip.mcq, question=q), keyframes=kfs)
    panel = text_panel(c, len(c.keyframes) - 1)
    lines = panel.split("\n")
    assert all(len(ln) <= TEXT_WIDTH or ln.strip() == long_word for ln in lines)
    body = panel[panel.index("QUESTION"):].split("\n", 1)[1]
    assert " ".join(q.split()) in " ".join(body.split())
    assert re.search(r"\barrival-\s", panel) is None  # never broken at the hyphen
    assert len(lines) <= 60  # older memory entries make room, the question stays
    assert "older entries not shown" in panel


def test_most_likely_trajectories_by_hand():
    from admemo.viz.clip_figure import most_likely_trajectories

    xy = np.arange(3 * 2 * 4 * 2, dtype=float).reshape(3, 2, 4, 2)  # (N=3, K=2, M=4, 2)
    logp = np.array([[-1.0, -2.0], [np.nan, -5.0], [-1.0, -0.5]])
    valid = np.array([[True, True], [True, True], [False, False]])
    out = most_likely_trajectories({"pred_xy": xy, "logp": logp, "pred_valid": valid}, np.array([0, 1, 2]))
    np.testing.assert_array_equal(out[0], xy[0, 0])  # highest log-prob
    np.testing.assert_array_equal(out[1], xy[1, 1])  # a NaN log-prob never wins
    assert np.isnan(out[2]).all()  # nothing decoded


def test_camera_panels_never_after_t0(clip):
    from admemo.viz.clip_figure import camera_panels

    k = choose_keyframe(clip)
    t0 = clip.ego.t_s[clip.keyframes[k].index]
    panels = camera_panels(clip, k, 4)
    assert len(panels) == 4 and all(t <= t0 + 1e-9 for _, t, _ in panels)
    names = [c.name for c, _, _ in panels]
    assert names[0] == clip.camera().name and set(names) == {c.name for c in clip.cameras}
    one = dataclasses.replace(clip, cameras=(clip.camera(),))
    assert [t for _, t, _ in camera_panels(one, k, 4)] == [clip.ego.t_s[clip.keyframes[j].index] for j in range(k - 3, k + 1)]


def test_nothing_decoded_gives_the_moment_just_before_the_ego_goes(clip):
    nan = np.full_like(_gt(clip), np.nan)
    assert choose_keyframe(clip, {"a": nan, "b": nan}) == choose_keyframe(clip) == _wait_candidates(clip)[-1]
