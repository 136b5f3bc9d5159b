r"""Fit of the "proposed model": exponentially decaying damping and stiffness.

.. math::

    c(t) = c_\infty + (c_0 - c_\infty)e^{-t/\tau}, \quad
    k(t) = k_\infty + (k_0 - k_\infty)e^{-t/\tau}, \quad m \text{ constant},

with :math:`t` the time since movement onset and one :math:`\tau` for both. The six
parameters are fitted by ``scipy.optimize.least_squares`` directly on the force residual
:math:`f - m\ddot x - c(t)\dot x - k(t)x` of all aligned trials, started from a
variable-projection grid search over :math:`\tau` (for fixed :math:`\tau` the model is
linear). Confidence intervals: :math:`\hat\sigma^2 (J^TJ)^{-1}` at the solution with
Student-t quantiles, as asked of a textbook fit; they assume white residuals, so they are
optimistic when the residual is coloured (filtered force, model error, errors in the
differentiated position). A Newey-West sandwich covariance is reported as well and is the
default of :meth:`ProposedModelFit.ci95`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..impedance import ScheduleLaw, exponential_decay, exponential_schedule
from .errors import IdentificationError
from .trials import AlignedTrials, Trial, align_trials

FloatArray = NDArray[np.float64]

#: Order of the fitted parameters in ``ProposedModelFit.covariance`` and ``ci95_halfwidth``.
PARAMETER_NAMES: tuple[str, ...] = (
    "mass_kg",
    "damping0_nspm",
    "damping_inf_nspm",
    "stiffness0_npm",
    "stiffness_inf_npm",
    "tau_s",
)


@dataclass(frozen=True, eq=False)
class ImpedanceSchedule:
    """A tabulated impedance schedule over time since onset.

    Attributes:
        time_s: Time since onset, shape ``(N,)`` [s].
        damping_nspm: :math:`c(t)`, shape ``(N,)`` [N s/m].
        stiffness_npm: :math:`k(t)`, shape ``(N,)`` [N/m].
        mass_kg: Constant mass [kg].
    """

    time_s: FloatArray
    damping_nspm: FloatArray
    stiffness_npm: FloatArray
    mass_kg: float


@dataclass(frozen=True, eq=False)
class ProposedModelFit:
    """Fitted proposed model with 95 % confidence intervals.

    Attributes:
        mass_kg: :math:`m` [kg].
        damping0_nspm: :math:`c_0` [N s/m].
        damping_inf_nspm: :math:`c_\\infty` [N s/m].
        stiffness0_npm: :math:`k_0` [N/m].
        stiffness_inf_npm: :math:`k_\\infty` [N/m].
        tau_s: :math:`\\tau` [s].
        covariance: :math:`\\hat\\sigma^2(J^TJ)^{-1}`, shape ``(6, 6)``, order
            ``PARAMETER_NAMES``; assumes white residuals.
        ci95_halfwidth: Half-widths of the 95 % intervals from ``covariance``, shape ``(6,)``.
        covariance_hac: Newey-West (heteroscedasticity and autocorrelation consistent)
            sandwich covariance, shape ``(6, 6)``; use it when the residual is coloured, e.g.
            with a filtered force (the default), where ``covariance`` is several times too
            small.
        ci95_halfwidth_hac: Half-widths of the 95 % intervals from ``covariance_hac``.
            An interval is NaN where rounding left its variance negative (a parameter the
            data do not determine, e.g. a time constant far beyond the fit window).
        residual_rms_n: RMS force residual [N].
        n_samples: Number of samples fitted.
    """

    mass_kg: float
    damping0_nspm: float
    damping_inf_nspm: float
    stiffness0_npm: float
    stiffness_inf_npm: float
    tau_s: float
    covariance: FloatArray
    ci95_halfwidth: FloatArray
    covariance_hac: FloatArray
    ci95_halfwidth_hac: FloatArray
    residual_rms_n: float
    n_samples: int

    @property
    def values(self) -> FloatArray:
        """Parameter vector in ``PARAMETER_NAMES`` order, shape ``(6,)``."""
        return np.array([getattr(self, name) for name in PARAMETER_NAMES])

    def ci95(self, name: str, *, hac: bool = True) -> tuple[float, float]:
        """95 % confidence interval of one parameter.

        Args:
            name: One of ``PARAMETER_NAMES``.
            hac: Use the Newey-West interval (default) instead of the white-noise one.
        """
        if name not in PARAMETER_NAMES:
            raise IdentificationError(
                f"unknown parameter {name!r}; valid: {', '.join(PARAMETER_NAMES)}"
            )
        value = float(getattr(self, name))
        widths = self.ci95_halfwidth_hac if hac else self.ci95_halfwidth
        half = float(widths[PARAMETER_NAMES.index(name)])
        return value - half, value + half

    def law(self) -> ScheduleLaw:
        """The fitted model as the robot's ``proposed`` law (exponential schedule).

        Damping and stiffness are clipped at 0 (a law's values are non-negative; noise can push
        a final value slightly below).  The arm mass is not part of the law: the robot's
        virtual mass is ``robot.impedance.virtual_mass_kg``.
        """
        return proposed_law(self)

    def damping_nspm(self, time_s: ArrayLike) -> FloatArray:
        """:math:`c(t)` at times since onset ``time_s`` [s] → [N s/m] (unclipped)."""
        t = np.asarray(time_s, dtype=float)
        return np.asarray(
            exponential_schedule(t, self.damping0_nspm, self.damping_inf_nspm, self.tau_s)
        )

    def stiffness_npm(self, time_s: ArrayLike) -> FloatArray:
        """:math:`k(t)` at times since onset ``time_s`` [s] → [N/m] (unclipped)."""
        t = np.asarray(time_s, dtype=float)
        return np.asarray(
            exponential_schedule(t, self.stiffness0_npm, self.stiffness_inf_npm, self.tau_s)
        )

    def schedule(
        self, *, duration_s: float = 1.0, sample_time_s: float = 1e-3
    ) -> ImpedanceSchedule:
        """Tabulate :math:`c(t), k(t)` on ``0, T, 2T, ... <= duration_s``.

        Args:
            duration_s: Last time of the table [s].
            sample_time_s: Spacing [s].
        """
        if not (duration_s > 0.0 and sample_time_s > 0.0):
            raise IdentificationError("duration_s and sample_time_s must be > 0")
        t = np.arange(int(np.floor(duration_s / sample_time_s + 1e-9)) + 1, dtype=float)
        t *= sample_time_s
        return ImpedanceSchedule(t, self.damping_nspm(t), self.stiffness_npm(t), self.mass_kg)


def _model_parts(
    aligned: AlignedTrials, fit_window_s: tuple[float, float]
) -> tuple[NDArray[np.int64], FloatArray, FloatArray, FloatArray, FloatArray, FloatArray]:
    t = np.broadcast_to(aligned.time_since_onset_s, aligned.force_n.shape)
    trial = np.broadcast_to(np.arange(t.shape[0])[:, None], t.shape)
    sel = aligned.valid & (t >= fit_window_s[0]) & (t <= fit_window_s[1])
    return (
        trial[sel],
        t[sel],
        aligned.acceleration_mps2[sel],
        aligned.velocity_mps[sel],
        aligned.position_m[sel],
        aligned.force_n[sel],
    )


def proposed_law(fit: Any) -> ScheduleLaw:
    """A fit's proposed model (anything with ``damping0_nspm``, ``damping_inf_nspm``,
    ``stiffness0_npm``, ``stiffness_inf_npm``, ``tau_s``) as the robot's ``proposed`` law, the
    damping and stiffness clipped at 0 (a law's values are non-negative)."""
    return ScheduleLaw(
        shape="exponential",
        c0_nspm=max(fit.damping0_nspm, 0.0),
        c_inf_nspm=max(fit.damping_inf_nspm, 0.0),
        k0_npm=max(fit.stiffness0_npm, 0.0),
        k_inf_npm=max(fit.stiffness_inf_npm, 0.0),
        tau_s=fit.tau_s,
    )


def _root_variances(cov: FloatArray) -> FloatArray:
    """Standard deviations from a covariance's diagonal; NaN where rounding made a variance
    negative (the sandwich of an ill-conditioned fit), without numpy's invalid-value warning."""
    d = np.diag(cov)
    return np.sqrt(np.where(d >= 0.0, d, np.nan))


def fit_proposed_model_aligned(
    aligned: AlignedTrials,
    *,
    fit_window_s: tuple[float, float] = (0.0, np.inf),
    tau_grid_s: ArrayLike | None = None,
    hac_lag_samples: int = 100,
) -> ProposedModelFit:
    """Fit the proposed model to aligned trials (see module docstring).

    Args:
        aligned: Output of :func:`coopcarry.identification.trials.align_trials`.
        fit_window_s: Times since onset ``(start, end)`` to fit [s].
        tau_grid_s: Candidate :math:`\\tau` values for the start [s]; default 40 values
            log-spaced over 5 ms to 2 s.
        hac_lag_samples: Bartlett window length ``L`` of the Newey-West covariance [samples];
            should exceed the residual's correlation time (about ``fs / cutoff_hz`` samples
            when the force is low-pass filtered).

    Raises:
        IdentificationError: Too few samples.
    """
    if hac_lag_samples < 0:
        raise IdentificationError(f"hac_lag_samples must be >= 0, got {hac_lag_samples}")
    trial, t, acc, vel, pos, f = _model_parts(aligned, fit_window_s)
    if f.size < 12:
        raise IdentificationError(f"need at least 12 samples in the fit window, got {f.size}")
    grid = np.geomspace(5e-3, 2.0, 40) if tau_grid_s is None else np.asarray(tau_grid_s, float)

    # Variable projection start: for fixed tau, f = [acc, vel, e*vel, pos, e*pos] @ linear.
    best: tuple[float, float, FloatArray] | None = None
    for tau in grid:
        e = exponential_decay(t, tau)
        A = np.column_stack([acc, vel, e * vel, pos, e * pos])
        scale = np.linalg.norm(A, axis=0)
        scale[scale == 0.0] = 1.0
        lin, *_ = np.linalg.lstsq(A / scale, f, rcond=None)
        lin = lin / scale
        rss = float(np.sum((f - A @ lin) ** 2))
        if best is None or rss < best[0]:
            best = (rss, float(tau), lin)
    assert best is not None
    _, tau0, lin = best
    m0, cinf, dc, kinf, dk = lin
    x0 = np.array([m0, cinf + dc, cinf, kinf + dk, kinf, tau0])

    def residual(p: FloatArray) -> FloatArray:
        m, c0, ci, k0, ki, tau = p
        e = exponential_decay(t, tau)
        return np.asarray(f - m * acc - (ci + (c0 - ci) * e) * vel - (ki + (k0 - ki) * e) * pos)

    def jacobian(p: FloatArray) -> FloatArray:
        _, c0, ci, k0, ki, tau = p
        e = exponential_decay(t, tau)
        dtau = -((c0 - ci) * vel + (k0 - ki) * pos) * e * t / tau**2
        return np.column_stack([-acc, -e * vel, -(1 - e) * vel, -e * pos, -(1 - e) * pos, dtau])

    lower = np.array([-np.inf] * 5 + [1e-4])
    x0[5] = max(x0[5], 2e-4)
    import scipy.optimize  # where used, as scipy.signal (regressor.py): its import costs 1 s
    import scipy.special  # Student's t quantile without scipy.stats' 2.5 s import

    sol = scipy.optimize.least_squares(
        residual, x0, jac=jacobian, bounds=(lower, np.inf), x_scale="jac", method="trf"
    )
    r = sol.fun
    dof = f.size - 6
    sigma2 = float(r @ r) / dof
    J = sol.jac
    _, sv, vt = np.linalg.svd(J, full_matrices=False)
    cov = sigma2 * (vt.T / sv**2) @ vt
    tq = float(scipy.special.stdtrit(dof, 0.975))  # scipy.stats.t.ppf(0.975, dof)
    half = tq * _root_variances(cov)
    # Newey-West: bread (J^T J)^-1, meat sum over lags |l| <= L of Bartlett-weighted score
    # cross products within each trial (samples of different trials are independent).
    bread = (vt.T / sv**2) @ vt
    score = J * r[:, None]
    meat = score.T @ score
    for lag in range(1, hac_lag_samples + 1):
        same = trial[lag:] == trial[:-lag]
        if not same.any():
            break
        g = score[lag:][same].T @ score[:-lag][same]
        meat += (1.0 - lag / (hac_lag_samples + 1)) * (g + g.T)
    cov_hac = bread @ meat @ bread * (f.size / dof)
    half_hac = tq * _root_variances(cov_hac)
    m, c0, ci, k0, ki, tau = (float(v) for v in sol.x)
    return ProposedModelFit(
        mass_kg=m,
        damping0_nspm=c0,
        damping_inf_nspm=ci,
        stiffness0_npm=k0,
        stiffness_inf_npm=ki,
        tau_s=tau,
        covariance=cov,
        ci95_halfwidth=half,
        covariance_hac=cov_hac,
        ci95_halfwidth_hac=half_hac,
        residual_rms_n=float(np.sqrt(np.mean(r * r))),
        n_samples=int(f.size),
    )


def fit_proposed_model(
    trials: Sequence[Trial],
    *,
    onsets_s: ArrayLike | None = None,
    fit_window_s: tuple[float, float] = (0.0, np.inf),
    cutoff_hz: float | None = 30.0,
    filter_order: int = 4,
    filter_force: bool = True,
    threshold_mps: float = 0.02,
) -> ProposedModelFit:
    """Align trials at onset and fit the proposed model.

    Args:
        trials: Repeated movements with a common sample time.
        onsets_s: Onset per trial [s]; ``None`` detects them.
        fit_window_s: Times since onset ``(start, end)`` to fit [s].
        cutoff_hz: Zero-phase low-pass cutoff for the position [Hz]; ``None`` for none.
        filter_order: Butterworth order of the single pass.
        filter_force: Filter the force with the same filter.
        threshold_mps: Onset detection threshold [m/s].
    """
    aligned = align_trials(
        trials,
        onsets_s=onsets_s,
        cutoff_hz=cutoff_hz,
        filter_order=filter_order,
        filter_force=filter_force,
        threshold_mps=threshold_mps,
    )
    lag = hac_lag_samples(cutoff_hz, aligned.sample_time_s)
    return fit_proposed_model_aligned(aligned, fit_window_s=fit_window_s, hac_lag_samples=lag)


def hac_lag_samples(cutoff_hz: float | None, sample_time_s: float) -> int:
    """Newey-West window for a residual low-pass filtered at ``cutoff_hz`` [Hz].

    Its correlation time is about ``fs / cutoff`` samples; the window covers 3 of them
    (100 samples without a filter).
    """
    return 100 if cutoff_hz is None else int(np.ceil(3.0 / (cutoff_hz * sample_time_s)))
