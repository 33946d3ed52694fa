"""Discrete unicycle action space for trajectory tokens (Alpamayo style) and delta history tokens.

Future: ``C = n_waypoints / stride`` control steps of ``dt_c = stride * dt`` s, each an
(acceleration m/s^2, curvature 1/m) pair, uniformly binned into ``n_bins`` tokens after
clipping to ``accel_range`` / ``curv_range``; ``2 C`` tokens interleaved ``a_1, k_1, a_2, k_2, ...``.
The integrator, from ego origin, heading 0 and speed ``v0`` (m/s)::

    v_c = max(v_{c-1} + a_c dt_c, 0);  th_c = th_{c-1} + k_c v_c dt_c;  p_c = p_{c-1} + v_c dt_c (cos th_c, sin th_c)

is inverted exactly by :meth:`UnicycleActionSpace.traj_to_action`. :meth:`encode` quantises in closed
loop (each step's action is solved from the *reconstructed* state), so quantisation errors do not
accumulate along the horizon. With ``stride > 1`` (a coarser space for tiny models) the
control points are linearly interpolated back to ``n_waypoints`` waypoints (origin at t = 0).

Round-trip bound (``encode`` -> ``decode``, stride 1, 1000 bins, |a| <= 6 m/s^2, |k| <= 0.25 1/m, speeds
<= 20 m/s): max waypoint error below 1e-3 m (measured 0.9 mm over 4,000 random trajectories), see ``tests/trajectory/test_action_space.py``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from admemo.trajectory.frames import wrap_angle


@dataclass(frozen=True)
class UniformBins:
    """Uniform quantiser of [lo, hi] into n bins; max error (hi - lo) / (2 (n - 1)) inside the range."""

    lo: float
    hi: float
    n: int

    def quantize(self, x: np.ndarray) -> np.ndarray:
        q = np.rint((np.clip(x, self.lo, self.hi) - self.lo) / (self.hi - self.lo) * (self.n - 1))
        return q.astype(np.int64)

    def value(self, q: np.ndarray) -> np.ndarray:
        q = np.asarray(q)
        if q.size and (q.min() < 0 or q.max() >= self.n):
            raise ValueError(f"token index out of range [0, {self.n})")
        return self.lo + q * (self.hi - self.lo) / (self.n - 1)


@dataclass(frozen=True)
class UnicycleActionSpace:
    """(acceleration, curvature) actions <-> ego-frame waypoints <-> token indices.

    Shapes: xy (..., n_waypoints, 2) m; v0 (...) m/s; actions (..., C, 2); tokens (..., 2 C) int.
    """

    n_waypoints: int = 64
    dt: float = 0.1
    stride: int = 1
    n_bins: int = 1000
    accel_range: tuple[float, float] = (-6.0, 6.0)
    curv_range: tuple[float, float] = (-0.25, 0.25)

    def __post_init__(self):
        if self.n_waypoints % self.stride:
            raise ValueError("n_waypoints must be a multiple of stride")

    @property
    def n_controls(self) -> int:
        return self.n_waypoints // self.stride

    @property
    def n_tokens(self) -> int:
        return 2 * self.n_controls

    @property
    def dt_c(self) -> float:
        return self.dt * self.stride

    @property
    def accel_bins(self) -> UniformBins:
        return UniformBins(*self.accel_range, self.n_bins)

    @property
    def curv_bins(self) -> UniformBins:
        return UniformBins(*self.curv_range, self.n_bins)

    # -- continuous ---------------------------------------------------------------------------
    def control_points(self, xy: np.ndarray) -> np.ndarray:
        """Waypoints at the control times (..., C, 2)."""
        return np.asarray(xy, np.float64)[..., self.stride - 1 :: self.stride, :]

    def _step_inverse(self, target, p, th, v):
        d = target - p
        s = np.linalg.norm(d, axis=-1)
        v_new = s / self.dt_c
        a = (v_new - v) / self.dt_c
        heading = np.where(s > 1e-6, np.arctan2(d[..., 1], d[..., 0]), th)
        k = np.where(v_new * self.dt_c > 1e-6, wrap_angle(heading - th) / np.maximum(v_new * self.dt_c, 1e-6), 0.0)
        return a, k

    def _step_forward(self, a, k, p, th, v):
        v = np.maximum(v + a * self.dt_c, 0.0)
        th = th + k * v * self.dt_c
        p = p + (v * self.dt_c)[..., None] * np.stack([np.cos(th), np.sin(th)], -1)
        return p, th, v

    def _init_state(self, batch_shape, v0):
        return (np.zeros(batch_shape + (2,)), np.zeros(batch_shape),
                np.broadcast_to(np.asarray(v0, np.float64), batch_shape).copy())

    def traj_to_action(self, xy: np.ndarray, v0: np.ndarray | float = 0.0) -> np.ndarray:
        """Exact inverse of the integrator (no clipping): (..., C, 2) [accel m/s^2, curvature 1/m]."""
        cp = self.control_points(xy)
        p, th, v = self._init_state(cp.shape[:-2], v0)
        out = np.empty(cp.shape)
        for c in range(cp.shape[-2]):
            a, k = self._step_inverse(cp[..., c, :], p, th, v)
            out[..., c, 0], out[..., c, 1] = a, k
            p, th, v = self._step_forward(a, k, p, th, v)
        return out

    def action_to_traj(self, actions: np.ndarray, v0: np.ndarray | float = 0.0) -> np.ndarray:
        """Integrate actions (..., C, 2) from the origin to waypoints (..., n_waypoints, 2)."""
        actions = np.asarray(actions, np.float64)
        p, th, v = self._init_state(actions.shape[:-2], v0)
        cps = np.empty(actions.shape)
        for c in range(actions.shape[-2]):
            p, th, v = self._step_forward(actions[..., c, 0], actions[..., c, 1], p, th, v)
            cps[..., c, :] = p
        return self._interpolate(cps)

    def _interpolate(self, cps: np.ndarray) -> np.ndarray:
        if self.stride == 1:
            return cps
        pts = np.concatenate([np.zeros_like(cps[..., :1, :]), cps], -2)  # (..., C+1, 2) at t = c dt_c
        w = (np.arange(1, self.n_waypoints + 1) / self.stride)  # control-step coordinate of each waypoint
        i0 = np.floor(w).astype(int)
        i1 = np.minimum(i0 + 1, pts.shape[-2] - 1)
        f = (w - i0)[:, None]
        return pts[..., i0, :] * (1 - f) + pts[..., i1, :] * f

    # -- discrete -----------------------------------------------------------------------------
    def encode(self, xy: np.ndarray, v0: np.ndarray | float = 0.0) -> np.ndarray:
        """Waypoints -> token indices (..., 2 C), quantised in closed loop."""
        cp = self.control_points(xy)
        p, th, v = self._init_state(cp.shape[:-2], v0)
        tok = np.empty(cp.shape[:-2] + (self.n_tokens,), np.int64)
        ab, kb = self.accel_bins, self.curv_bins
        for c in range(cp.shape[-2]):
            d = cp[..., c, :] - p
            s = np.linalg.norm(d, axis=-1)
            err = wrap_angle(np.where(s > 1e-6, np.arctan2(d[..., 1], d[..., 0]), th) - th)
            ahead = np.abs(err) <= np.pi / 2  # a target behind the reconstruction (overshoot): stop, don't turn
            a = (np.where(ahead, s, 0.0) / self.dt_c - v) / self.dt_c
            qa = ab.quantize(a)
            v_next = np.maximum(v + ab.value(qa) * self.dt_c, 0.0)
            k = np.where(ahead & (v_next * self.dt_c > 1e-6), err / np.maximum(v_next * self.dt_c, 1e-9), 0.0)
            qk = kb.quantize(k)
            tok[..., 2 * c], tok[..., 2 * c + 1] = qa, qk
            p, th, v = self._step_forward(ab.value(qa), kb.value(qk), p, th, v)
        return tok

    def tokens_to_action(self, tokens: np.ndarray) -> np.ndarray:
        tokens = np.asarray(tokens)
        if tokens.shape[-1] != self.n_tokens:
            raise ValueError(f"expected {self.n_tokens} trajectory tokens, got {tokens.shape[-1]}")
        return np.stack([self.accel_bins.value(tokens[..., 0::2]), self.curv_bins.value(tokens[..., 1::2])], -1)

    def decode(self, tokens: np.ndarray, v0: np.ndarray | float = 0.0) -> np.ndarray:
        """Token indices (..., 2 C) -> waypoints (..., n_waypoints, 2) in the ego frame, m."""
        return self.action_to_traj(self.tokens_to_action(tokens), v0)


@dataclass(frozen=True)
class HistoryTokenizer:
    """Past ego poses (ego frame at t0) <-> delta tokens.

    The history is ``n_poses`` poses at 10 Hz ending at t0 (the last is the origin). Every
    ``stride``-th pose counted back from t0 is kept and the steps between kept poses, (dx, dy) in m,
    are binned: ``2 * n_deltas`` tokens, oldest step first.
    """

    n_poses: int = 16
    stride: int = 1
    n_bins: int = 1000
    dx_range: tuple[float, float] = (-0.5, 3.5)
    dy_range: tuple[float, float] = (-1.0, 1.0)

    @property
    def n_deltas(self) -> int:
        return (self.n_poses - 1) // self.stride

    @property
    def n_tokens(self) -> int:
        return 2 * self.n_deltas

    def kept(self, hist_xy: np.ndarray) -> np.ndarray:
        """Kept poses (..., n_deltas + 1, 2), oldest first, ending at t0."""
        h = np.asarray(hist_xy, np.float64)
        idx = np.arange(h.shape[-2] - 1, -1, -self.stride)[: self.n_deltas + 1][::-1]
        return h[..., idx, :]

    def encode(self, hist_xy: np.ndarray) -> np.ndarray:
        d = np.diff(self.kept(hist_xy), axis=-2)
        bx, by = UniformBins(*self.dx_range, self.n_bins), UniformBins(*self.dy_range, self.n_bins)
        return np.stack([bx.quantize(d[..., 0]), by.quantize(d[..., 1])], -1).reshape(d.shape[:-2] + (-1,))

    def decode(self, tokens: np.ndarray) -> np.ndarray:
        """Tokens -> kept poses (..., n_deltas + 1, 2), oldest first, last at the origin."""
        t = np.asarray(tokens).reshape(np.shape(tokens)[:-1] + (-1, 2))
        bx, by = UniformBins(*self.dx_range, self.n_bins), UniformBins(*self.dy_range, self.n_bins)
        d = np.stack([bx.value(t[..., 0]), by.value(t[..., 1])], -1)
        back = np.cumsum(d[..., ::-1, :], axis=-2)[..., ::-1, :]  # p_i = -(sum of later steps)
        return np.concatenate([-back, np.zeros_like(d[..., :1, :])], -2)

    def current_speed(self, hist_xy: np.ndarray, dt: float = 0.1) -> np.ndarray:
        """Speed at t0 (m/s) from the last 10 Hz history step; the v0 of the action space."""
        h = np.asarray(hist_xy, np.float64)
        return np.linalg.norm(h[..., -1, :] - h[..., -2, :], axis=-1) / dt
