r"""The grip between the measured handle and the arm: a compliance estimated from the data.

A handle-mounted sensor measures the handle's position :math:`x_h`, not the arm's. Through the
soft tissue of palm and fingers the two differ by the grip's deflection :math:`\delta`,

.. math::  f = k_g\,\delta + c_g\,\dot\delta, \qquad x_a = x_h - \delta ,

where :math:`f` is the force through the grip (the force on the arm). Above the grip's
resonance with the hand's mass the handle moves more than the arm, and an arm model fitted to
:math:`x_h` sees an apparent mass that grows with frequency: the estimate then depends on the
low-pass cutoff, and no cutoff is right for every grip. With the grip known, the arm's position
is recovered exactly: :math:`\delta = \kappa\,y_\tau` with compliance :math:`\kappa = 1/k_g`
and :math:`y_\tau` the force through the first-order lag :math:`\tau = c_g / k_g`
(:func:`lagged_force`), and the arm model holds again at any bandwidth.

:func:`estimate_grip` finds :math:`(\kappa, \tau)` from the data: for given :math:`(\kappa,
\tau)` the arm positions are linear in :math:`\kappa`, so the ensemble residual is evaluated for
a grid of compliances (stiffness 500 N/m to rigid) and time constants (0-10 ms) from one
alignment per time constant, and the best compliance is refined by a bounded scalar search.
A rigid sensor comes out (nearly) rigid: a compliance of micrometres per kilonewton changes
nothing. The grid is our choice, wide enough for the testbed's grips (3 and 20 kN/m) and far
softer ones.
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from .errors import IdentificationError
from .origin import per_time_residual
from .regressor import central_derivatives, lowpass
from .trials import Trial

FloatArray = NDArray[np.float64]

#: Grip time constants c_g / k_g tried [s].
TIME_CONSTANTS_S = (0.0, 0.001, 0.002, 0.003, 0.005, 0.007, 0.01)
#: Softest grip tried [N/m].
SOFTEST_NPM = 500.0
#: Compliances tried [m/N]: rigid, then 1 MN/m down to :data:`SOFTEST_NPM`.
COMPLIANCES_M_PER_N = np.concatenate([[0.0], np.geomspace(1e-6, 1.0 / SOFTEST_NPM, 17)])


@dataclass(frozen=True)
class Grip:
    """A grip compliance between handle and arm.

    Attributes:
        compliance_m_per_n: :math:`1/k_g` [m/N]; 0 for a rigid grip.
        time_constant_s: :math:`c_g / k_g` [s].
    """

    compliance_m_per_n: float = 0.0
    time_constant_s: float = 0.0

    @property
    def stiffness_npm(self) -> float:
        """:math:`k_g` [N/m] (``inf`` if rigid)."""
        return float("inf") if self.compliance_m_per_n == 0.0 else 1.0 / self.compliance_m_per_n

    @property
    def damping_nspm(self) -> float:
        """:math:`c_g = \\tau k_g` [N s/m]; 0 for a rigid grip."""
        return 0.0 if self.compliance_m_per_n == 0.0 else self.time_constant_s * self.stiffness_npm

    def describe(self) -> str:
        """One phrase for the CLI."""
        if self.compliance_m_per_n == 0.0:
            return "rigid"
        return (
            f"{self.stiffness_npm / 1e3:.3g} kN/m, time constant {1e3 * self.time_constant_s:.3g}"
            f" ms (damping {self.damping_nspm:.3g} N s/m)"
        )


RIGID = Grip()


@functools.lru_cache(maxsize=64)
def _lag_design(time_constant_s: float, fs_hz: float) -> tuple[FloatArray, FloatArray, FloatArray]:
    import scipy.signal  # where used, as in regressor.py (its import costs 2 s)

    b, a = scipy.signal.bilinear([1.0], [time_constant_s, 1.0], fs=fs_hz)
    return np.asarray(b), np.asarray(a), np.asarray(scipy.signal.lfilter_zi(b, a))


def lagged_force(
    force_n: FloatArray, *, sample_time_s: float, time_constant_s: float
) -> FloatArray:
    r"""The solution :math:`y` of :math:`\tau\dot y + y = f`, started at rest (:math:`y_0 = f_0`).

    Discretised with the bilinear (Tustin) transform, second-order accurate; ``tau = 0`` returns
    the force itself.

    Args:
        force_n: Force through the grip, shape ``(N,)`` [N].
        sample_time_s: Sample time [s].
        time_constant_s: :math:`\tau` [s], >= 0.
    """
    f = np.asarray(force_n, dtype=float)
    if time_constant_s < 0.0:
        raise IdentificationError(f"grip time constant must be >= 0 s, got {time_constant_s}")
    if time_constant_s == 0.0:
        return f.copy()
    import scipy.signal

    b, a, zi = _lag_design(float(time_constant_s), 1.0 / sample_time_s)
    y, _ = scipy.signal.lfilter(b, a, f, zi=zi * f[0])
    return np.asarray(y, dtype=float)


def arm_trial(trial: Trial, grip: Grip) -> Trial:
    """The trial with the handle position replaced by the arm's, :math:`x_h - \\delta`."""
    if grip.compliance_m_per_n == 0.0:
        return trial
    y = lagged_force(trial.force_n, sample_time_s=trial.sample_time_s,
                     time_constant_s=grip.time_constant_s)  # fmt: skip
    return Trial(trial.time_s, trial.position_m - grip.compliance_m_per_n * y, trial.force_n)


