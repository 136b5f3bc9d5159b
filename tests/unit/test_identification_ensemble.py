"""Ensemble estimator, onset detection and the proposed-model fit on synthetic trials.

Truth: m = 1.2 kg, c(t) = 3 + 27 e^(-t/0.1) N s/m, k(t) = 20 + 280 e^(-t/0.1) N/m (t since
onset); 18 trials (0.11/0.15/0.19 m x 0.4...1.4 s, 1 kHz), each minimum jerk plus a seeded
random multisine (4 sines, 2-15 Hz, 1 mm RMS, faded in over 50 ms so position, velocity and
acceleration stay continuous at onset); force computed analytically from the analytic
position, then 0.05 N force noise and 1 um position quantisation. Onsets fall between samples.
"""

from __future__ import annotations

import numpy as np
import pytest

from coopcarry.identification import (
    PARAMETER_NAMES,
    IdentificationError,
    Trial,
    align_trials,
    detect_onset,
    ensemble_least_squares,
    fit_proposed_model,
)

from ..analytic import min_jerk

T = 1e-3
M, C0, CINF, K0, KINF, TAU = 1.2, 30.0, 3.0, 300.0, 20.0, 0.1
TRUTH = np.array([M, C0, CINF, K0, KINF, TAU])


def make_trial(
    rng: np.random.Generator, amplitude: float, duration: float, perturbation_rms_m: float
) -> tuple[Trial, float]:
    onset = 0.25 + rng.uniform(0.0, T)
    t = np.arange(round((0.25 + duration + 0.5) / T) + 1) * T
    u = t - onset
    x, v, a = min_jerk(u, amplitude, duration)
    w = 2 * np.pi * rng.uniform(2.0, 15.0, 4)
    arg = np.outer(u, w) + rng.uniform(0, 2 * np.pi, 4)
    amp = perturbation_rms_m * np.sqrt(2.0 / 4)
    s, sd, sdd = (
        amp * np.sin(arg).sum(1),
        amp * (w * np.cos(arg)).sum(1),
        -amp * (w**2 * np.sin(arg)).sum(1),
    )
    r, rd, rdd = min_jerk(u, 1.0, 0.05)  # smooth fade-in of the perturbation
    x, v, a = x + r * s, v + rd * s + r * sd, a + rdd * s + 2 * rd * sd + r * sdd
    decay = np.exp(-np.maximum(u, 0.0) / TAU)
    f = M * a + (CINF + (C0 - CINF) * decay) * v + (KINF + (K0 - KINF) * decay) * x
    f = f + 0.05 * rng.standard_normal(t.size)
    xq = np.round((x + 0.0123) / 1e-6) * 1e-6  # arbitrary origin, 1 um quantisation
    return Trial(t, xq, f), onset


def make_set(seed: int, perturbation_rms_m: float = 1e-3) -> tuple[list[Trial], np.ndarray]:
    rng = np.random.default_rng(seed)
    trials, onsets = [], []
    for amplitude in (0.11, 0.15, 0.19):
        for duration in (0.4, 0.6, 0.8, 1.0, 1.2, 1.4):
            trial, onset = make_trial(rng, amplitude, duration, perturbation_rms_m)
            trials.append(trial)
            onsets.append(onset)
    return trials, np.array(onsets)


@pytest.fixture(scope="module")
def synthetic() -> tuple[list[Trial], np.ndarray]:
    return make_set(seed=1)


def rms_errors(result) -> tuple[float, float, float]:  # type: ignore[no-untyped-def]
    t = result.time_since_onset_s
    sel = (t >= 0.02 - 1e-9) & (t <= 0.4 + 1e-9)
    decay = np.exp(-t[sel] / TAU)
    c_err = np.sqrt(np.mean((result.c[sel] - (CINF + (C0 - CINF) * decay)) ** 2))
    k_err = np.sqrt(np.mean((result.k[sel] - (KINF + (K0 - KINF) * decay)) ** 2))
    m_err = np.sqrt(np.mean((result.m[sel] - M) ** 2))
    return c_err / C0, k_err / K0, m_err / M


def test_onset_detection_accuracy(synthetic: tuple[list[Trial], np.ndarray]) -> None:
    trials, onsets = synthetic
    err_ms = (np.array([detect_onset(tr) for tr in trials]) - onsets) * 1e3
    # Measured (seeds 1-3): 0.4 ms early to 7 ms late, mean 1.0-1.6 ms late.
    assert err_ms.min() > -1.0 and err_ms.max() < 10.0
    assert 0.0 < err_ms.mean() < 3.0


@pytest.mark.parametrize("given_onsets", [True, False])
def test_ensemble_recovers_time_varying_impedance(
    synthetic: tuple[list[Trial], np.ndarray], given_onsets: bool
) -> None:
    trials, onsets = synthetic
    result = ensemble_least_squares(trials, onsets_s=onsets if given_onsets else None, window=5)
    c_err, k_err, m_err = rms_errors(result)
    # Acceptance: < 10 % of peak c, < 20 % of peak k, < 30 % of m (RMS over 0.02-0.4 s).
    # Measured with window=5, 30 Hz filter on position and force: true onsets c 0.71 %,
    # k 2.7 %, m 0.17 %; detected onsets c 0.59 %, k 1.8 %, m 0.17 %.
    assert c_err < 0.10 and k_err < 0.20 and m_err < 0.30
    assert (result.n_rows[5:401] == 18 * 11).all()  # the window is clipped before 5 ms
    assert result.n_rows[0] == 18 * 6
    assert np.isfinite(result.condition_number[20:400]).all()


def test_scaled_minimum_jerk_trials_are_collinear_early() -> None:
    plain, onsets = make_set(seed=1, perturbation_rms_m=0.0)
    perturbed, onsets_p = make_set(seed=1)
    r_plain = ensemble_least_squares(plain, onsets_s=onsets, window=5)
    r_pert = ensemble_least_squares(perturbed, onsets_s=onsets_p, window=5)
    early = slice(10, 50)  # 10-50 ms after onset
    # Measured median condition number: ~250 without, ~10 with the perturbation.
    assert np.median(r_plain.condition_number[early]) > 10 * np.median(
        r_pert.condition_number[early]
    )
    assert rms_errors(r_plain)[1] > 0.5  # k is not identifiable from scaled copies alone


