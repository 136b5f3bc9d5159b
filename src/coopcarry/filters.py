"""Discrete filters used in the 1 kHz loop (plain floats, exact discretisations)."""

from __future__ import annotations

import math


def first_order_alpha(*, time_constant_s: float, dt_s: float) -> float:
    """Smoothing factor of the exact zero-order-hold discretisation of ``tau y' = u - y``.

    ``y[n+1] = y[n] + alpha (u[n] - y[n])`` with ``alpha = 1 - exp(-dt / tau)``; ``tau = 0`` gives
    ``alpha = 1`` (no filtering).
    """
    if time_constant_s <= 0.0:
        return 1.0
    return 1.0 - math.exp(-dt_s / time_constant_s)


def lowpass_alpha(*, cutoff_hz: float, dt_s: float) -> float:
    """Smoothing factor of a first-order low-pass with cut-off ``cutoff_hz`` [Hz] (0 = off)."""
    if cutoff_hz <= 0.0:
        return 1.0
    return first_order_alpha(time_constant_s=1.0 / (2.0 * math.pi * cutoff_hz), dt_s=dt_s)