@dataclass(frozen=True, eq=False)
class GripEstimate:
    """Result of :func:`estimate_grip`.

    Attributes:
        grip: The grip of least residual.
        skew_samples: The force-channel skew of least residual [samples]
            (:func:`~.skew.deskewed`; positive: force late).
        residual_rms_n: RMS force residual of that pair over the fit window [N].
        rigid_residual_rms_n: The same with a rigid grip and no skew [N].
        skews: Skews tried, shape ``(K,)``.
        skew_residual_rms_n: Least RMS residual over grips at each skew [N], shape ``(K,)``.
    """

    grip: Grip
    skew_samples: int
    residual_rms_n: float
    rigid_residual_rms_n: float
    skews: NDArray[np.int64]
    skew_residual_rms_n: FloatArray


class _Pencil:
    """The per-time least-squares residual as a function of the compliance alone.

    With arm rows ``P_h - kappa P_y`` the Gram matrices are ``G_hh - kappa (G_hy + G_yh) +
    kappa^2 G_yy`` and the right-hand sides ``b_h - kappa b_y``: formed once, each compliance
    then costs a 3 x 3 solve per time instead of a pass over every trial (the residual is the
    one :func:`~coopcarry.identification.origin.per_time_residual` computes).
    """

    def __init__(self, h: tuple[FloatArray, ...], y: tuple[FloatArray, ...], F: FloatArray):
        Ph, Py = np.stack(h, axis=-1), np.stack(y, axis=-1)
        ok = np.isfinite(Ph).all(-1) & np.isfinite(Py).all(-1) & np.isfinite(F)
        Ph = np.where(ok[..., None], Ph, 0.0)
        Py = np.where(ok[..., None], Py, 0.0)
        Fz = np.where(ok, F, 0.0)
        self.hh = np.einsum("ijk,ijl->jkl", Ph, Ph, optimize=True)
        self.hy = np.einsum("ijk,ijl->jkl", Ph, Py, optimize=True)
        self.yy = np.einsum("ijk,ijl->jkl", Py, Py, optimize=True)
        self.bh = np.einsum("ijk,ij->jk", Ph, Fz)
        self.by = np.einsum("ijk,ij->jk", Py, Fz)
        self.ff = float(np.sum(Fz * Fz))

    def rss(self, kappa: float) -> float:
        """Residual sum of squares [N²] at compliance ``kappa`` [m/N]."""
        G = self.hh - kappa * (self.hy + np.transpose(self.hy, (0, 2, 1))) + kappa**2 * self.yy
        b = self.bh - kappa * self.by
        d = np.sqrt(np.maximum(np.einsum("jii->ji", G), 0.0))
        d[d == 0.0] = 1.0
        Gs = G / (d[:, :, None] * d[:, None, :]) + 1e-12 * np.eye(3)
        bs = b / d
        theta = np.linalg.solve(Gs, bs[..., None])[..., 0]
        return self.ff - float(np.einsum("jk,jk->", theta, bs))


