"""Closed-form signals the tests build their truth from (no estimator of the project involved)."""

from __future__ import annotations

import numpy as np


def min_jerk(u: np.ndarray, amplitude: float, duration: float) -> tuple[np.ndarray, ...]:
    """Minimum-jerk position [m], velocity [m/s] and acceleration [m/s^2] at times ``u`` [s]
    since the movement's start: ``amplitude (10 s^3 - 15 s^4 + 6 s^5)``, ``s = u / duration``
    clipped to [0, 1] (at rest before and after)."""
    s = np.clip(u / duration, 0.0, 1.0)
    inside = (u >= 0.0) & (u <= duration)
    x = amplitude * (10 * s**3 - 15 * s**4 + 6 * s**5)
    v = np.where(inside, amplitude / duration * (30 * s**2 - 60 * s**3 + 30 * s**4), 0.0)
    a = np.where(inside, amplitude / duration**2 * (60 * s - 180 * s**2 + 120 * s**3), 0.0)
    return x, v, a