def test_proposed_model_fit_recovers_parameters(synthetic: tuple[list[Trial], np.ndarray]) -> None:
    trials, onsets = synthetic
    fit = fit_proposed_model(trials, onsets_s=onsets, fit_window_s=(0.0, 0.6))
    err = fit.values - TRUTH
    # Measured relative errors (seeds 1-3) <= 1.3 %; tolerance 3 %.
    np.testing.assert_allclose(fit.values, TRUTH, rtol=0.03)
    # The white-noise CI is 3-5x too narrow here (the force is low-pass filtered, so the
    # residual is coloured); the Newey-West CI covers the error to within 1.5x its half-width
    # (measured max |err| / half-width 1.45 over seeds 1-3, 0.85 for seed 1).
    assert (fit.ci95_halfwidth_hac > 2.0 * fit.ci95_halfwidth).all()
    assert (np.abs(err) <= 1.5 * fit.ci95_halfwidth_hac).all()
    lo, hi = fit.ci95("mass_kg")
    assert lo <= M <= hi
    sched = fit.schedule(duration_s=0.5, sample_time_s=T)
    assert sched.time_s.shape == (501,) and sched.time_s[-1] == pytest.approx(0.5)
    np.testing.assert_allclose(sched.damping_nspm[0], fit.damping0_nspm)
    truth_c = CINF + (C0 - CINF) * np.exp(-sched.time_s / TAU)
    assert np.max(np.abs(sched.damping_nspm - truth_c)) < 0.03 * C0
    assert PARAMETER_NAMES[0] == "mass_kg"


def test_proposed_model_fit_with_detected_onsets(synthetic: tuple[list[Trial], np.ndarray]) -> None:
    trials, _ = synthetic
    fit = fit_proposed_model(trials, fit_window_s=(0.0, 0.6))
    # Detected onsets are ~1 ms late on average: measured relative errors <= 1.9 %.
    np.testing.assert_allclose(fit.values, TRUTH, rtol=0.03)


def test_alignment_errors() -> None:
    trials, onsets = make_set(seed=2)
    with pytest.raises(IdentificationError, match="onsets for"):
        align_trials(trials, onsets_s=onsets[:3])
    with pytest.raises(IdentificationError, match="outside"):
        align_trials(trials[:1], onsets_s=[99.0])
    other = Trial(np.arange(100) * 2e-3, np.zeros(100), np.zeros(100))
    with pytest.raises(IdentificationError, match="sample time"):
        align_trials([trials[0], other], onsets_s=[0.25, 0.01])
    with pytest.raises(IdentificationError, match="no movement"):
        detect_onset(Trial(np.arange(100) * T, np.zeros(100), np.zeros(100)))


