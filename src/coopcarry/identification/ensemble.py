r"""Ensemble least squares: time-varying impedance from repeated trials, without forgetting.

At each time :math:`t_j = jT` since movement onset, every trial :math:`i` contributes the
row :math:`\varphi_i(t_j) = [\ddot x_i, \dot x_i, x_i]` and target :math:`f_i(t_j)` (optionally
the rows of :math:`t_{j-w} \dots t_{j+w}` too), and

.. math::  [m, c, k](t_j) = \arg\min_\theta \sum_i \lVert f_i - \varphi_i^T\theta \rVert^2 .

Unlike a recursive estimator there is no memory, hence no lag: the estimate at :math:`t_j`
uses only data at :math:`t_j` (± ``window`` samples). The price is that the trials must
differ. Scaled copies of one movement make the rows collinear: for minimum-jerk movements of
amplitude :math:`A` and duration :math:`t_f`, :math:`x \approx 10At^3/t_f^3`,
:math:`\dot x \approx 3x/t`, :math:`\ddot x \approx 6x/t^2` early in the movement, so every
trial's row is the same vector times :math:`A/t_f^3` and :math:`(m, c, k)` are not
separable; different durations separate them only at the relative level :math:`\sim t/t_f`.
Trials that include a small perturbation (a human's own variability, or a deliberate
multisine) make the ensemble well conditioned. ``condition_number`` reports how well.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .errors import IdentificationError
from .trials import AlignedTrials, Trial, align_trials

FloatArray = NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class EnsembleResult:
    """Time-varying impedance estimated across trials.

    Attributes:
        time_since_onset_s: Shape ``(J,)`` [s].
        mass_kg: :math:`m(t)`, shape ``(J,)`` [kg]; NaN where not identifiable.
        damping_nspm: :math:`c(t)`, shape ``(J,)`` [N s/m].
        stiffness_npm: :math:`k(t)`, shape ``(J,)`` [N/m].
        std_error: Standard errors of ``(m, c, k)``, shape ``(J, 3)`` (white-noise model).
        condition_number: Condition number of the column-scaled rows at each time, shape
            ``(J,)``; ``inf`` where rank deficient.
        n_rows: Rows used at each time, shape ``(J,)``.
        onsets_s: Onset used for each trial [s].
    """

    time_since_onset_s: FloatArray
    mass_kg: FloatArray
    damping_nspm: FloatArray
    stiffness_npm: FloatArray
    std_error: FloatArray
    condition_number: FloatArray
    n_rows: NDArray[np.int64]
    onsets_s: FloatArray

    @property
    def m(self) -> FloatArray:
        """Alias of ``mass_kg`` [kg]."""
        return self.mass_kg

    @property
    def c(self) -> FloatArray:
        """Alias of ``damping_nspm`` [N s/m]."""
        return self.damping_nspm

    @property
    def k(self) -> FloatArray:
        """Alias of ``stiffness_npm`` [N/m]."""
        return self.stiffness_npm


def ensemble_from_aligned(aligned: AlignedTrials, *, window: int = 0) -> EnsembleResult:
    """Ensemble least squares on already aligned trials (see module docstring).

    Args:
        aligned: Output of :func:`coopcarry.identification.trials.align_trials`.
        window: Half-width ``w`` of the pooling window [samples]; rows from ``j - w`` to
            ``j + w`` (clipped to the grid) enter the fit at ``j``.

    Returns:
        The estimates per time since onset.
    """
    if window < 0:
        raise IdentificationError(f"window must be >= 0 samples, got {window}")
    J = aligned.time_since_onset_s.size
    phi = np.stack(
        [aligned.acceleration_mps2, aligned.velocity_mps, aligned.position_m], axis=-1
    )  # (n_trials, J, 3)
    f = aligned.force_n
    ok = aligned.valid
    # Every time's rows in one stack, invalid rows zeroed: a zero row changes neither the
    # solution nor the singular values, so each time's fit is the least squares of its valid
    # rows (batch_least_squares, solved for all times at once through a stacked SVD).
    offsets = range(-window, window + 1)
    A = np.zeros((J, len(offsets) * phi.shape[0], 3))
    b = np.zeros((J, A.shape[1]))
    used = np.zeros((J, A.shape[1]), dtype=bool)
    idx = np.arange(J)
    for i, off in enumerate(offsets):
        src = idx + off
        inside = (src >= 0) & (src < J)
        rows = slice(i * phi.shape[0], (i + 1) * phi.shape[0])
        m = np.zeros((J, phi.shape[0]), dtype=bool)
        m[inside] = ok[:, src[inside]].T
        m &= np.isfinite(f[:, np.clip(src, 0, J - 1)].T)
        m &= np.isfinite(phi[:, np.clip(src, 0, J - 1)]).all(axis=-1).T
        vals = np.where(m[..., None], np.transpose(phi[:, np.clip(src, 0, J - 1)], (1, 0, 2)), 0.0)
        A[:, rows] = vals
        b[:, rows] = np.where(m, f[:, np.clip(src, 0, J - 1)].T, 0.0)
        used[:, rows] = m
    est, se, cond, n_rows = _stacked_least_squares(A, b, used.sum(axis=1))
    return EnsembleResult(
        time_since_onset_s=aligned.time_since_onset_s,
        mass_kg=est[:, 0],
        damping_nspm=est[:, 1],
        stiffness_npm=est[:, 2],
        std_error=se,
        condition_number=cond,
        n_rows=n_rows,
        onsets_s=aligned.onsets_s,
    )


def _stacked_least_squares(
    A: FloatArray, b: FloatArray, n_rows: NDArray[np.int64]
) -> tuple[FloatArray, FloatArray, FloatArray, NDArray[np.int64]]:
    """:func:`~coopcarry.identification.batch.batch_least_squares` for a stack of problems.

    Args:
        A: Regressors, shape ``(J, R, n)``, invalid rows zero.
        b: Targets, shape ``(J, R)``, invalid rows zero.
        n_rows: Valid rows of each problem, shape ``(J,)``.

    Returns:
        Estimates and standard errors ``(J, n)``, scaled condition numbers ``(J,)`` (``inf``
        where not solved) and ``n_rows``; NaN estimates where a problem has fewer than
        ``n + 1`` rows, a zero column or is rank deficient (where the plain function raises).
    """
    J, R, n = A.shape
    est = np.full((J, n), np.nan)
    se = np.full((J, n), np.nan)
    cond = np.full(J, np.inf)
    scale = np.sqrt(np.einsum("jri,jri->ji", A, A))
    solvable = (n_rows >= n + 1) & (scale > 0.0).all(axis=1)
    if not solvable.any():
        return est, se, cond, n_rows
    Aj, bj, sc = A[solvable], b[solvable], scale[solvable]
    As = Aj / sc[:, None, :]
    u, sv, vt = np.linalg.svd(As, full_matrices=False)
    # numpy.linalg.lstsq's default cut-off (rcond=None): eps * max(M, N) * largest value.
    tol = np.finfo(float).eps * max(R, n) * sv[:, :1]
    full = (sv > tol).all(axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):  # rank-deficient times: dropped below
        coef = np.einsum("jri,jr->ji", u, bj) / sv
        sol = np.einsum("jik,ji->jk", vt, coef)
        theta = sol / sc
        r = bj - np.einsum("jri,ji->jr", Aj, theta)
        nr = n_rows[solvable]
        sigma2 = np.einsum("jr,jr->j", r, r) / (nr - n)
        inv_s = np.einsum("jki,jk,jkl->jil", vt, 1.0 / sv**2, vt)
        var = sigma2[:, None] * np.einsum("jii->ji", inv_s) / sc**2
    where = np.flatnonzero(solvable)[full]
    est[where] = theta[full]
    se[where] = np.sqrt(var[full])
    cond[where] = sv[full, 0] / sv[full, -1]
    return est, se, cond, n_rows


def ensemble_least_squares(
    trials: Sequence[Trial],
    *,
    onsets_s: ArrayLike | None = None,
    window: int = 0,
    cutoff_hz: float | None = 30.0,
    filter_order: int = 4,
    filter_force: bool = True,
    horizon_s: float | None = None,
    threshold_mps: float = 0.02,
) -> EnsembleResult:
    """Align trials at movement onset and fit :math:`m(t), c(t), k(t)` across them.

    Args:
        trials: Repeated movements with a common sample time (at least 4, and they must
            differ: see the module docstring).
        onsets_s: Onset per trial [s]; ``None`` detects them
            (:func:`coopcarry.identification.trials.detect_onset`).
        window: Pooling half-width [samples].
        cutoff_hz: Zero-phase low-pass cutoff for the position [Hz] (30 Hz default is our
            choice for arm movements below ~15 Hz); ``None`` for no filter.
        filter_order: Butterworth order of the single pass.
        filter_force: Filter the force with the same filter.
        horizon_s: Length of the grid after onset [s]; default the longest trial.
        threshold_mps: Onset detection threshold [m/s].

    Returns:
        The estimates per time since onset.
    """
    aligned = align_trials(
        trials,
        onsets_s=onsets_s,
        cutoff_hz=cutoff_hz,
        filter_order=filter_order,
        filter_force=filter_force,
        horizon_s=horizon_s,
        threshold_mps=threshold_mps,
    )
    return ensemble_from_aligned(aligned, window=window)
