r"""Ensemble least squares with an unknown stiffness origin per trial.

Eq. 9 measures :math:`x` from the start of the movement, but where a real (or simulated) arm's
spring is relaxed is not observable from the position alone: the testbed's follower resets it
when it *feels* the movement, some way into it, and a human may do anything similar. With a
wrong origin :math:`k(t)` absorbs a trial-dependent offset and the ensemble is biased. Here
each trial :math:`i` gets an origin :math:`o_i` (relative to its position at onset) and

.. math::  f_i(t_j) = m_j\ddot x_i + c_j\dot x_i + k_j\,(x_i(t_j) - o_i)

is fitted by variable projection: for given :math:`o` the :math:`(m, c, k)_j` are the
per-time least-squares solutions of :func:`coopcarry.identification.ensemble.ensemble_from_aligned`,
and :math:`o` minimises the remaining residual (Levenberg-Marquardt on the normal equations
of the Kaufman approximation of the Jacobian, :func:`_fit_origins`). The origins are fitted on
``fit_window_s`` (where the stiffness is large enough to inform them); the result is then
reported on the whole grid.
Alternating least squares converges far too slowly here (sub-micrometre steps).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from .ensemble import EnsembleResult, ensemble_from_aligned
from .errors import IdentificationError
from .trials import AlignedTrials

FloatArray = NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class OriginFit:
    """Result of :func:`ensemble_with_origins`.

    Attributes:
        ensemble: The ensemble estimate with the fitted origins applied.
        origins_m: Origin of each trial relative to its position at onset, shape
            ``(n_trials,)`` [m] (the stiffness acts on ``x - o``).
        residual_rms_n: RMS force residual over the fit window [N].
    """

    ensemble: EnsembleResult
    origins_m: FloatArray
    residual_rms_n: float


def _per_time(
    phi: FloatArray, f: FloatArray, ok: NDArray[np.bool_]
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Per-time LS on (n, J, 3) rows: theta (J, 3), residual (n, J), G^-1 scaled (J, 3, 3)."""
    P = np.where(ok[..., None], phi, 0.0)
    F = np.where(ok, f, 0.0)
    scale = np.sqrt(np.einsum("ijk,ijk->jk", P, P))
    scale[scale == 0.0] = 1.0
    Ps = P / scale[None]
    G = np.einsum("ijk,ijl->jkl", Ps, Ps, optimize=True) + 1e-12 * np.eye(3)
    Ginv = np.linalg.inv(G)
    theta = np.einsum("jkl,jl->jk", Ginv, np.einsum("ijl,ij->jl", Ps, F)) / scale
    r = F - np.einsum("ijk,jk->ij", P, theta)
    return theta, r, Ginv / (scale[:, :, None] * scale[:, None, :])


def per_time_residual(
    A: FloatArray, V: FloatArray, X: FloatArray, F: FloatArray
) -> tuple[float, int]:
    """Residual sum of squares [N²] and number of rows of the per-time least squares of
    ``F = m A + c V + k X`` over trials (rows ``(n, J)`` each; non-finite entries skipped)."""
    ok = np.isfinite(A) & np.isfinite(V) & np.isfinite(X) & np.isfinite(F)
    P = np.where(ok[..., None], np.stack([A, V, X], axis=-1), 0.0)
    Fz = np.where(ok, F, 0.0)
    scale = np.sqrt(np.einsum("ijk,ijk->jk", P, P))
    scale[scale == 0.0] = 1.0
    Ps = P / scale[None]
    G = np.einsum("ijk,ijl->jkl", Ps, Ps, optimize=True) + 1e-12 * np.eye(3)
    b = np.einsum("ijk,ij->jk", Ps, Fz)
    theta = np.linalg.solve(G, b[..., None])[..., 0]
    return float(np.sum(Fz * Fz) - np.einsum("jk,jk->", theta, b)), int(ok.sum())


