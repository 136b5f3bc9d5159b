r"""Batch least squares, the reference for constant parameters.

:math:`\hat\theta = \arg\min \lVert y - \Phi\theta\rVert^2` over the valid (finite) rows,
solved with ``numpy.linalg.lstsq`` on the column-scaled regressor (each column divided by its
2-norm, which leaves the solution unchanged and keeps the solver away from needless
rounding), with the residual variance
:math:`\hat\sigma^2 = \lVert y - \Phi\hat\theta\rVert^2/(N - n)` and the covariance
:math:`\hat\sigma^2(\Phi^T\Phi)^{-1}`. The covariance assumes white, homoscedastic residuals;
coloured noise (e.g. a filtered force) makes it optimistic.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .errors import IdentificationError

FloatArray = NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class BatchResult:
    r"""Result of :func:`batch_least_squares`.

    Attributes:
        theta: Estimate, shape ``(n,)``.
        covariance: :math:`\hat\sigma^2(\Phi^T\Phi)^{-1}`, shape ``(n, n)``.
        std_error: Square root of the covariance's diagonal, shape ``(n,)``.
        residual_rms: RMS of :math:`y - \Phi\hat\theta` over the used rows [unit of y].
        cond_raw: 2-norm condition number of :math:`\Phi` as given (depends on units).
        cond_scaled: The same after scaling each column to unit 2-norm.
        n_rows: Number of rows used.
    """

    theta: FloatArray
    covariance: FloatArray
    std_error: FloatArray
    residual_rms: float
    cond_raw: float
    cond_scaled: float
    n_rows: int


def batch_least_squares(phi: ArrayLike, y: ArrayLike) -> BatchResult:
    """Least-squares fit of ``y ≈ phi @ theta`` over the rows without NaN.

    Args:
        phi: Regressor matrix, shape ``(N, n)``.
        y: Targets, shape ``(N,)``.

    Returns:
        Estimate, covariance, residual RMS and condition numbers.

    Raises:
        IdentificationError: On bad shapes, fewer than ``n + 1`` valid rows, or a
            rank-deficient regressor.
    """
    Phi = np.asarray(phi, dtype=float)
    Y = np.asarray(y, dtype=float)
    if Phi.ndim != 2 or Y.shape != (Phi.shape[0],):
        raise IdentificationError(
            f"phi must have shape (N, n) and y shape (N,), got {Phi.shape} and {Y.shape}"
        )
    ok = np.isfinite(Phi).all(axis=1) & np.isfinite(Y)
    A, b = Phi[ok], Y[ok]
    N, n = A.shape
    if N < n + 1:
        raise IdentificationError(f"need at least {n + 1} valid rows for {n} parameters, got {N}")
    scale = np.linalg.norm(A, axis=0)
    if not (scale > 0.0).all():
        raise IdentificationError(
            f"regressor column(s) {np.flatnonzero(scale == 0).tolist()} are 0"
        )
    As = A / scale
    sol, _, rank, sv = np.linalg.lstsq(As, b, rcond=None)
    if rank < n:
        raise IdentificationError(f"regressor is rank deficient (rank {rank} < {n})")
    theta = sol / scale
    r = b - A @ theta
    sigma2 = float(r @ r) / (N - n)
    # (Phi^T Phi)^-1 = S^-1 (As^T As)^-1 S^-1 with As = U diag(sv) V^T.
    _, _, vt = np.linalg.svd(As, full_matrices=False)
    inv_s = (vt.T / sv**2) @ vt
    cov = sigma2 * inv_s / np.outer(scale, scale)
    return BatchResult(
        theta=theta,
        covariance=cov,
        std_error=np.sqrt(np.diag(cov)),
        residual_rms=float(np.sqrt(np.mean(r * r))),
        cond_raw=float(np.linalg.cond(A)),
        cond_scaled=float(sv[0] / sv[-1]),
        n_rows=N,
    )
