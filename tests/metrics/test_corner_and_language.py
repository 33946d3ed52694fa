import numpy as np
import pytest

from admemo.geometry import box_corners_3d as box_corners
from admemo.metrics import compute_metrics, decode_success_rate, mcq_accuracy, mcq_correct


def test_box_corners():
    c = box_corners(np.array([1.0, 2.0]), np.array(np.pi / 2), (4.0, 2.0, 1.5))
    assert c.shape == (8, 3)
    np.testing.assert_allclose(sorted(map(tuple, np.round(c[:4, :2], 9))), sorted([(0, 4), (2, 4), (0, 0), (2, 0)]), atol=1e-9)
    assert set(np.round(c[:, 2], 9)) == {0.0, 1.5}


def test_corner_distance_hand():
    gt = np.stack([np.arange(1, 5) * 1.0, np.zeros(4)], 1)[None]  # heading 0
    pred = gt.copy()[:, None]
    pred[..., 1] += 0.5  # pure lateral offset of 0.5 m, same heading -> every corner 0.5 m off
    zeros = np.zeros((1, 1, 4))
    assert compute_metrics(pred, gt, pred_yaw=zeros, gt_yaw=zeros[0])["corner"] == pytest.approx(0.5, rel=1e-6)
    # from positions, the first step of pred (origin -> (1, 0.5)) is turned, so its corners move further
    assert compute_metrics(pred, gt)["corner"] > 0.5
    # given yaws: a 90 degree rotation about the same centre; corners (+-2.4, +-1) move by |R - I| o
    gy = np.zeros((1, 4))
    py = np.full((1, 1, 4), np.pi / 2)
    r = compute_metrics(gt[:, None], gt, pred_yaw=py, gt_yaw=gy)["corner"]
    expect = np.sqrt(2) * np.hypot(2.4, 1.0)
    assert r == pytest.approx(expect, rel=1e-5)


def test_corner_min_is_per_corner_and_timestep():
    gt = np.stack([np.arange(1, 3) * 1.0, np.zeros(2)], 1)[None]
    pred = np.repeat(gt[:, None], 2, 1)
    pred[0, 0, 0, 1] += 1.0  # rollout 0 wrong at step 0, rollout 1 wrong at step 1
    pred[0, 1, 1, 1] += 1.0
    yaw = np.zeros((1, 2, 2))
    assert compute_metrics(pred, gt, pred_yaw=yaw, gt_yaw=np.zeros((1, 2)))["corner"] == pytest.approx(0.0, abs=1e-6)


def test_mcq_with_ties_and_unparsed():
    correct = np.array([[True, False, True], [False, True, False]])
    chosen = np.array([[0, 2, 1, -1], [1, 1, 0, 5]])
    assert mcq_correct(chosen, correct).tolist() == [[True, True, False, False], [True, True, False, False]]
    assert mcq_accuracy(chosen, correct) == pytest.approx(0.5)
    assert np.isnan(mcq_accuracy(np.zeros((0, 2), int), np.zeros((0, 3), bool)))
    assert decode_success_rate([True, False, True, True]) == pytest.approx(0.75)
