"""Least-squares fit of a minimum-jerk movement to a measured position trace (pure numpy/scipy).

The model is a minimum-jerk movement (Flash & Hogan 1985) from rest to rest with four free
parameters, start position ``x0`` [m], amplitude ``A`` [m], onset ``t0`` [s] and duration
``D`` [s]:

.. math::

    \\hat x(t) = x_0 + A\\,s\\big((t - t_0)/D\\big), \\qquad
    s(\\tau) = 10\\tau^3 - 15\\tau^4 + 6\\tau^5 \\text{ on } [0, 1],\\ 0 \\text{ before},\\
    1 \\text{ after}.

It is fitted to every sample of a window that holds the movement and the rest before and after
it, by minimising the sum of squared position residuals (Levenberg-Marquardt with Marquardt's
diagonal scaling and the analytic Jacobian; four parameters, so a few dense 4 x 4 solves: about
ten times faster than ``scipy.optimize.least_squares`` here, without its 1 s import, which
matters for sweeps of thousands of movements).  Fitting the position over the whole window makes
the fit robust to what threshold rules trip over: the holds are part of the model (rest at
``x0`` and ``x0 + A``), and a rebound or a small oscillation after the movement is a residual
that averages out instead of a speed crossing that lengthens the movement.  ``s`` is twice
continuously differentiable in ``t0`` and ``D``, so the fit converges from a rough start.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .trajectory import PEAK_VELOCITY_FACTOR, FloatArray

#: Shortest duration the fit may return [s] (a movement of a few samples is not a movement).
MIN_DURATION_S = 0.02


@dataclass(frozen=True)
class MinimumJerkFit:
    """A minimum-jerk movement fitted to a position trace.

    Attributes:
        onset_s: Fitted start of the movement [s].
        duration_s: Fitted duration [s].
        start_m: Fitted rest position before the movement [m].
        amplitude_m: Fitted signed amplitude [m].
        residual_rms_m: RMS position residual over the fitted window [m].
        converged: Whether the optimiser reported convergence.
    """

    onset_s: float
    duration_s: float
    start_m: float
    amplitude_m: float
    residual_rms_m: float
    converged: bool

    @property
    def end_s(self) -> float:
        """Fitted end of the movement [s]."""
        return self.onset_s + self.duration_s

    @property
    def peak_speed_mps(self) -> float:
        """Peak speed of the fitted profile, ``1.875 |A| / D`` [m/s]."""
        return PEAK_VELOCITY_FACTOR * abs(self.amplitude_m) / self.duration_s

    def evaluate(self, time_s: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Position [m] and velocity [m/s] of the fitted movement at ``time_s``."""
        s, ds = _shape(np.asarray(time_s, dtype=float), self.onset_s, self.duration_s)
        return self.start_m + self.amplitude_m * s, self.amplitude_m * ds / self.duration_s


def _tau(t: FloatArray, t0: float, d: float) -> FloatArray:
    """``tau = (t - t0) / d`` clipped to [0, 1] (rest before and after the movement)."""
    tau = (t - t0) / d
    np.minimum(tau, 1.0, out=tau)
    np.maximum(tau, 0.0, out=tau)
    return tau


def _shape(t: FloatArray, t0: float, d: float) -> tuple[FloatArray, FloatArray]:
    """``s(tau)`` and ``ds/dtau`` at ``tau = (t - t0) / d``, clipped to rest outside [0, 1]."""
    return _shape_at(_tau(t, t0, d))


def _shape_at(tau: FloatArray) -> tuple[FloatArray, FloatArray]:
    tau2 = tau * tau
    s = tau2 * tau * (10.0 - 15.0 * tau + 6.0 * tau2)
    ds = 30.0 * tau2 * (1.0 - tau) ** 2
    return s, ds


def _model(t: FloatArray, p: FloatArray) -> FloatArray:
    """``x0 + A s((t - t0) / D)`` for ``p = (x0, A, t0, D)`` [m]."""
    sh, _ = _shape(t, p[2], p[3])
    return p[0] + p[1] * sh