@pytest.mark.parametrize(("window", "n", "J"), [(0, 9, 60), (3, 9, 60), (2, 12, 7)])
def test_the_stacked_solver_is_least_squares_at_every_time(window: int, n: int, J: int) -> None:
    """The ensemble solves all times at once; each must be batch_least_squares of its rows,
    with rows missing at the grid's first and last times too, and more trials than times."""
    from coopcarry.identification import AlignedTrials, batch_least_squares, ensemble_from_aligned

    rng = np.random.default_rng(5)
    acc, vel, pos = rng.normal(size=(3, n, J))
    force = 1.5 * acc + 20.0 * vel + 300.0 * pos + rng.normal(scale=0.3, size=(n, J))
    vel[2, 1 : J // 3] = np.nan  # a trial that starts late, ends early or has a gap: rows left out
    force[5, 2 * J // 3 :] = np.nan
    force[0, 0] = acc[1, 0] = np.nan  # missing at the first time only
    vel[3, -1] = pos[4, -1] = np.nan  # ... at the last time only
    al = AlignedTrials(np.arange(J) * 1e-3, pos, vel, acc, force, np.arange(n) * 0.1, 1e-3)
    res = ensemble_from_aligned(al, window=window)
    np.testing.assert_array_equal(res.onsets_s, np.arange(n) * 0.1)
    phi = np.stack([acc, vel, pos], axis=-1)
    for j in range(J):
        lo, hi = max(0, j - window), min(J, j + window + 1)
        ref = batch_least_squares(phi[:, lo:hi].reshape(-1, 3), force[:, lo:hi].ravel())
        got = np.array([res.mass_kg[j], res.damping_nspm[j], res.stiffness_npm[j]])
        np.testing.assert_allclose(got, ref.theta, rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(res.std_error[j], ref.std_error, rtol=1e-9)
        assert res.condition_number[j] == pytest.approx(ref.cond_scaled, rel=1e-9)
        assert res.n_rows[j] == ref.n_rows


def _aligned_with_origins(seed: int, n: int = 12, J: int = 500, *, from_onset: bool = False):
    from coopcarry.identification import AlignedTrials

    rng = np.random.default_rng(seed)
    t = np.arange(J) * T
    acc, vel, pos = rng.normal(size=(3, n, J)) * np.array([1.0, 0.1, 0.01])[:, None, None]
    if from_onset:  # as align_trials makes them: every position 0 at the onset itself
        pos[:, 0] = 0.0
    origins = rng.uniform(-0.004, 0.004, n)
    c = 5.0 + 30.0 * np.exp(-t / 0.1)
    k = 40.0 + 400.0 * np.exp(-t / 0.1)
    force = 1.6 * acc + c * vel + k * (pos - origins[:, None])
    force += rng.normal(scale=0.02, size=force.shape)
    return AlignedTrials(t, pos, vel, acc, force, np.zeros(n), T), origins


@pytest.mark.parametrize("from_onset", [False, True])
def test_the_origin_fit_recovers_known_origins_and_matches_scipy(from_onset: bool) -> None:
    """The fitted stiffness origins: the truth of a synthetic set, and scipy's optimum; also
    when the positions are all 0 at the onset (as aligned trials are), where o = 0 is singular."""
    import scipy.optimize

    from coopcarry.identification.origin import _per_time, ensemble_with_origins

    al, truth = _aligned_with_origins(2, from_onset=from_onset)
    fit = ensemble_with_origins(al, fit_window_s=(0.0, 0.5))
    # One stiffness per time, shared by the trials, pins each trial's offset.
    np.testing.assert_allclose(fit.origins_m, truth, atol=2e-5)
    # A second optimiser on the same variable-projection problem (scipy's MINPACK LM with the
    # Kaufman Jacobian, the previous implementation) reaches the same optimum.
    sel = (al.time_since_onset_s <= 0.5) & (np.abs(al.position_m).max(axis=0) > 1e-12)
    A, V, X, F = (a[:, sel] for a in (al.acceleration_mps2, al.velocity_mps, al.position_m,
                                      al.force_n))  # fmt: skip
    ok = al.valid[:, sel]
    n = A.shape[0]

    def rows(o):
        return np.stack([A, V, X - o[:, None]], axis=-1)

    def fun(o):
        return _per_time(rows(o), F, ok)[1].ravel()

    def jac(o):
        phi = rows(o)
        theta, _, Ginv = _per_time(phi, F, ok)
        Q = np.einsum("ijk,jkl,mjl->jim", phi, Ginv, phi)
        Jm = theta[:, 2][:, None, None] * (np.eye(n)[None] - Q)
        return Jm.transpose(1, 0, 2).reshape(-1, n)

    ref = scipy.optimize.least_squares(fun, np.zeros(n), jac=jac, x_scale=0.01, method="lm",
                                       xtol=1e-14, ftol=1e-14, gtol=1e-14)  # fmt: skip
    np.testing.assert_allclose(fit.origins_m, ref.x, atol=1e-9)
    assert fit.residual_rms_n == pytest.approx(np.sqrt(np.mean(ref.fun**2)), rel=1e-8)


def test_the_batched_onset_costs_are_the_least_squares_of_each_candidate() -> None:
    """Onset detection solves every candidate at once through normal equations; each cost must
    be the residual of that candidate's own least-squares fit (numpy's lstsq, the reference)."""
    from coopcarry.identification.segmentation import _onset_cost, _onset_costs

    rng = np.random.default_rng(7)
    n = 1500
    t = np.arange(n) * T
    x = np.cumsum(rng.normal(size=n)) * 1e-4
    v = np.gradient(x, T)
    a = np.gradient(v, T)
    e = np.where(t >= 0.8, np.exp(-(t - 0.8) / 0.1), 0.0)
    f = 1.6 * a + (5 + 40 * e) * v + (10 + 300 * e) * (x - 0.01) + rng.normal(size=n) * 0.05
    cols = np.stack([a, v, x])
    cands = t[50:1450:7]
    for tau in (0.03, 0.12):
        ref = np.array([_onset_cost(t - s, cols, f, tau)[0] for s in cands])
        got = _onset_costs(t, cols, f, cands, tau)
        np.testing.assert_allclose(got, ref, rtol=1e-7)
        assert cands[np.argmin(got)] == cands[np.argmin(ref)]
    # and the true onset is the best candidate
    costs = _onset_costs(t, cols, f, cands, 0.1)
    assert abs(cands[np.argmin(costs)] - 0.8) <= 7 * T
    # A force a thousand times smaller: costs a million times smaller (below 1 N^2), the same
    # least squares.
    small = _onset_costs(t, cols, 1e-3 * f, cands, 0.1)
    assert small.max() < 1.0
    np.testing.assert_allclose(small, 1e-6 * costs, rtol=1e-7)
    # The reference's parameters are the unscaled least squares of the model's columns.
    u = t - 0.8
    ee = np.where(u >= 0.0, np.exp(-np.maximum(u, 0.0) / 0.1), 0.0)
    P = np.column_stack([a, v, ee * v, x, ee * x, np.ones(n), ee])
    want = np.linalg.lstsq(P, f, rcond=None)[0]
    np.testing.assert_allclose(_onset_cost(u, cols, f, 0.1)[1], want, rtol=1e-6)


def test_the_exact_profile_of_many_onsets_is_each_onset_s_own_exact_cost() -> None:
    """The exact model's profile filters every candidate's product columns in one call; each
    cost must be that candidate's :func:`_exact_cost`, to the bit (the filter acts on each
    column alone), so the onset and its interval do not depend on how many are searched."""
    from coopcarry.identification.regressor import central_derivatives, lowpass
    from coopcarry.identification.segmentation import _exact_cost, _exact_costs

    rng = np.random.default_rng(8)
    n = 1200
    t = np.arange(n) * T
    x = np.cumsum(rng.normal(size=n)) * 1e-4
    xf, vf, af = central_derivatives(x, sample_time_s=T, cutoff_hz=30.0)
    _, vr, _ = central_derivatives(x, sample_time_s=T)
    ok = np.isfinite(af)
    tw, cols, raw = t[ok], np.stack([af[ok], vf[ok], xf[ok]]), np.stack([vr[ok], x[ok]])
    e = np.where(tw >= 0.6, np.exp(-(tw - 0.6) / 0.1), 0.0)
    a_, v_, x_ = cols
    fw = lowpass(2.0 * a_ + (5 + 40 * e) * v_ + (10 + 300 * e) * x_,
                 sample_time_s=T, cutoff_hz=30.0) + rng.normal(size=tw.size) * 0.05  # fmt: skip
    cands = tw[500:700:9]
    got = _exact_costs(tw, cols, raw, fw, cands, 0.1, T, 30.0)
    want = np.array([_exact_cost(tw, cols, raw, fw, float(s), 0.1, T, 30.0)[0] for s in cands])
    assert np.isfinite(got).all() and np.ptp(got) > 0.0  # a profile, not one repeated cost
    np.testing.assert_array_equal(got, want)


# --- the proposed model's intervals against the textbook formulas ----------------------------


def _reference_covariances(p: np.ndarray, trial, t, acc, vel, pos, f, lag: int):  # type: ignore[no-untyped-def]
    """s^2 (J^T J)^-1 and the Newey-West covariance with Bartlett weights 1 - l/(L+1), scores
    J_t r_t correlated within a trial only, scaled by n/(n-6); J by central differences."""

    def model(q: np.ndarray) -> np.ndarray:
        m, c0, ci, k0, ki, tau = q
        e = np.exp(-t / tau)
        return m * acc + (ci + (c0 - ci) * e) * vel + (ki + (k0 - ki) * e) * pos

    r = f - model(p)
    J = np.empty((f.size, 6))
    for j in range(6):
        h = 1e-6 * max(abs(p[j]), 1e-3)
        dp = np.zeros(6)
        dp[j] = h
        J[:, j] = -(model(p + dp) - model(p - dp)) / (2 * h)  # d residual / d p
    n, dof = f.size, f.size - 6
    JtJ_inv = np.linalg.inv(J.T @ J)
    cov = (r @ r) / dof * JtJ_inv
    s = J * r[:, None]
    meat = s.T @ s
    for ell in range(1, lag + 1):
        w = 1.0 - ell / (lag + 1)
        for i in range(1, f.size):
            if i - ell >= 0 and trial[i] == trial[i - ell]:
                meat += w * (np.outer(s[i], s[i - ell]) + np.outer(s[i - ell], s[i]))
    return cov, JtJ_inv @ meat @ JtJ_inv * n / dof, r


def test_the_proposed_model_s_intervals_are_the_textbook_ones(synthetic) -> None:
    import scipy.stats

    from coopcarry.identification.parametric import _model_parts, fit_proposed_model_aligned

    trials, onsets = synthetic
    al = align_trials(trials[:6], onsets_s=onsets[:6], cutoff_hz=30.0, horizon_s=0.3)
    fit = fit_proposed_model_aligned(al, fit_window_s=(0.0, 0.3), hac_lag_samples=7)
    # The fitted samples by hand: valid, inside the window, each with its trial's index.
    grid = np.broadcast_to(al.time_since_onset_s, al.force_n.shape)
    sel = al.valid & (grid >= 0.0) & (grid <= 0.3)
    parts = (np.nonzero(sel)[0], grid[sel], al.acceleration_mps2[sel], al.velocity_mps[sel],
             al.position_m[sel], al.force_n[sel])  # fmt: skip
    for mine, theirs in zip(parts, _model_parts(al, (0.0, 0.3)), strict=True):
        np.testing.assert_array_equal(mine, theirs)
    cov, cov_hac, r = _reference_covariances(fit.values, *parts, lag=7)
    np.testing.assert_allclose(fit.covariance, cov, rtol=1e-4, atol=1e-12 * np.abs(cov).max())
    np.testing.assert_allclose(fit.covariance_hac, cov_hac, rtol=1e-4,
                               atol=1e-12 * np.abs(cov_hac).max())  # fmt: skip
    tq = scipy.stats.t.ppf(0.975, parts[-1].size - 6)
    np.testing.assert_allclose(fit.ci95_halfwidth, tq * np.sqrt(np.diag(cov)), rtol=1e-4)
    np.testing.assert_allclose(fit.ci95_halfwidth_hac, tq * np.sqrt(np.diag(cov_hac)), rtol=1e-4)
    assert fit.residual_rms_n == pytest.approx(np.sqrt(np.mean(r**2)), rel=1e-9)
    assert fit.n_samples == parts[-1].size
    lo, hi = fit.ci95("tau_s")
    assert (hi - lo) / 2 == pytest.approx(fit.ci95_halfwidth_hac[5], rel=1e-12)
    lo, hi = fit.ci95("mass_kg", hac=False)
    assert (lo + hi) / 2 == pytest.approx(fit.mass_kg) and (hi - lo) / 2 == pytest.approx(
        fit.ci95_halfwidth[0]
    )
    # The fit is the least-squares minimum: scipy from the truth finds the same point.
    import scipy.optimize

    t, acc, vel, pos, f = parts[1:]

    def res(q: np.ndarray) -> np.ndarray:
        m, c0, ci, k0, ki, tau = q
        e = np.exp(-t / tau)
        return f - m * acc - (ci + (c0 - ci) * e) * vel - (ki + (k0 - ki) * e) * pos

    ref = scipy.optimize.least_squares(res, TRUTH, method="lm", xtol=1e-14, ftol=1e-14)
    np.testing.assert_allclose(fit.values, ref.x, rtol=1e-4)


def test_the_proposed_model_s_small_rules() -> None:
    from coopcarry.identification.parametric import (
        ProposedModelFit,
        fit_proposed_model_aligned,
        hac_lag_samples,
        proposed_law,
    )

    assert hac_lag_samples(None, 1e-3) == 100
    assert hac_lag_samples(30.0, 1e-3) == 100 and hac_lag_samples(6.0, 1e-3) == 500
    assert hac_lag_samples(7.0, 1e-3) == 429  # ceil(428.57)
    trials, onsets = make_set(seed=4)
    al = align_trials(trials[:4], onsets_s=onsets[:4], cutoff_hz=30.0, horizon_s=0.3)
    with pytest.raises(IdentificationError, match="hac_lag_samples must be >= 0, got -1"):
        fit_proposed_model_aligned(al, hac_lag_samples=-1)
    fit_proposed_model_aligned(al, fit_window_s=(0.0, 0.3), hac_lag_samples=0)  # 0 is white
    with pytest.raises(
        IdentificationError, match="need at least 12 samples in the fit window, got 8"
    ):
        fit_proposed_model_aligned(al, fit_window_s=(0.0, 0.001))  # 2 samples x 4 trials
    fit = fit_proposed_model_aligned(al, fit_window_s=(0.0, 0.3), hac_lag_samples=10)
    with pytest.raises(IdentificationError) as e:
        fit.ci95("mass")
    assert str(e.value) == f"unknown parameter 'mass'; valid: {', '.join(PARAMETER_NAMES)}"
    sched = fit.schedule()
    assert sched.time_s.size == 1001 and sched.time_s[-1] == pytest.approx(1.0)
    np.testing.assert_allclose(sched.stiffness_npm, fit.stiffness_npm(sched.time_s))
    np.testing.assert_allclose(sched.damping_nspm, fit.damping_nspm(sched.time_s))
    assert sched.mass_kg == fit.mass_kg
    assert fit.schedule(duration_s=0.5, sample_time_s=0.01).time_s.size == 51
    for bad in ({"duration_s": 0.0}, {"sample_time_s": 0.0}):
        with pytest.raises(IdentificationError, match="duration_s and sample_time_s must be > 0"):
            fit.schedule(**bad)
    k = fit.stiffness_npm(np.array([0.0, fit.tau_s]))
    assert k[0] == pytest.approx(fit.stiffness0_npm)
    assert k[1] == pytest.approx(
        fit.stiffness_inf_npm + (fit.stiffness0_npm - fit.stiffness_inf_npm) / np.e
    )
    neg = ProposedModelFit(**{**fit.__dict__, "damping0_nspm": -2.0, "stiffness_inf_npm": -1.0})
    law = proposed_law(neg)
    assert (law.c0_nspm, law.k_inf_npm) == (0.0, 0.0)  # clipped at 0
    assert (law.c_inf_nspm, law.k0_npm) == (fit.damping_inf_nspm, fit.stiffness0_npm)
    assert law.shape == "exponential" and law.tau_s == fit.tau_s
    small = {"damping0_nspm": 0.5, "damping_inf_nspm": 0.25, "stiffness0_npm": 0.75,
             "stiffness_inf_npm": 0.125}  # fmt: skip
    law = ProposedModelFit(**{**fit.__dict__, **small}).law()
    # small positive values kept, each in its place
    assert (law.c0_nspm, law.c_inf_nspm, law.k0_npm, law.k_inf_npm) == (0.5, 0.25, 0.75, 0.125)
    assert fit.law() == proposed_law(fit)


def test_the_kinematic_onset_is_the_last_sample_of_the_last_rest_run() -> None:
    """A hand-made record: at rest, a twitch (3 mm/s: above the 0.2 mm/s rest floor, below the
    20 mm/s threshold), rest again, then a 50 mm/s ramp. The onset is the last sample of the
    last run of ``rest_samples`` quiet samples before the ramp."""
    n = 400
    t = np.arange(n) * T
    x = np.full(n, 0.25)  # far from zero: the position is taken from its first sample
    x[100:103] += [3e-6, 6e-6, 3e-6]  # a twitch, back at once
    x[250:] += 0.05 * (t[250:] - t[250])  # a 50 mm/s ramp from sample 250
    tr = Trial(t, x, np.zeros(n))
    on = detect_onset(tr, cutoff_hz=None)
    assert on == t[249]  # the last sample at rest
    # A rest run longer than any quiet stretch (about 146 samples after the twitch, 98 before):
    # none is found, and the onset is the first sample.
    assert detect_onset(tr, cutoff_hz=None, rest_samples=150) == t[0]
    assert detect_onset(tr, cutoff_hz=None, rest_samples=140) == t[249]
    # A threshold the ramp does not pass: refused, with the record's top speed.
    with pytest.raises(
        IdentificationError, match=r"never exceeds threshold_mps=0\.1 \(max 0\.05 m/s\)"
    ):
        detect_onset(tr, cutoff_hz=None, threshold_mps=0.1)
    with pytest.raises(IdentificationError, match="rest_samples must be >= 1, got 0"):
        detect_onset(tr, rest_samples=0)
    assert detect_onset(tr, cutoff_hz=None, rest_samples=1) == t[249]
    # No rest run at all before the detection: the first sample.
    ramp = Trial(t, 0.05 * t, np.zeros(n))
    assert detect_onset(ramp, cutoff_hz=None) == t[0]


def _onset_by_the_definition(t, x, *, threshold=0.02, floor=2e-4, rest=10, cutoff=30.0,
                             order=4):  # type: ignore[no-untyped-def]  # fmt: skip
    """detect_onset's documented rule written out: scipy's Butterworth for the detection,
    central differences by a loop, the last quiet window of ``rest`` samples before it."""
    import scipy.signal

    T_ = t[1] - t[0]
    x = x - x[0]
    xf = x
    if cutoff is not None:
        xf = scipy.signal.sosfiltfilt(
            scipy.signal.butter(order, cutoff, fs=1 / T_, output="sos"), x
        )

    def speed(y):  # type: ignore[no-untyped-def]
        return np.array([np.nan] + [abs(y[i + 1] - y[i - 1]) / (2 * T_)
                                    for i in range(1, y.size - 1)] + [np.nan])  # fmt: skip

    fast = [i for i, s in enumerate(speed(xf)) if s > threshold]
    i1 = fast[0]
    raw = speed(x)
    before = raw[1:i1]
    sigma = 1.4826 * np.median(np.abs(before - np.median(before))) if before.size else 0.0
    level = max(floor, 5 * sigma)
    for end in range(i1 - 1, rest - 1, -1):
        if all(raw[end - rest + 1 : end + 1] <= level):
            return t[end]
    return t[0]


def test_the_onset_is_the_documented_rule_on_noisy_records() -> None:
    """Random records (position noise, a rest of 4 to 300 samples, a minimum-jerk start or a
    ramp, some with a twitch) and random settings, against the rule written out."""
    rng = np.random.default_rng(31)
    seen = set()
    for case in range(80):
        n = 700
        t = np.arange(n) * T + rng.uniform(0, 3)
        start = int(rng.integers(4, 300))
        x = np.full(n, rng.uniform(-0.3, 0.3))
        u = t - t[start]
        if case % 2:
            x += min_jerk(u, rng.uniform(0.05, 0.2), rng.uniform(0.3, 0.8))[0]
        else:
            x += rng.uniform(0.03, 0.5) * np.maximum(u, 0.0)
        x += rng.normal(0.0, 10 ** rng.uniform(-8, -5.5), n)
        if case % 5 == 0 and start > 40:
            x[start // 2 : start // 2 + 3] += 3e-6
        tr = Trial(t, x, np.zeros(n))
        if case < 30:  # the defaults
            got, want = detect_onset(tr), _onset_by_the_definition(t, x)
        else:
            kw = dict(threshold=rng.uniform(0.005, 0.03), floor=10 ** rng.uniform(-5, -3),
                      rest=int(rng.integers(1, 25)), cutoff=[None, 20.0, 45.0][case % 3],
                      order=[2, 4, 6][case % 3])  # fmt: skip
            got = detect_onset(tr, threshold_mps=kw["threshold"], floor_mps=kw["floor"],
                               rest_samples=kw["rest"], cutoff_hz=kw["cutoff"],
                               filter_order=kw["order"])  # fmt: skip
            want = _onset_by_the_definition(t, x, **kw)
        assert got == want, case
        seen.add(round((got - t[start]) / T))
    assert len(seen) > 10  # onsets early, on time and late: the cases differ


def test_the_onset_rule_at_its_exact_boundaries() -> None:
    """Records on a binary grid (sample time 2^-10 s, positions in 2^-20 m), where speeds are
    exact and can equal a threshold or the floor."""
    Tb, q = 2.0**-10, 2.0**-20
    n = 400
    t = np.arange(n) * Tb

    def onset(steps, **kw):  # type: ignore[no-untyped-def]
        tr = Trial(t, np.asarray(steps, dtype=float) * q, np.zeros(n))
        return round(detect_onset(tr, **kw) / Tb)

    # At rest to sample 199, then 39 mm/s: the central-difference speed is 19.5 mm/s at 199,
    # under the default 20 mm/s threshold; the last sample at rest is 198.
    ramp = np.concatenate([np.zeros(200), 40.0 * np.arange(1, 201)])
    # A bump at sample 190 whose speed (at 189 and 191) equals the threshold: not above it.
    bumped = ramp.copy()
    bumped[190] = 8.0
    level = 8.0 * q / (2 * Tb)
    assert onset(bumped, cutoff_hz=None, threshold_mps=level, rest_samples=5) == 198
    assert onset(bumped, cutoff_hz=None, threshold_mps=level * 0.999, rest_samples=5) == 188
    # A drift whose speed equals the floor is at rest (at or below the floor).
    drift = ramp + np.arange(n)  # 2^-10 m/s everywhere (20.5 mm/s at 199: detected there)
    floor = q / Tb
    assert onset(drift, cutoff_hz=None, floor_mps=floor) == 198
    assert onset(drift, cutoff_hz=None, floor_mps=floor * 0.999) == 0
    # The only quiet window is samples 1-10 (sample 0 has no speed): it counts.
    early = np.concatenate([np.zeros(12), 100.0 * np.arange(1, n - 11)])
    assert onset(early, cutoff_hz=None) == 10
    assert onset(early, cutoff_hz=None, rest_samples=11) == 0
    # With the default 10-sample rest: a twitch at 187 leaves 189-198 quiet, ten samples, so
    # the onset stays 198; a twitch at 188 leaves nine, and the rest ends at 186.
    for k, want in ((187, 198), (188, 186)):
        tw = ramp.copy()
        tw[k] = 3.0  # speeds at k - 1 and k + 1 above the floor
        assert onset(tw, cutoff_hz=None) == want, k


def test_the_proposed_model_s_default_hac_window_and_short_trials() -> None:
    """The default Bartlett window is 100 samples; trials shorter than it contribute every
    within-trial lag they have (and no pair across trials); 12 samples are enough to fit."""
    from coopcarry.identification.parametric import _model_parts, fit_proposed_model_aligned

    trials, onsets = make_set(seed=6)
    al = align_trials(trials[:4], onsets_s=onsets[:4], cutoff_hz=30.0, horizon_s=0.3)
    for window in ((0.0, 0.15), (0.0, 0.06)):  # 151 and 61 samples a trial
        fit = fit_proposed_model_aligned(al, fit_window_s=window)
        parts = _model_parts(al, window)
        _, cov_hac, _ = _reference_covariances(fit.values, *parts, lag=100)
        np.testing.assert_allclose(fit.covariance_hac, cov_hac, rtol=1e-4,
                                   atol=1e-12 * np.abs(cov_hac).max())  # fmt: skip
    fit = fit_proposed_model_aligned(al, fit_window_s=(0.0, 0.002))  # 3 samples x 4 trials
    assert fit.n_samples == 12


def _aligned_written_out(trials, onsets, *, cutoff, order, filter_force, horizon):  # type: ignore[no-untyped-def]
    """align_trials by hand: scipy's Butterworth, differences by a loop, linear interpolation
    between the two samples around each grid time, NaN outside the record."""
    import scipy.signal

    J = int(np.floor(horizon / T + 1e-9)) + 1
    out = np.full((4, len(trials), J), np.nan)
    for i, (tr, t0) in enumerate(zip(trials, onsets, strict=True)):
        t, x, f = tr.time_s, tr.position_m - tr.position_m[0], tr.force_n
        if cutoff is not None:
            sos = scipy.signal.butter(order, cutoff, fs=1 / T, output="sos")
            x = scipy.signal.sosfiltfilt(sos, x)
            f = scipy.signal.sosfiltfilt(sos, f) if filter_force else f
        v, a = np.full(t.size, np.nan), np.full(t.size, np.nan)
        for k in range(1, t.size - 1):
            v[k] = (x[k + 1] - x[k - 1]) / (2 * T)
            a[k] = (x[k + 1] - 2 * x[k] + x[k - 1]) / T**2

        def at(sig, tq, t=t):  # type: ignore[no-untyped-def]
            k = int(np.floor((tq - t[0]) / T + 1e-9))
            if tq < t[0] or tq > t[-1] or k >= t.size:
                return np.nan
            if k == t.size - 1:
                return sig[k]
            w = (tq - t[k]) / T
            return (1 - w) * sig[k] + w * sig[k + 1]

        x0 = at(x, t0)
        for j in range(J):
            tq = t0 + j * T
            out[:, i, j] = [at(x, tq) - x0, at(v, tq), at(a, tq), at(f, tq)]
    return out


def test_the_alignment_is_filter_difference_and_interpolation_written_out() -> None:
    rng = np.random.default_rng(17)
    trials, onsets = [], []
    for n in (500, 650, 420):
        t = rng.uniform(0, 2) + np.arange(n) * T
        x = 0.1 + 0.02 * np.sin(2 * np.pi * rng.uniform(1, 5) * t) + 1e-5 * rng.standard_normal(n)
        trials.append(Trial(t, x, rng.normal(0, 1, n)))
        onsets.append(t[int(rng.integers(20, 100))] + rng.uniform(0, T))  # between samples
    onsets = np.array(onsets)
    for cutoff, order, ff, horizon in (
        (30.0, 4, True, 0.5),
        (20.0, 2, False, 0.62),
        (None, 4, True, 0.3),
    ):
        al = align_trials(trials, onsets_s=onsets, cutoff_hz=cutoff, filter_order=order,
                          filter_force=ff, horizon_s=horizon)  # fmt: skip
        want = _aligned_written_out(trials, onsets, cutoff=cutoff, order=order, filter_force=ff,
                                    horizon=horizon)  # fmt: skip
        got = np.stack([al.position_m, al.velocity_mps, al.acceleration_mps2, al.force_n])
        np.testing.assert_array_equal(np.isnan(got), np.isnan(want))
        np.testing.assert_allclose(got, want, rtol=1e-7, atol=1e-6)
        np.testing.assert_allclose(al.time_since_onset_s, np.arange(got.shape[2]) * T)
        np.testing.assert_array_equal(al.onsets_s, onsets)
        assert al.sample_time_s == pytest.approx(T)
    # The defaults: 30 Hz, order 4, the force filtered, the grid to the longest trial's end.
    al = align_trials(trials, onsets_s=onsets)
    horizon = max(tr.time_s[-1] - on for tr, on in zip(trials, onsets, strict=True))
    want = _aligned_written_out(trials, onsets, cutoff=30.0, order=4, filter_force=True,
                                horizon=horizon)  # fmt: skip
    got = np.stack([al.position_m, al.velocity_mps, al.acceleration_mps2, al.force_n])
    np.testing.assert_array_equal(np.isnan(got), np.isnan(want))
    np.testing.assert_allclose(got, want, rtol=1e-7, atol=1e-6)
    # ensemble_least_squares is that alignment's per-time fit, with the same defaults.
    from coopcarry.identification.ensemble import ensemble_from_aligned

    four = [*trials, trials[0]]
    ons4 = np.append(onsets, onsets[0] + 0.01)
    al4 = align_trials(four, onsets_s=ons4, cutoff_hz=30.0, filter_order=4, filter_force=True,
                       horizon_s=None)  # fmt: skip
    ref = ensemble_from_aligned(al4, window=0)
    got_e = ensemble_least_squares(four, onsets_s=ons4)
    np.testing.assert_array_equal(got_e.stiffness_npm, ref.stiffness_npm)
    got_e = ensemble_least_squares(four, onsets_s=ons4, cutoff_hz=20.0, filter_order=2,
                                   filter_force=False, horizon_s=0.2, window=2)  # fmt: skip
    al4 = align_trials(four, onsets_s=ons4, cutoff_hz=20.0, filter_order=2, filter_force=False,
                       horizon_s=0.2)  # fmt: skip
    ref = ensemble_from_aligned(al4, window=2)
    np.testing.assert_array_equal(got_e.damping_nspm, ref.damping_nspm)
    assert got_e.time_since_onset_s.size == 201


def test_the_stacked_solver_leaves_unsolvable_times_nan() -> None:
    """Times with 3 valid rows (4 are needed for 3 parameters and a variance), a zero column
    or collinear columns are NaN with an infinite condition number; times with 4 rows are
    solved, and every solved time is lstsq of its rows."""
    from coopcarry.identification import AlignedTrials, ensemble_from_aligned

    rng = np.random.default_rng(8)
    n, J = 6, 12
    acc, vel, pos = rng.normal(size=(3, n, J))
    force = 1.5 * acc + 20.0 * vel + 300.0 * pos + rng.normal(scale=0.3, size=(n, J))
    vel[3:, 2] = np.nan  # 3 rows at j = 2
    vel[4:, 3] = np.nan  # 4 rows at j = 3
    pos[:, 5] = 0.0  # a zero column at j = 5
    acc[:, 7] = 2.0 * vel[:, 7]  # collinear at j = 7
    al = AlignedTrials(np.arange(J) * 1e-3, pos, vel, acc, force, np.zeros(n), 1e-3)
    res = ensemble_from_aligned(al)
    est = np.stack([res.mass_kg, res.damping_nspm, res.stiffness_npm], axis=1)
    for j in range(J):
        rows = np.isfinite(vel[:, j])
        X = np.stack([acc[rows, j], vel[rows, j], pos[rows, j]], axis=1)
        y = force[rows, j]
        assert res.n_rows[j] == rows.sum()
        if j in (2, 5, 7):
            assert np.isnan(est[j]).all() and np.isnan(res.std_error[j]).all()
            assert res.condition_number[j] == np.inf
            continue
        theta, *_ = np.linalg.lstsq(X, y, rcond=None)
        np.testing.assert_allclose(est[j], theta, rtol=1e-9, atol=1e-9)
        r = y - X @ theta
        cov = (r @ r) / (rows.sum() - 3) * np.linalg.inv(X.T @ X)
        np.testing.assert_allclose(res.std_error[j], np.sqrt(np.diag(cov)), rtol=1e-8)
        Xs = X / np.linalg.norm(X, axis=0)
        assert res.condition_number[j] == pytest.approx(np.linalg.cond(Xs), rel=1e-9)
    assert res.n_rows.dtype == np.int64
    with pytest.raises(IdentificationError) as e:
        ensemble_from_aligned(al, window=-1)
    assert str(e.value) == "window must be >= 0 samples, got -1"


def _per_time_lstsq(a, v, x, f):  # type: ignore[no-untyped-def]
    """(m, c, k) and residual of one time's rows by numpy's lstsq."""
    phi = np.column_stack([a, v, x])
    theta, *_ = np.linalg.lstsq(phi, f, rcond=None)
    return theta, f - phi @ theta


def test_the_origins_are_the_optimum_over_the_window_given_and_the_ensemble_is_fitted_at_them() -> (
    None
):
    """Written out: the origins minimise the per-time least-squares residual summed over the
    times of the window, both ends included (scipy's LM on numpy's lstsq, numerical Jacobian);
    the ensemble is then each time's least squares with every position less its origin, pooled
    over the window of samples given (none by default)."""
    import scipy.optimize

    from coopcarry.identification.origin import ensemble_with_origins

    al, _ = _aligned_with_origins(3, n=6, J=300, from_onset=True)
    al.force_n[1, 150:] = np.nan  # a trial that ends early
    al.velocity_mps[4, 60:75] = np.nan  # ... and a gap in another: those rows are left out
    g = al.time_since_onset_s
    lo, hi = 0.05, 0.2
    assert g[50] == lo and g[200] == hi  # the window's ends are grid times
    sel = np.flatnonzero((g >= lo) & (g <= hi))

    def residual(o):  # type: ignore[no-untyped-def]
        out = []
        for j in sel:
            ok = al.valid[:, j]
            out.append(
                _per_time_lstsq(
                    al.acceleration_mps2[ok, j],
                    al.velocity_mps[ok, j],
                    al.position_m[ok, j] - o[ok],
                    al.force_n[ok, j],
                )[1]
            )
        return np.concatenate(out)

    ref = scipy.optimize.least_squares(residual, np.zeros(6), method="lm", x_scale=0.01,
                                       xtol=1e-15, ftol=1e-15, gtol=1e-15)  # fmt: skip
    fit = ensemble_with_origins(al, fit_window_s=(lo, hi))
    np.testing.assert_allclose(fit.origins_m, ref.x, rtol=0, atol=2e-9)
    assert fit.residual_rms_n == pytest.approx(np.sqrt(np.mean(ref.fun**2)), rel=1e-7)
    # one sample fewer at either end is a different optimum, told apart at this tolerance
    for cut in (sel[1:], sel[:-1]):
        other = ensemble_with_origins(al, fit_window_s=(g[cut[0]], g[cut[-1]]))
        assert np.max(np.abs(other.origins_m - ref.x)) > 20 * 2e-9
    x = al.position_m - fit.origins_m[:, None]
    for window in (0, 2):
        got = fit if window == 0 else ensemble_with_origins(al, fit_window_s=(lo, hi), window=2)
        for j in (0, 1, 65, 120, 170, 299):
            rows = slice(max(j - window, 0), j + window + 1)
            ok = al.valid[:, rows].ravel()
            theta, _ = _per_time_lstsq(al.acceleration_mps2[:, rows].ravel()[ok],
                                       al.velocity_mps[:, rows].ravel()[ok], x[:, rows].ravel()[ok],
                                       al.force_n[:, rows].ravel()[ok])  # fmt: skip
            e = got.ensemble
            np.testing.assert_allclose([e.mass_kg[j], e.damping_nspm[j], e.stiffness_npm[j]],
                                       theta, rtol=1e-9, atol=1e-9)  # fmt: skip


def test_the_origin_fit_needs_four_trials_and_ten_samples_word_for_word() -> None:
    from dataclasses import replace

    from coopcarry.identification.errors import IdentificationError
    from coopcarry.identification.origin import ensemble_with_origins

    al, _ = _aligned_with_origins(4, n=4, J=60, from_onset=True)
    g = al.time_since_onset_s
    assert np.isfinite(ensemble_with_origins(al, fit_window_s=(g[1], g[10])).origins_m).all()
    for window, n, count in (((g[1], g[9]), 4, 9), ((g[0], g[9]), 4, 9), ((g[1], g[30]), 3, 30)):
        a = al if n == 4 else replace(al, **{f: getattr(al, f)[:3] for f in (
            "position_m", "velocity_mps", "acceleration_mps2", "force_n", "onsets_s")})  # fmt: skip
        with pytest.raises(IdentificationError) as e:
            ensemble_with_origins(a, fit_window_s=window)
        assert str(e.value) == (
            f"need >= 4 trials and >= 10 samples in the origin fit window, got {n} and {count}"
        )


def test_the_one_call_fits_pass_their_settings_to_the_alignment_and_the_fit(synthetic) -> None:
    """``fit_proposed_model``, ``ensemble_least_squares`` and ``pipeline.fit_proposed`` are
    an alignment and a fit: each must equal the two steps called with the settings given (and
    each setting here changes the answer, so a dropped one shows)."""
    from dataclasses import replace

    from coopcarry.identification.origin import ensemble_with_origins
    from coopcarry.identification.parametric import fit_proposed_model_aligned, hac_lag_samples
    from coopcarry.identification.pipeline import EnsembleEstimates, fit_proposed

    trials, onsets = synthetic
    trials, onsets = trials[:6], onsets[:6]
    kw = {"cutoff_hz": 12.0, "filter_order": 2, "filter_force": False, "threshold_mps": 0.2}
    got = fit_proposed_model(trials, fit_window_s=(0.0, 0.3), **kw)  # type: ignore[arg-type]
    al = align_trials(trials, **kw)  # type: ignore[arg-type]
    want = fit_proposed_model_aligned(al, fit_window_s=(0.0, 0.3),
                                      hac_lag_samples=hac_lag_samples(12.0, T))  # fmt: skip
    np.testing.assert_array_equal(got.values, want.values)
    np.testing.assert_array_equal(got.covariance_hac, want.covariance_hac)
    for name in kw:
        other = fit_proposed_model(trials, fit_window_s=(0.0, 0.3),
                                   **{k: v for k, v in kw.items() if k != name})  # type: ignore[arg-type]  # fmt: skip
        assert not np.array_equal(other.covariance_hac, got.covariance_hac), name
    ens = ensemble_least_squares(trials, threshold_mps=0.2)
    np.testing.assert_array_equal(ens.onsets_s, align_trials(trials, threshold_mps=0.2).onsets_s)
    assert not np.array_equal(ens.onsets_s, ensemble_least_squares(trials).onsets_s)
    # the pipeline's fit: positions less each trial's origin, the HAC window of its cutoff,
    # 40 ms to 1 s by default
    al = align_trials(trials, onsets_s=onsets, cutoff_hz=9.0, horizon_s=0.6)
    ofit = ensemble_with_origins(al, fit_window_s=(0.0, 0.5))
    assert np.abs(ofit.origins_m).max() > 1e-4
    est = EnsembleEstimates(ofit, onsets, np.arange(6), al, 9.0)
    shifted = replace(al, position_m=al.position_m - ofit.origins_m[:, None])
    for window in ((0.04, 1.0), (0.0, 0.4)):
        got = fit_proposed(est) if window == (0.04, 1.0) else fit_proposed(est, fit_window_s=window)
        want = fit_proposed_model_aligned(shifted, fit_window_s=window,
                                          hac_lag_samples=hac_lag_samples(9.0, T))  # fmt: skip
        np.testing.assert_array_equal(got.values, want.values)
        np.testing.assert_array_equal(got.covariance_hac, want.covariance_hac)


def test_a_variance_rounded_below_zero_gives_no_interval_and_no_warning() -> None:
    from coopcarry.identification.parametric import _root_variances

    cov = np.array([[4.0, 1.0, 0.0], [1.0, -1e-20, 0.0], [0.0, 0.0, 0.0]])
    got = _root_variances(cov)
    assert got[0] == 2.0 and np.isnan(got[1]) and got[2] == 0.0


@pytest.mark.parametrize(("seed", "from_onset"), [(2, False), (3, True)])
def test_the_origin_fit_converges_in_a_few_steps_as_gauss_newton_does(
    seed: int, from_onset: bool
) -> None:
    """With the Kaufman normal equations (J^T J = sum k_j^2 M_j: the exact Gauss-Newton matrix
    of the variable projection) the fit converges like Gauss-Newton, quadratically near the
    optimum: four steps from o = 0 reach scipy's optimum to 1e-10 m (measured here: 4e-5 to
    7e-5, 4e-8 to 1e-7, 5e-11 m after one, two, three). A wrong matrix or a damping that grows
    converges linearly at best, and is still far off after four."""
    import scipy.optimize

    from coopcarry.identification.origin import _fit_origins

    al, _ = _aligned_with_origins(seed, n=8, J=150, from_onset=from_onset)
    g = al.time_since_onset_s
    sel = (g <= 0.5) & (np.abs(al.position_m).max(axis=0) > 1e-12)
    A, V, X, F = (a[:, sel] for a in (al.acceleration_mps2, al.velocity_mps, al.position_m,
                                      al.force_n))  # fmt: skip
    ok = al.valid[:, sel]
    n = A.shape[0]

    def rows(o):  # type: ignore[no-untyped-def]
        return np.stack([A, V, X - o[:, None]], axis=-1)

    def residual(o):  # type: ignore[no-untyped-def]
        return np.concatenate([
            _per_time_lstsq(A[:, j], V[:, j], X[:, j] - o, F[:, j])[1] for j in range(A.shape[1])
        ])  # fmt: skip

    ref = scipy.optimize.least_squares(residual, np.zeros(n), method="lm", x_scale=0.01,
                                       xtol=1e-15, ftol=1e-15, gtol=1e-15)  # fmt: skip
    o4, r4 = _fit_origins(rows, F, ok, n, max_iterations=4)
    np.testing.assert_allclose(o4, ref.x, rtol=0, atol=1e-10)
    np.testing.assert_allclose(np.sqrt(np.mean(r4**2)), np.sqrt(np.mean(ref.fun**2)), rtol=1e-9)
    o1, _ = _fit_origins(rows, F, ok, n, max_iterations=1)
    assert np.max(np.abs(o1 - ref.x)) > 1e-6  # (the premise: one step is not enough)
