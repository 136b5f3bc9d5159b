"""Admittance: integrate the robot impedance model into desired position and velocity (eq. 12).

.. math:: m \\ddot x + c(t) \\dot x + k(t) x = f

with ``x`` [m] measured from where the current movement started, ``f`` [N] the human force
(zero-order hold over the control period) and classical fourth-order Runge-Kutta at the control
period ``dt_s`` (the paper: 1 ms).  ``m = 0`` gives the first-order form ``c(t) x' + k(t) x = f``
(then ``c(t)`` must stay > 0).

The law is evaluated at the three RK4 stage times ``t, t + dt/2, t + dt``; its state arguments
(position, velocity, force) are those at the start of the period, held over it like the force.
For a time-only schedule this is the exact RK4 of the time-varying ODE.

Everything is plain Python floats: a numpy-array RK4 of this 2-state ODE costs ~10x more per tick
(``docs/design.md``, section 4).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from numpy.typing import ArrayLike, NDArray

DampingStiffness = Callable[[float, float, float, float], tuple[float, float]]
"""``(t_s, x_m, v_mps, f_n) -> (c [N s/m], k [N/m])``: a law's ``damping_stiffness``."""


def rk4_amplification(
    mass_kg: float, damping_nspm: ArrayLike, stiffness_npm: ArrayLike, dt_s: float
) -> NDArray[np.float64]:
    """Largest growth factor per period of the RK4 admittance, unforced, at fixed ``c``, ``k``.

    For ``m x'' + c x' + k x = 0`` the modes are ``e^{lambda t}`` with ``m lambda^2 + c lambda
    + k = 0`` (``m = 0``: ``lambda = -k/c``); one RK4 period multiplies a mode by
    ``R(z) = 1 + z + z^2/2 + z^3/6 + z^4/24`` with ``z = lambda dt``. The integration is stable
    where ``|R| <= 1`` for every mode: on the real axis ``dt c/m`` up to about 2.785 (heavy
    damping), on the imaginary axis ``dt sqrt(k/m)`` up to about 2.828 (no damping).

    Args:
        mass_kg: Virtual mass ``m`` [kg], >= 0.
        damping_nspm: Damping ``c`` [N s/m] (array: one value per case); > 0 when ``m = 0``.
        stiffness_npm: Stiffness ``k`` [N/m], broadcast with ``damping_nspm``.
        dt_s: Control period [s].

    Returns:
        ``max |R(lambda dt)|`` over the modes, per case [-]; above 1 the admittance diverges.
    """
    c, k = np.broadcast_arrays(np.asarray(damping_nspm, float), np.asarray(stiffness_npm, float))
    # A tiny mass or damping overflows to inf (or nan): unstable either way, not a warning.
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        if mass_kg > 0.0:
            disc = np.sqrt((c * c - 4.0 * mass_kg * k).astype(complex))
            lam = np.stack([(-c + disc) / (2.0 * mass_kg), (-c - disc) / (2.0 * mass_kg)])
        else:
            lam = (-k / c)[None].astype(complex)
        z = lam * dt_s
        r = np.abs(1.0 + z * (1.0 + z * (0.5 + z * (1.0 / 6.0 + z / 24.0))))
    return np.asarray(np.max(np.where(np.isnan(r), np.inf, r), axis=0), dtype=float)


class Admittance:
    """RK4 admittance ``m x'' + c(t) x' + k(t) x = f`` stepped at a fixed period.

    Attributes:
        mass_kg: Virtual mass ``m`` [kg], >= 0.
        dt_s: Control period [s].
        x_m: Position relative to the movement origin [m].
        v_mps: Velocity [m/s].
        a_mps2: Acceleration at the end of the last step [m/s^2].
        origin_m: Absolute position of the movement origin [m]; ``origin_m + x_m`` is the
            absolute desired position.
    """

    def __init__(self, *, mass_kg: float, dt_s: float, origin_m: float = 0.0) -> None:
        if mass_kg < 0:
            raise ValueError(f"mass_kg must be >= 0, got {mass_kg}")
        if not dt_s > 0:
            raise ValueError(f"dt_s must be > 0, got {dt_s}")
        self.mass_kg = float(mass_kg)
        self.dt_s = float(dt_s)
        self.origin_m = float(origin_m)
        self.x_m = 0.0
        self.v_mps = 0.0
        self.a_mps2 = 0.0

    @property
    def position_m(self) -> float:
        """Absolute desired position ``origin_m + x_m`` [m]."""
        return self.origin_m + self.x_m

    def rebase(self, origin_m: float) -> None:
        """Measure ``x`` from a new origin [m] keeping the absolute position and the velocity."""
        position = self.origin_m + self.x_m
        self.origin_m = float(origin_m)
        self.x_m = position - self.origin_m  # exactly 0 when rebased to the current position

    def step(self, force_n: float, law: DampingStiffness, t_s: float) -> tuple[float, float]:
        """Advance one period under ``force_n`` [N] with the law evaluated from ``t_s`` [s].

        ``law`` is evaluated at ``t_s``, ``t_s + dt/2`` and ``t_s + dt`` (the RK4 stages) with
        the position, velocity and force of the period's start.

        Returns:
            Damping [N s/m] and stiffness [N/m] at ``t_s``: the values in force at the period's
            start (what the log shows for this tick).
        """
        h, x, v = self.dt_s, self.x_m, self.v_mps
        c0, k0 = law(t_s, x, v, force_n)
        c1, k1 = law(t_s + 0.5 * h, x, v, force_n)
        c2, k2 = law(t_s + h, x, v, force_n)
        self.integrate(force_n, c0, k0, c1, k1, c2, k2)
        return c0, k0

    def integrate(
        self, f: float, c0: float, k0: float, c1: float, k1: float, c2: float, k2: float
    ) -> None:
        """One RK4 period with the damping [N s/m] and stiffness [N/m] of its three stage times
        (start, middle, end) given; a constant impedance passes the same values three times."""
        h = self.dt_s
        x, v, m = self.x_m, self.v_mps, self.mass_kg
        if m > 0.0:
            # y = (x, v):  x' = v,  v' = (f - c v - k x) / m
            a1 = (f - c0 * v - k0 * x) / m
            xb, vb = x + 0.5 * h * v, v + 0.5 * h * a1
            a2 = (f - c1 * vb - k1 * xb) / m
            xc, vc = x + 0.5 * h * vb, v + 0.5 * h * a2
            a3 = (f - c1 * vc - k1 * xc) / m
            xd, vd = x + h * vc, v + h * a3
            a4 = (f - c2 * vd - k2 * xd) / m
            self.x_m = x + h / 6.0 * (v + 2.0 * vb + 2.0 * vc + vd)
            self.v_mps = v + h / 6.0 * (a1 + 2.0 * a2 + 2.0 * a3 + a4)
            self.a_mps2 = (f - c2 * self.v_mps - k2 * self.x_m) / m
            return
        # First-order form: x' = (f - k x) / c
        d1 = (f - k0 * x) / c0
        d2 = (f - k1 * (x + 0.5 * h * d1)) / c1
        d3 = (f - k1 * (x + 0.5 * h * d2)) / c1
        d4 = (f - k2 * (x + h * d3)) / c2
        self.x_m = x + h / 6.0 * (d1 + 2.0 * d2 + 2.0 * d3 + d4)
        v_new = (f - k2 * self.x_m) / c2
        self.a_mps2 = (v_new - v) / h
        self.v_mps = v_new
