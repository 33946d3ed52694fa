"""f-theta and pinhole projection, quaternion helpers (hand-computed points, round trips)."""

from __future__ import annotations

import numpy as np
import pytest

from admemo.geometry.ftheta import (ftheta_project, ftheta_unproject, pinhole_project, poly, project, rig_to_camera,
                                    scale_ftheta, unproject)
from admemo.geometry.quaternion import from_yaw, slerp, to_matrix, yaw_of
from admemo.schema.clip import CameraIntrinsics

FW = (0.0, 30.0, 0.0, -2.0, 0.0)


def _bw(fw=FW, tmax=1.2):
    th = np.linspace(0, tmax, 400)
    return tuple(np.polynomial.polynomial.polyfit(poly(fw, th), th, 4))


def test_known_points():
    # on the optical axis: the principal point
    np.testing.assert_allclose(ftheta_project([0, 0, 5.0], 31.5, 23.5, FW), [31.5, 23.5])
    # 45 degrees to the right: r = 30*(pi/4) - 2*(pi/4)^3 px along +u
    r = 30 * np.pi / 4 - 2 * (np.pi / 4) ** 3
    np.testing.assert_allclose(ftheta_project([2.0, 0, 2.0], 31.5, 23.5, FW), [31.5 + r, 23.5], atol=1e-12)
    # 30 degrees straight down (+v)
    t = np.pi / 6
    np.testing.assert_allclose(ftheta_project([0, np.sin(t), np.cos(t)], 0, 0, FW), [0, 30 * t - 2 * t ** 3], atol=1e-12)
    # the pinhole for comparison
    np.testing.assert_allclose(pinhole_project([1.0, -0.5, 2.0], 100, 100, 50, 40), [100, 15])


def test_round_trip_with_a_fitted_inverse():
    bw = _bw()
    rng = np.random.default_rng(0)
    theta = rng.uniform(0, 1.1, 200)
    phi = rng.uniform(-np.pi, np.pi, 200)
    rays = np.stack([np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi), np.cos(theta)], -1)
    uv = ftheta_project(rays * 7.0, 31.5, 23.5, FW)
    back = ftheta_unproject(uv, 31.5, 23.5, bw)
    ang = np.arccos(np.clip(np.sum(back * rays, -1), -1, 1))
    assert ang.max() < 2e-3  # the degree-4 inverse fit is good to ~1e-3 rad
    np.testing.assert_allclose(ftheta_project(back, 31.5, 23.5, FW), uv, atol=0.05)


def test_dispatch_on_the_camera_model_and_scaling():
    bw = _bw()
    k = CameraIntrinsics(64, 48, 30.0, 30.0, 31.5, 23.5, model="ftheta", fw_poly=FW, bw_poly=bw,
                         rig_quat_xyzw=(0.5, -0.5, 0.5, -0.5), rig_xyz_m=(1.7, 0, 1.4))
    p = np.array([0.3, -0.2, 4.0])
    np.testing.assert_allclose(project(k, p), ftheta_project(p, 31.5, 23.5, FW))
    ray = unproject(k, project(k, p))
    np.testing.assert_allclose(ray, p / np.linalg.norm(p), atol=2e-3)
    # resizing the image by s: the same ray lands at s times the pixel offset
    cx2, cy2, fw2, bw2 = scale_ftheta(31.5, 23.5, FW, bw, 0.5)
    np.testing.assert_allclose(ftheta_project(p, cx2, cy2, fw2), 0.5 * ftheta_project(p, 31.5, 23.5, FW), atol=1e-12)
    np.testing.assert_allclose(ftheta_unproject(0.5 * ftheta_project(p, 31.5, 23.5, FW), cx2, cy2, bw2),
                               ftheta_unproject(ftheta_project(p, 31.5, 23.5, FW), 31.5, 23.5, bw), atol=1e-12)


def test_extrinsics_forward_camera():
    # camera z forward, x right, y down mounted 1.7 m ahead: a rig point 10 m ahead is on the optical axis
    R = np.array([[0, 0, 1], [-1, 0, 0], [0, -1, 0]], float)
    q = np.array([0.5, -0.5, 0.5, -0.5])  # the quaternion of R, worked by hand (w = sqrt(1 + trace)/2 = 1/2)
    np.testing.assert_allclose(to_matrix(q), R, atol=1e-12)
    np.testing.assert_allclose(rig_to_camera([11.7, 0, 1.4], q, (1.7, 0, 1.4)), [0, 0, 10], atol=1e-12)
    np.testing.assert_allclose(rig_to_camera([11.7, 1.0, 0.4], q, (1.7, 0, 1.4)), [-1, 1, 10], atol=1e-12)  # left, below


def test_quaternion_helpers_against_scipy():
    transform = pytest.importorskip("scipy.spatial.transform")
    Rotation, Slerp = transform.Rotation, transform.Slerp
    rng = np.random.default_rng(1)
    q0, q1 = Rotation.random(2, random_state=2).as_quat()
    for u in rng.uniform(0, 1, 5):
        want = Slerp([0, 1], Rotation.from_quat([q0, q1]))([u]).as_matrix()[0]
        np.testing.assert_allclose(to_matrix(slerp(q0, q1, u)), want, atol=1e-9)
    np.testing.assert_allclose(to_matrix(slerp(q0, -q1, 0.3)), to_matrix(slerp(q0, q1, 0.3)), atol=1e-12)  # short way
    np.testing.assert_allclose(slerp(q0, q0, 0.5), q0 / np.linalg.norm(q0), atol=1e-12)  # equal ends
    assert yaw_of(to_matrix(from_yaw(2.9))) == pytest.approx(2.9)
    yaw = yaw_of(to_matrix(slerp(from_yaw(3.0), from_yaw(-3.0), 0.5)))  # across +-pi: the short way, through pi
    assert abs(abs(yaw) - np.pi) < 1e-9
