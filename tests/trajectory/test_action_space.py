import numpy as np
import pytest

from admemo.trajectory import (HistoryTokenizer, UnicycleActionSpace, ego_to_world, heading_vectors,
                               speeds_from_waypoints, world_to_ego, yaw_from_positions)


def random_trajectories(n, seed=0):
    rng = np.random.default_rng(seed)
    sp = UnicycleActionSpace()
    v0 = rng.uniform(0, 18, n)
    a = rng.uniform(-4, 3, (n, 64))
    k = rng.uniform(-0.1, 0.1, (n, 64)) * (rng.random((n, 1)) < 0.5)
    return sp.action_to_traj(np.stack([a, k], -1), v0), v0


def test_exact_inverse():
    sp = UnicycleActionSpace()
    xy, v0 = random_trajectories(500)
    np.testing.assert_allclose(sp.action_to_traj(sp.traj_to_action(xy, v0), v0), xy, atol=1e-9)


def test_token_roundtrip_bound():
    sp = UnicycleActionSpace()
    xy, v0 = random_trajectories(4000, seed=1)
    tok = sp.encode(xy, v0)
    assert tok.shape == (4000, 128) and tok.min() >= 0 and tok.max() < sp.n_bins
    err = np.linalg.norm(sp.decode(tok, v0) - xy, axis=-1)
    assert err.max() < 1e-3  # the bound stated in the module docstring


def test_closed_loop_encoding_beats_open_loop():
    sp = UnicycleActionSpace(n_bins=64)
    xy, v0 = random_trajectories(300, seed=2)
    closed = np.linalg.norm(sp.decode(sp.encode(xy, v0), v0) - xy, axis=-1).max()
    act = sp.traj_to_action(xy, v0)
    open_tok = np.stack([sp.accel_bins.quantize(act[..., 0]), sp.curv_bins.quantize(act[..., 1])], -1).reshape(300, -1)
    opened = np.linalg.norm(sp.decode(open_tok, v0) - xy, axis=-1).max()
    assert closed < opened


def test_coarse_space_interpolates_to_64():
    sp = UnicycleActionSpace(stride=4, n_bins=256)
    t = np.arange(1, 65) * 0.1
    xy = np.stack([8 * t + 0.5 * t**2, 0.02 * t**3], 1)  # smooth: accelerating, gently curving
    out = sp.decode(sp.encode(xy, 8.0), 8.0)
    assert out.shape == (64, 2) and sp.n_tokens == 32
    assert np.linalg.norm(out - xy, axis=-1).max() < 0.15


def test_out_of_range_token_raises():
    sp = UnicycleActionSpace(n_bins=10)
    with pytest.raises(ValueError):
        sp.decode(np.full(128, 10), 0.0)


def test_history_tokens_roundtrip():
    h = HistoryTokenizer(n_poses=16, stride=1, n_bins=1000)
    t = np.arange(-15, 1) * 0.1
    hist = np.stack([10 * t, 0.3 * t**2], 1)
    back = h.decode(h.encode(hist))
    assert back.shape == (16, 2) and np.allclose(back[-1], 0)
    assert np.abs(back - hist).max() < 15 * 0.5 * 4.0 / 999 + 1e-9  # <= n_deltas half-bins
    assert h.current_speed(hist) == pytest.approx(10.0 * np.hypot(1, 0.006), rel=1e-2)
    h4 = HistoryTokenizer(stride=4, n_bins=100, dx_range=(-1, 10), dy_range=(-3, 3))
    assert h4.n_deltas == 3 and h4.decode(h4.encode(hist)).shape == (4, 2)


def test_frames_roundtrip_and_kinematics():
    rng = np.random.default_rng(0)
    xy = rng.normal(size=(5, 10, 2))
    o, yaw = rng.normal(size=(5, 2)), rng.uniform(-3, 3, 5)
    np.testing.assert_allclose(ego_to_world(world_to_ego(xy, o, yaw), o, yaw), xy, atol=1e-12)
    e = world_to_ego(np.array([[1.0, 1.0]]), np.array([1.0, 0.0]), np.pi / 2)
    np.testing.assert_allclose(e, [[1.0, 0.0]], atol=1e-12)  # 1 m ahead when facing +y
    w = np.array([[1.0, 0.0], [1.0, 0.0], [1.0, 1.0]])
    np.testing.assert_allclose(speeds_from_waypoints(w, 0.1), [10, 0, 10])
    np.testing.assert_allclose(yaw_from_positions(w), [0, 0, np.pi / 2])  # held while standing
    c, s = heading_vectors(w)
    np.testing.assert_allclose(np.arctan2(s, c), yaw_from_positions(w))
