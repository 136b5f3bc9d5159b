r"""Ensemble least squares with an unknown stiffness origin per trial.

Eq. 9 measures :math:`x` from the start of the movement, but where a real (or simulated) arm's
spring is relaxed is not observable from the position alone: the testbed's follower resets it
when it *feels* the movement, some way into it, and a human may do anything similar. With a
wrong origin :math:`k(t)` absorbs a trial-dependent offset and the ensemble is biased. Here
each trial :math:`i` gets an origin :math:`o_i` (relative to its position at onset) and

.. math::  f_i(t_j) = m_j\ddot x_i + c_j\dot x_i + k_j\,(x_i(t_j) - o_i)

is fitted by variable projection: for given :math:`o` the :math:`(m, c, k)_j` are the
per-time least-squares solutions of :func:`coopcarry.identification.ensemble.ensemble_from_aligned`,
and :math:`o` minimises the remaining residual (``scipy.optimize.least_squares`` with the
Kaufman approximation of the Jacobian). The origins are fitted on ``fit_window_s`` (where the
stiffness is large enough to inform them); the result is then reported on the whole grid.
Alternating least squares converges far too slowly here (sub-micrometre steps).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
import scipy.optimize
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
    G = np.einsum("ijk,ijl->jkl", Ps, Ps) + 1e-12 * np.eye(3)
    Ginv = np.linalg.inv(G)
    theta = np.einsum("jkl,ijl,ij->jk", Ginv, Ps, F) / scale
    r = F - np.einsum("ijk,jk->ij", P, theta)
    return theta, r, Ginv / (scale[:, :, None] * scale[:, None, :])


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
    eye = np.eye(n)

    def rows(o: FloatArray) -> FloatArray:
        return np.stack([A, V, X - o[:, None]], axis=-1)

    def fun(o: FloatArray) -> FloatArray:
        _, r, _ = _per_time(rows(o), F, ok)
        return r.ravel()

    def jac(o: FloatArray) -> FloatArray:
        phi = rows(o)
        theta, _, Ginv = _per_time(phi, F, ok)
        P = np.where(ok[..., None], phi, 0.0)
        # d r_ij / d o_l = k_j (delta_il - phi_ij^T G_j^-1 phi_lj)  (Kaufman), masked rows 0.
        Q = np.einsum("ijk,jkl,mjl->jim", P, Ginv, P)  # (J, n, n)
        Jm = theta[:, 2][:, None, None] * (eye[None] * ok.T[:, :, None] - Q)
        return np.asarray(Jm.transpose(1, 0, 2).reshape(-1, n))

    sol = scipy.optimize.least_squares(fun, np.zeros(n), jac=jac, x_scale=0.01, method="lm")
    origins = np.asarray(sol.x, dtype=float)
    shifted = replace(aligned, position_m=aligned.position_m - origins[:, None])
    ens = ensemble_from_aligned(shifted, window=window)
    r = sol.fun[ok.ravel()]
    return OriginFit(ens, origins, float(np.sqrt(np.mean(r * r))) if r.size else float("nan"))
