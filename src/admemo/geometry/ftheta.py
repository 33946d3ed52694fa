"""Camera projection for the two camera models of :class:`~admemo.schema.clip.CameraIntrinsics`.

- ``pinhole`` (the embedded world): ``u = cx + fx x/z``, ``v = cy + fy y/z``.
- ``ftheta`` (PhysicalAI-AV, NVIDIA's f-theta fisheye): with ``theta`` the angle between the ray and
  the optical axis and ``r`` the pixel distance from the principal point (cx, cy),
  ``r = fw(theta) = sum_k fw_poly[k] theta^k`` (forward, rad -> px) and
  ``theta = bw(r) = sum_k bw_poly[k] r^k`` (backward, px -> rad); the two are fitted inverses of
  each other in the calibration, so a round trip is exact only to the fit's accuracy.

Camera frame (both models): x right, y down, z along the optical axis (OpenCV). Points are
``(..., 3)`` in metres; pixels ``(..., 2)`` (u right, v down). Points behind the camera (z <= 0 for
the pinhole; theta beyond the calibrated range is not checked for f-theta) give NaN for the pinhole.
The sensor-to-rig extrinsics (``rig_quat_xyzw``, ``rig_xyz_m``) map camera-frame points into the rig
frame (x forward, y left, z up): ``p_rig = R(q) p_cam + t``.
"""

from __future__ import annotations

import numpy as np

from admemo.geometry.quaternion import to_matrix


def poly(coeffs, x) -> np.ndarray:
    """sum_k coeffs[k] x^k (Horner), elementwise."""
    out = np.zeros_like(np.asarray(x, dtype=np.float64))
    for c in reversed(tuple(coeffs)):
        out = out * x + c
    return out


def ftheta_project(pts_cam, cx: float, cy: float, fw_poly) -> np.ndarray:
    """(..., 3) camera-frame points -> (..., 2) pixels with the forward polynomial (theta -> r)."""
    p = np.asarray(pts_cam, dtype=np.float64)
    rho = np.hypot(p[..., 0], p[..., 1])
    theta = np.arctan2(rho, p[..., 2])
    r = poly(fw_poly, theta)
    safe = np.where(rho > 0, rho, 1.0)
    return np.stack([cx + r * p[..., 0] / safe, cy + r * p[..., 1] / safe], -1)


def ftheta_unproject(uv, cx: float, cy: float, bw_poly) -> np.ndarray:
    """(..., 2) pixels -> (..., 3) unit rays in the camera frame with the backward polynomial (r -> theta)."""
    uv = np.asarray(uv, dtype=np.float64)
    du, dv = uv[..., 0] - cx, uv[..., 1] - cy
    r = np.hypot(du, dv)
    theta = poly(bw_poly, r)
    safe = np.where(r > 0, r, 1.0)
    s = np.sin(theta)
    return np.stack([s * du / safe, s * dv / safe, np.cos(theta)], -1)


def pinhole_project(pts_cam, fx: float, fy: float, cx: float, cy: float) -> np.ndarray:
    p = np.asarray(pts_cam, dtype=np.float64)
    z = np.where(p[..., 2] > 0, p[..., 2], np.nan)
    return np.stack([cx + fx * p[..., 0] / z, cy + fy * p[..., 1] / z], -1)


def pinhole_unproject(uv, fx: float, fy: float, cx: float, cy: float) -> np.ndarray:
    uv = np.asarray(uv, dtype=np.float64)
    d = np.stack([(uv[..., 0] - cx) / fx, (uv[..., 1] - cy) / fy, np.ones(uv.shape[:-1])], -1)
    return d / np.linalg.norm(d, axis=-1, keepdims=True)


def project(intr, pts_cam) -> np.ndarray:
    """(..., 3) camera-frame points -> (..., 2) pixels for either model of ``intr`` (CameraIntrinsics)."""
    if getattr(intr, "model", "pinhole") == "ftheta":
        return ftheta_project(pts_cam, intr.cx, intr.cy, intr.fw_poly)
    return pinhole_project(pts_cam, intr.fx, intr.fy, intr.cx, intr.cy)


def unproject(intr, uv) -> np.ndarray:
    """(..., 2) pixels -> (..., 3) unit rays in the camera frame for either model of ``intr``."""
    if getattr(intr, "model", "pinhole") == "ftheta":
        return ftheta_unproject(uv, intr.cx, intr.cy, intr.bw_poly)
    return pinhole_unproject(uv, intr.fx, intr.fy, intr.cx, intr.cy)


def rig_to_camera(pts_rig, rig_quat_xyzw, rig_xyz_m) -> np.ndarray:
    """(..., 3) rig-frame points -> camera frame, inverting the sensor-to-rig extrinsics."""
    R = to_matrix(rig_quat_xyzw)
    return (np.asarray(pts_rig, dtype=np.float64) - np.asarray(rig_xyz_m, dtype=np.float64)) @ R


def scale_ftheta(cx: float, cy: float, fw_poly, bw_poly, s: float):
    """Intrinsics of the image resized by ``s`` (both axes): r' = s r, so fw' = s fw and bw'(r') = bw(r'/s)."""
    fw = tuple(float(c) * s for c in fw_poly)
    bw = tuple(float(c) / s ** k for k, c in enumerate(bw_poly))
    return cx * s, cy * s, fw, bw