def _jacobian(t: FloatArray, p: FloatArray, out: FloatArray) -> FloatArray:
    """Jacobian of :func:`_model` with respect to ``p = (x0, A, t0, D)``, written into ``out``
    (``len(t) x 4``): columns ``1``, ``s``, ``-A s' / D`` and ``-A s' tau / D``."""
    tau = _tau(t, p[2], p[3])
    sh, ds = _shape_at(tau)
    g = ds * (-p[1] / p[3])  # d xhat / d t0 = -g', d xhat / d D = -g' tau (g' = A s' / D)
    out[:, 0] = 1.0
    out[:, 1] = sh
    out[:, 2] = g
    out[:, 3] = g * tau
    return out


def fit_minimum_jerk(
    time_s: FloatArray,
    position_m: FloatArray,
    *,
    onset_guess_s: float,
    duration_guess_s: float,
) -> MinimumJerkFit:
    """Fit a rest-to-rest minimum-jerk movement to ``position_m`` sampled at ``time_s``.

    Args:
        time_s: Sample times of the window [s], increasing; the window should hold the whole
            movement and some rest on both sides.
        position_m: Measured position [m] at those times.
        onset_guess_s / duration_guess_s: Where to start the search [s] (a threshold crossing is
            good enough; the fit does not depend on it when the guess overlaps the movement).

    Returns:
        The fit.  ``converged`` is ``False`` when the optimiser stopped at its iteration limit.
    """
    t = np.asarray(time_s, dtype=float)
    x = np.asarray(position_m, dtype=float)
    if t.size < 8:
        raise ValueError(f"a fit needs at least 8 samples, got {t.size}")
    lo, hi = float(t[0]), float(t[-1])
    span = hi - lo
    d0 = float(np.clip(duration_guess_s, MIN_DURATION_S, span))
    t00 = float(np.clip(onset_guess_s, lo - d0, hi))
    s0, _ = _shape(t, t00, d0)
    # Linear parameters for the guessed timing (least squares on [1, s]): a good start.
    basis = np.column_stack([np.ones_like(s0), s0])
    (x00, a0), *_ = np.linalg.lstsq(basis, x, rcond=None)

    lo_b = np.array([-np.inf, -np.inf, lo - span, MIN_DURATION_S])
    hi_b = np.array([np.inf, np.inf, hi, 2.0 * span])

    def residual(p: FloatArray) -> FloatArray:
        return _model(t, p) - x

    jac = np.empty((t.size, 4))

    def jacobian(p: FloatArray) -> FloatArray:
        return _jacobian(t, p, jac)

    p = np.clip(np.array([x00, a0, t00, d0], dtype=float), lo_b, hi_b)
    r = residual(p)
    cost = float(r @ r)
    lam, converged = 1e-3, False
    for _ in range(200):
        jm = jacobian(p)
        grad = jm.T @ r
        hess = jm.T @ jm
        diag = np.diag(hess) + 1e-30
        improved = False
        while lam < 1e12:
            step = np.linalg.solve(hess + lam * np.diag(diag), -grad)
            trial = np.clip(p + step, lo_b, hi_b)
            r_trial = residual(trial)
            c_trial = float(r_trial @ r_trial)
            if c_trial < cost:
                improved = True
                break
            lam *= 10.0
        if not improved:
            converged = True  # no step lowers the cost: a minimum (to rounding)
            break
        small = np.all(np.abs(trial - p) <= 1e-12 * (np.abs(p) + 1e-9))
        drop = cost - c_trial
        p, r, cost = trial, r_trial, c_trial
        lam = max(lam * 0.1, 1e-12)
        if small or drop <= 1e-14 * cost:
            converged = True
            break
    x0, amp, onset, dur = (float(v) for v in p)
    return MinimumJerkFit(
        onset_s=onset,
        duration_s=dur,
        start_m=x0,
        amplitude_m=amp,
        residual_rms_m=math.sqrt(cost / t.size),
        converged=converged,
    )
