"""Stop detection on speed profiles, shared by the metrics and the curation (one implementation).

A stop is a maximal run of speed samples below a threshold lasting at least a minimum time.
Speed sample ``k`` (0-based) is the mean speed over ``(k dt, (k+1) dt]`` after t0, so a run of
samples ``ks .. ke`` is a stop from ``ks * dt`` to ``(ke + 1) * dt`` seconds after t0.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Stops:
    """First valid stop of each profile. Shapes (B,).

    found: a valid stop exists. start: index ks of its first sample. end: ke + 1 (exclusive).
    to_horizon: the stop lasts to the end of the profile (no departure seen).
    Where ``found`` is False, start = end = the profile length.
    """

    found: np.ndarray
    start: np.ndarray
    end: np.ndarray
    to_horizon: np.ndarray

    def start_s(self, dt: float) -> np.ndarray:
        return self.start * dt

    def end_s(self, dt: float) -> np.ndarray:
        return self.end * dt

    def duration_s(self, dt: float) -> np.ndarray:
        return np.where(self.found, (self.end - self.start) * dt, 0.0)


def first_stop(speed: np.ndarray, v_stop: float, min_duration_s: float, dt: float = 0.1,
               inclusive: bool = False) -> Stops:
    """First run of ``speed < v_stop`` (``<=`` if ``inclusive``) lasting ``>= min_duration_s``.

    speed: (B, M) m/s. Vectorised: O(B M), no Python loop over B.
    """
    speed = np.asarray(speed)
    b, m = speed.shape
    slow = speed <= v_stop if inclusive else speed < v_stop
    min_len = max(1, int(np.ceil(min_duration_s / dt - 1e-9)))
    idx = np.arange(m)
    not_slow_at = np.where(slow, m, idx)
    next_fast = np.minimum.accumulate(not_slow_at[:, ::-1], axis=1)[:, ::-1]  # first non-slow index >= k
    starts = slow & np.concatenate([np.ones((b, 1), bool), ~slow[:, :-1]], 1)
    valid = starts & (next_fast - idx >= min_len)
    found = valid.any(1)
    ks = np.where(found, valid.argmax(1), m)
    end = np.where(found, next_fast[np.arange(b), np.minimum(ks, m - 1)], m)
    return Stops(found, ks, end, found & (end == m))