def _best_compliance(cost: Callable[[float], float]) -> tuple[float, float]:
    """(least residual sum of squares, its compliance) over :data:`COMPLIANCES_M_PER_N`,
    refined by a bounded search in log compliance."""
    import scipy.optimize  # where used, as scipy.signal (regressor.py): its import costs 1 s

    costs = np.array([cost(float(kap)) for kap in COMPLIANCES_M_PER_N])
    i = int(np.argmin(costs))
    if i == 0:
        return float(costs[0]), 0.0
    kap = COMPLIANCES_M_PER_N
    lo, hi = np.log(kap[max(i - 1, 1)]), np.log(kap[min(i + 1, kap.size - 1)])
    res = scipy.optimize.minimize_scalar(
        lambda lk: cost(float(np.exp(lk))), bounds=(lo, hi), method="bounded",
        options={"xatol": 1e-2},
    )  # fmt: skip
    if float(res.fun) < costs[i]:
        return float(res.fun), float(np.exp(res.x))
    return float(costs[i]), float(kap[i])


def estimate_grip(
    trials: Sequence[Trial],
    onsets_s: FloatArray,
    *,
    cutoff_hz: float,
    origins_m: FloatArray,
    skews: Sequence[int] = (0,),
    window_s: tuple[float, float] = (0.0, 0.5),
    stride_s: float = 0.004,
    time_constants_s: Sequence[float] = TIME_CONSTANTS_S,
    grip: Grip | None = None,
) -> GripEstimate:
    """The grip compliance (and force-channel skew) that best explain the trials.

    The ensemble model (one ``(m, c, k)`` per time since onset, across trials, each trial's
    stiffness origin fixed at ``origins_m``) is fitted with the arm positions of each candidate
    grip, and the grip and skew of least residual win. A channel skew and a grip both make the
    force lag the handle's motion, so they are searched together: for each skew, every grip
    time constant of the grid with its best compliance (module docstring); then the time
    constant is refined between its grid neighbours for the three best skews (a coarse time
    constant is otherwise traded for a false skew).

    Args:
        trials: One movement each, handle position and force on the arm.
        onsets_s: Onset of each trial [s].
        cutoff_hz: Low-pass cutoff of the fit [Hz]; high, so the grip's band is seen.
        origins_m: Stiffness origin of each trial relative to its position at onset [m].
        skews: Force-channel skews tried [samples] (:func:`~.skew.deskewed`).
        window_s: Times since onset fitted [s].
        stride_s: Spacing of the fitted times [s] (a few global parameters do not need every
            sample; 4 ms makes the search four times faster than every sample at 1 kHz).
        time_constants_s: Grip time constants tried [s].
        grip: A known grip: only the skew is searched, each skew's arm positions computed
            from the force as that skew pairs it with the position (``time_constants_s`` is
            then unused).
    """
    if len(skews) == 0:
        raise IdentificationError("no skew to search")
    T = trials[0].sample_time_s
    J = int(np.floor(window_s[1] / T + 1e-9)) + 1
    grid = np.arange(J) * T
    stride = max(1, round(stride_s / T))
    sel = (grid >= window_s[0]) & (np.arange(J) % stride == 0)
    ons = np.asarray(onsets_s, dtype=float)
    # Filter and differentiate once; a skew only moves where the force-derived signals are
    # read (deskewed pairs position sample i with force sample i + s: time t_i + s T).
    pos = [central_derivatives(tr.position_m - tr.position_m[0], sample_time_s=T,
                               cutoff_hz=cutoff_hz) for tr in trials]  # fmt: skip
    frc = [lowpass(tr.force_n, sample_time_s=T, cutoff_hz=cutoff_hz) for tr in trials]
    lag: dict[float, list[tuple[FloatArray, ...]]] = {}

    def lagged(tau: float) -> list[tuple[FloatArray, ...]]:
        if tau not in lag:
            lag[tau] = [central_derivatives(lagged_force(tr.force_n, sample_time_s=T,
                                                         time_constant_s=tau), sample_time_s=T,
                                            cutoff_hz=cutoff_hz) for tr in trials]  # fmt: skip
        return lag[tau]

    def at(sig: FloatArray, tr: Trial, t0: float, shift: float) -> FloatArray:
        return np.interp(t0 + shift + grid[sel], tr.time_s, sig, left=np.nan, right=np.nan)

    def stack(sigs: Sequence[tuple[FloatArray, ...]], shift: float) -> tuple[FloatArray, ...]:
        out = []
        for c in range(3):
            rows = [at(sg[c], tr, t0, shift) for sg, tr, t0 in zip(sigs, trials, ons, strict=True)]
            out.append(np.array(rows))
        x0 = np.array([np.interp(t0 + shift, tr.time_s, sg[0])
                       for sg, tr, t0 in zip(sigs, trials, ons, strict=True)])  # fmt: skip
        return out[2], out[1], out[0] - x0[:, None]  # acceleration, velocity, position

    a_h, v_h, x_h = stack(pos, 0.0)
    x_h = x_h - np.asarray(origins_m, dtype=float)[:, None]
    forces = {
        int(sk): np.array([at(fs, tr, t0, int(sk) * T)
                           for fs, tr, t0 in zip(frc, trials, ons, strict=True)])
        for sk in skews
    }  # fmt: skip

    def cost(skew: int, tau: float | None) -> tuple[float, float]:
        """(least residual, its compliance) at a skew and grip time constant (None: rigid)."""
        F = forces[skew]
        if tau is None:
            return per_time_residual(a_h, v_h, x_h, F)[0], 0.0
        pencil = _Pencil((a_h, v_h, x_h), stack(lagged(tau), skew * T), F)
        return _best_compliance(pencil.rss)

    # Every skew and grip is scored on the same rows: those where the handle's derivatives,
    # and at every skew the force and the derivatives of its lagged force (which end a sample
    # before the record does), exist. A skew reading past a trial's end would otherwise drop
    # rows, and with them residual, and win for it.
    common = np.isfinite(a_h)
    for sk, F in forces.items():
        common &= np.isfinite(F) & np.isfinite(stack(pos, sk * T)[0])
    forces = {sk: np.where(common, F, np.nan) for sk, F in forces.items()}
    n = int(common.sum())
    if n == 0:
        raise IdentificationError("no valid samples in the grip fit window")
    taus = sorted(time_constants_s)
    found: dict[int, tuple[float, Grip]] = {}
    rigid_rss: dict[int, float] = {}
    for skew in map(int, skews):
        rigid_rss[skew] = cost(skew, None)[0]
        found[skew] = (rigid_rss[skew], RIGID)
        if grip is not None:
            if grip.compliance_m_per_n > 0.0:
                tau_g = grip.time_constant_s
                pencil = _Pencil((a_h, v_h, x_h), stack(lagged(tau_g), skew * T), forces[skew])
                found[skew] = (pencil.rss(grip.compliance_m_per_n), grip)
            continue
        for tau in taus:
            c, kappa = cost(skew, tau)
            if kappa > 0.0 and c < found[skew][0]:
                found[skew] = (c, Grip(kappa, float(tau)))
    import scipy.optimize

    rigid = rigid_rss.get(0, rigid_rss[int(skews[0])])
    for skew in sorted(found, key=lambda k: found[k][0])[:3]:
        c0, g0 = found[skew]
        if grip is not None or g0 is RIGID or len(taus) < 2:
            continue
        i = taus.index(g0.time_constant_s)
        lo, hi = taus[max(i - 1, 0)], taus[min(i + 1, len(taus) - 1)]
        res = scipy.optimize.minimize_scalar(
            lambda tau: cost(skew, float(tau))[0],  # noqa: B023
            bounds=(lo, hi), method="bounded", options={"xatol": 1e-4},
        )  # fmt: skip
        c, kappa = cost(skew, float(res.x))
        if kappa > 0.0 and c < c0:
            found[skew] = (c, Grip(kappa, float(res.x)))
    best = min(found, key=lambda k: found[k][0])
    per_skew = np.array([found[int(k)][0] for k in skews])
    return GripEstimate(
        found[best][1], best, float(np.sqrt(max(found[best][0], 0.0) / n)),
        float(np.sqrt(max(rigid, 0.0) / n)), np.asarray(skews, dtype=np.int64),
        np.sqrt(np.maximum(per_skew, 0.0) / n),
    )  # fmt: skip