def _fit_origins(
    rows: Callable[[FloatArray], FloatArray],
    F: FloatArray,
    ok: NDArray[np.bool_],
    n: int,
    *,
    max_iterations: int = 200,
    tolerance: float = 1e-10,
) -> tuple[FloatArray, FloatArray]:
    """The origins minimising the variable-projection residual (Levenberg-Marquardt).

    With ``r_j`` the residual of time ``j`` after its per-time least squares and ``M_j`` the
    projection onto the complement of that time's regressor columns (on its valid rows), the
    Kaufman Jacobian is ``k_j M_j``; as ``M_j`` is a projection and ``r_j`` lies in its range,
    the normal equations need only ``J^T J = sum_j k_j^2 M_j`` (trials x trials) and
    ``J^T r = sum_j k_j r_j``: no Jacobian of (times x trials) rows is formed, which makes a fit
    of 100 trials about 50 times faster than ``scipy.optimize.least_squares`` on the same
    problem (a test holds the two to the same optimum).

    Returns:
        The origins ``(n,)`` [m] and the residual ``(n, J)`` [N] at them.
    """
    o = np.zeros(n)
    theta, r, Ginv = _per_time(rows(o), F, ok)
    cost = float(np.sum(r * r))
    lam = 1e-3
    okf = ok.astype(float)
    for _ in range(max_iterations):
        k = theta[:, 2]
        P = np.where(ok[..., None], rows(o), 0.0)
        # sum_j k_j^2 P_j G_j^-1 P_j^T as one matrix product over (time, column).
        B = np.einsum("ijk,jkl->ijl", P, Ginv * (k * k)[:, None, None], optimize=True)
        Q = B.reshape(n, -1) @ P.reshape(n, -1).T
        H = np.diag(okf @ (k * k)) - Q
        g = r @ k  # J^T r (d r / d o = k_j M_j, and M_j r_j = r_j)
        d = np.diag(H).copy()
        d[d <= 0.0] = 1.0
        while True:
            step = np.linalg.solve(H + lam * np.diag(d), -g)
            o_new = o + step
            th_new, r_new, G_new = _per_time(rows(o_new), F, ok)
            cost_new = float(np.sum(r_new * r_new))
            if cost_new <= cost:
                break
            lam *= 4.0
            if lam > 1e12:
                return o, r
        done = cost - cost_new <= tolerance * max(cost, 1e-300) or (np.max(np.abs(step)) <= 1e-12)
        o, theta, r, Ginv, cost = o_new, th_new, r_new, G_new, cost_new
        lam = max(lam / 3.0, 1e-12)
        if done:
            break
    return o, r


def ensemble_with_origins(
    aligned: AlignedTrials,
    *,
    fit_window_s: tuple[float, float] = (0.0, 0.5),
    window: int = 0,
) -> OriginFit:
    """Ensemble estimate with one fitted stiffness origin per trial (module docstring).

    Args:
        aligned: Trials aligned at the impedance onset
            (:func:`coopcarry.identification.trials.align_trials`).
        fit_window_s: Times since onset used to fit the origins [s].
        window: Pooling half-width of the final ensemble [samples].

    Raises:
        IdentificationError: Too few trials or samples in the fit window.
    """
    g = aligned.time_since_onset_s
    sel = (g >= fit_window_s[0]) & (g <= fit_window_s[1])
    # At the onset itself every trial's position is 0 by construction, so that time's stiffness
    # column is -o: it says nothing about the origins' size and makes the start o = 0 singular
    # (its per-time stiffness is then unbounded).  Such times are left out of the origin fit.
    x_abs = np.where(aligned.valid, np.abs(aligned.position_m), 0.0)
    sel &= x_abs.max(axis=0) > 1e-12
    n = aligned.position_m.shape[0]
    if n < 4 or sel.sum() < 10:
        raise IdentificationError(
            f"need >= 4 trials and >= 10 samples in the origin fit window, got {n} and "
            f"{int(sel.sum())}"
        )
    ok = aligned.valid[:, sel]
    A = np.nan_to_num(aligned.acceleration_mps2[:, sel])
    V = np.nan_to_num(aligned.velocity_mps[:, sel])
    X = np.nan_to_num(aligned.position_m[:, sel])
    F = np.nan_to_num(aligned.force_n[:, sel])

    def rows(o: FloatArray) -> FloatArray:
        return np.stack([A, V, X - o[:, None]], axis=-1)

    origins, r = _fit_origins(rows, F, ok, n)
    shifted = replace(aligned, position_m=aligned.position_m - origins[:, None])
    ens = ensemble_from_aligned(shifted, window=window)
    r = r[ok]
    return OriginFit(ens, origins, float(np.sqrt(np.mean(r * r))) if r.size else float("nan"))
