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

from .batch import batch_least_squares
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
    est = np.full((J, 3), np.nan)
    se = np.full((J, 3), np.nan)
    cond = np.full(J, np.inf)
    n_rows = np.zeros(J, dtype=np.int64)
    for j in range(J):
        lo, hi = max(0, j - window), min(J, j + window + 1)
        mask = ok[:, lo:hi]
        A = phi[:, lo:hi][mask]
        b = f[:, lo:hi][mask]
        n_rows[j] = b.size
        if b.size < 4:
            continue
        try:
            res = batch_least_squares(A, b)
        except IdentificationError:
            continue
        est[j], se[j], cond[j] = res.theta, res.std_error, res.cond_scaled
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
