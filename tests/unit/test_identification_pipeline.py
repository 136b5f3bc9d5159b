"""The ensemble pipeline step by step, on analytic arms behind a known grip and channel skew.

The data are written here in closed form: minimum-jerk movements with a 4-sine perturbation,
the arm's force of eq. 9 with the paper's decaying damping and stiffness, the handle ahead of
the arm by the grip's deflection (a spring and damper: ``tau delta' + delta = f / k_g``,
integrated exactly for a force linear between samples, not by the estimator's Tustin filter),
and the force channel read some samples late. Each step of :func:`identify_ensemble` is then
checked against that truth: the grip search, the onset re-alignment, the kinematic onsets, the
fit of the proposed model and the whole pipeline with its steps given or searched.
"""

from __future__ import annotations

import numpy as np
import pytest

from coopcarry.identification import IdentificationError, Trial, align_trials
from coopcarry.identification.batch import batch_least_squares
from coopcarry.identification.grip import (
    COMPLIANCES_M_PER_N,
    RIGID,
    Grip,
    _best_compliance,
    arm_trial,
    estimate_grip,
)
from coopcarry.identification.origin import ensemble_with_origins
from coopcarry.identification.parametric import proposed_law
from coopcarry.identification.pipeline import (
    DEFAULT_TUNING,
    METHODS,
    _kinematic_onsets,
    filtered_signals,
    fit_proposed,
    identify_ensemble,
    identify_samples,
    refine_onsets,
)
from coopcarry.identification.segmentation import Movement

from ..analytic import min_jerk

T = 1e-3
M, C0, CINF, K0, KINF, TAU = 1.3, 30.0, 4.0, 350.0, 40.0, 0.12
KG, TAU_G = 4000.0, 0.004  # the grip: 4 kN/m, 4 ms (damping 16 N s/m), between grid points


def _grip_deflection(f: np.ndarray, kg: float, tau: float) -> np.ndarray:
    """``tau d' + d = f / kg`` from rest, exact for ``f`` linear between samples."""
    if tau == 0.0:
        return f / kg
    a = np.exp(-T / tau)
    q = np.diff(f) / T
    d = np.empty_like(f)
    d[0] = f[0] / kg
    for i in range(f.size - 1):
        d[i + 1] = (f[i + 1] - q[i] * tau) / kg + (d[i] - (f[i] - q[i] * tau) / kg) * a
    return d


def _arm(
    rng,
    amplitude,
    duration,
    *,
    onset=0.3,
    kg=KG,
    tau_g=TAU_G,
    skew=0,
    noise_n=0.02,
    pre_excite=False,
):  # type: ignore[no-untyped-def]
    """One movement: (handle trial, arm position, onset).

    Before the onset the arm is at rest (no force) or, with ``pre_excite``, perturbed with its
    rest impedance (CINF, KINF); at the onset the damping and stiffness step to (C0, K0) and
    decay with TAU.
    """
    t = np.arange(round((onset + duration + 0.6) / T) + 1) * T
    u = t - onset
    x, v, a = min_jerk(u, amplitude, duration)
    w = 2 * np.pi * rng.uniform(3.0, 9.0, 4)
    arg = np.outer(u, w) + rng.uniform(0, 2 * np.pi, 4)
    amp = 1e-3 * np.sqrt(2.0 / 4)
    s, sd, sdd = (
        amp * np.sin(arg).sum(1),
        amp * (w * np.cos(arg)).sum(1),
        -amp * (w**2 * np.sin(arg)).sum(1),
    )
    if pre_excite:
        x, v, a = x + s, v + sd, a + sdd
    else:
        r, rd, rdd = min_jerk(u, 1.0, 0.05)  # the perturbation fades in with the movement
        x, v, a = x + r * s, v + rd * s + r * sd, a + rdd * s + 2 * rd * sd + r * sdd
    e = np.where(u >= 0.0, np.exp(-np.maximum(u, 0.0) / TAU), 0.0)
    f = M * a + (CINF + (C0 - CINF) * e) * v + (KINF + (K0 - KINF) * e) * x
    handle = x + (_grip_deflection(f, kg, tau_g) if np.isfinite(kg) else 0.0)
    f = f + noise_n * rng.standard_normal(t.size)
    if skew:  # the force channel reads `skew` samples late
        f = np.concatenate([np.full(skew, f[0]), f[:-skew]])
    return Trial(t, handle + 0.05, f), x, onset


def _set(seed: int, n: int = 8, **kw):  # type: ignore[no-untyped-def]
    rng = np.random.default_rng(seed)
    shapes = [(amp, dur) for dur in (0.6, 0.9, 1.2) for amp in (0.12, 0.16, 0.2)]
    out = [_arm(rng, amp, dur, **kw) for amp, dur in shapes]
    return [o[0] for o in out[:n]], np.array([o[2] for o in out[:n]]), [o[1] for o in out[:n]]


def _truth(t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    e = np.exp(-t / TAU)
    return CINF + (C0 - CINF) * e, KINF + (K0 - KINF) * e


# --- the grip ------------------------------------------------------------------------------


def test_a_grip_describes_itself_for_the_cli() -> None:
    assert RIGID.describe() == "rigid"
    assert RIGID.stiffness_npm == float("inf") and RIGID.damping_nspm == 0.0
    g = Grip(1.0 / 4000.0, 0.003)
    assert g.describe() == "4 kN/m, time constant 3 ms (damping 12 N s/m)"
    g = Grip(1.0 / 4567.0, 0.00999)  # three significant digits of each
    assert g.describe() == "4.57 kN/m, time constant 9.99 ms (damping 45.6 N s/m)"


def test_the_best_compliance_is_refined_between_grid_neighbours() -> None:
    target = 3.3e-4  # m/N: between two grid points

    def cost(kappa: float) -> float:
        return 5.0 + (np.log(kappa) - np.log(target)) ** 2 if kappa > 0 else 50.0

    rss, kappa = _best_compliance(cost)
    assert kappa == pytest.approx(target, rel=0.02)
    assert rss == pytest.approx(5.0, abs=1e-3)
    assert target not in COMPLIANCES_M_PER_N
    # Rigid (compliance 0) the best: returned as such, with its cost.
    assert _best_compliance(lambda k: 1.0 + k) == (1.0, 0.0)
    # The softest grid point the best: the search stays inside the grid.
    rss, kappa = _best_compliance(lambda k: 9.0 - k if k > 0 else 99.0)
    assert kappa == pytest.approx(COMPLIANCES_M_PER_N[-1], rel=0.02)
    assert rss < 9.0


def test_the_grip_search_finds_the_grip_and_the_channel_skew() -> None:
    trials, onsets, _ = _set(1, skew=2)
    est = estimate_grip(
        trials, onsets, cutoff_hz=64.0, origins_m=np.zeros(len(trials)), skews=(-1, 0, 1, 2, 3)
    )
    assert est.skew_samples == 2
    assert est.grip.stiffness_npm == pytest.approx(KG, rel=0.1)
    assert est.grip.time_constant_s == pytest.approx(TAU_G, abs=0.0005)  # refined off the grid
    np.testing.assert_array_equal(est.skews, [-1, 0, 1, 2, 3])
    assert int(np.argmin(est.skew_residual_rms_n)) == 3
    assert est.residual_rms_n == pytest.approx(est.skew_residual_rms_n[3])
    # The model explains the force better than a rigid grip without skew (measured: 0.069 N
    # against 0.144 N).
    assert est.residual_rms_n < 0.6 * est.rigid_residual_rms_n


@pytest.mark.parametrize("skew", [0, 1, 2])
def test_with_the_grip_known_the_skew_alone_is_found(skew: int) -> None:
    trials, onsets, _ = _set(9, skew=skew)
    given = Grip(1.0 / KG, TAU_G)
    est = estimate_grip(
        trials, onsets, cutoff_hz=64.0, origins_m=np.zeros(len(trials)), skews=range(-3, 4),
        grip=given,
    )  # fmt: skip
    assert est.grip == given and est.skew_samples == skew
    # Measured: the true skew's residual is at most 0.62 of every other skew's.
    others = np.delete(est.skew_residual_rms_n, skew + 3)
    assert est.residual_rms_n < 0.7 * others.min()


def test_a_rigid_sensor_comes_out_rigid_and_unskewed() -> None:
    trials, onsets, _ = _set(2, kg=np.inf)
    est = estimate_grip(
        trials, onsets, cutoff_hz=64.0, origins_m=np.zeros(len(trials)), skews=(-1, 0, 1)
    )
    assert est.skew_samples == 0
    assert est.grip.stiffness_npm > 200e3  # rigid, or too stiff to matter
    assert est.residual_rms_n <= est.rigid_residual_rms_n
    # Without time constants only the rigid grip is tried.
    est = estimate_grip(
        trials, onsets, cutoff_hz=64.0, origins_m=np.zeros(len(trials)), time_constants_s=()
    )
    assert est.grip is RIGID and est.residual_rms_n == est.rigid_residual_rms_n


def test_the_grip_search_refuses_what_it_cannot_fit() -> None:
    trials, onsets, _ = _set(3, n=4)
    with pytest.raises(IdentificationError, match="no skew to search"):
        estimate_grip(trials, onsets, cutoff_hz=64.0, origins_m=np.zeros(4), skews=())
    with pytest.raises(IdentificationError, match="no valid samples in the grip fit window"):
        estimate_grip(trials, onsets + 10.0, cutoff_hz=64.0, origins_m=np.zeros(4))


def test_the_arm_position_behind_the_found_grip_is_the_arm_s() -> None:
    trials, _, arms = _set(4, n=1)
    got = arm_trial(trials[0], Grip(1.0 / KG, TAU_G))
    deflection = trials[0].position_m - 0.05 - arms[0]
    # The correction removes the deflection (up to ~3 mm at the peak force) to within 2 %.
    err = got.position_m - 0.05 - arms[0]
    assert np.max(np.abs(deflection)) > 1e-3
    assert np.max(np.abs(err)) < 0.02 * np.max(np.abs(deflection)) + 1e-5


# --- onsets --------------------------------------------------------------------------------


def test_the_kinematic_onsets_are_the_minimum_jerk_starts() -> None:
    trials, onsets, _ = _set(5, n=4, kg=np.inf)
    moves = []
    for tr, on in zip(trials, onsets, strict=True):
        i = int(np.searchsorted(tr.time_s, on + 0.1))  # crossing a speed threshold, later
        j = int(np.searchsorted(tr.time_s, on + 0.5))
        moves.append(Movement(0, tr.time_s.size, i, j, 1))
    got = _kinematic_onsets(trials, moves)
    np.testing.assert_allclose(got, onsets, atol=5e-3)


def test_refined_onsets_undo_relative_misalignment_and_keep_the_median() -> None:
    trials, onsets, _ = _set(6, kg=np.inf)
    al = align_trials(trials, onsets_s=onsets, cutoff_hz=12.0, horizon_s=0.6)
    fit = ensemble_with_origins(al, fit_window_s=(0.0, 0.5))
    off = np.array([6, 0, 0, -4, 0, 0, 3, 0])  # samples
    got = refine_onsets(trials, onsets + off * T, fit, cutoff_hz=12.0, max_shift_s=0.01)
    np.testing.assert_allclose((got - onsets) / T, 0.0, atol=1.01)
    # An offset shared by every trial cannot be seen: the median shift is removed.
    got = refine_onsets(trials, onsets + (off + 5) * T, fit, cutoff_hz=12.0, max_shift_s=0.02)
    np.testing.assert_allclose((got - onsets) / T, 5.0, atol=1.01)
    # Shifts are limited to max_shift_s: 6 samples off with 3 allowed moves 3.
    got = refine_onsets(trials, onsets + off * T, fit, cutoff_hz=12.0, max_shift_s=0.003)
    assert round((got[0] - onsets[0]) / T) == 3
    # Filtered signals handed in give the same answer as computed here.
    kept = [filtered_signals(tr, 12.0) for tr in trials]
    np.testing.assert_array_equal(
        refine_onsets(
            trials, onsets + off * T, fit, cutoff_hz=12.0, max_shift_s=0.01, filtered=kept
        ),
        refine_onsets(trials, onsets + off * T, fit, cutoff_hz=12.0, max_shift_s=0.01),
    )


def test_the_filtered_signals_are_position_from_start_and_its_derivatives() -> None:
    t = np.arange(3000) * T
    w = 2 * np.pi * 1.0
    tr = Trial(t, 0.2 + 0.01 * np.sin(w * t), 3.0 * np.cos(w * t))
    x, v, a, f = filtered_signals(tr, 20.0)
    mid = slice(500, 2500)  # away from the filter's ends
    np.testing.assert_allclose(x[mid], 0.01 * np.sin(w * t[mid]), atol=2e-5)
    np.testing.assert_allclose(v[mid], 0.01 * w * np.cos(w * t[mid]), atol=2e-4)
    np.testing.assert_allclose(a[mid], -0.01 * w**2 * np.sin(w * t[mid]), atol=2e-3)
    np.testing.assert_allclose(f[mid], 3.0 * np.cos(w * t[mid]), atol=5e-3)


# --- the whole pipeline --------------------------------------------------------------------


def _rms_relative(est) -> tuple[float, float]:  # type: ignore[no-untyped-def]
    ens = est.fit.ensemble
    g = ens.time_since_onset_s
    w = (g >= 0.05) & (g <= 0.4)
    c, k = _truth(g[w])
    rc = np.sqrt(np.mean((ens.damping_nspm[w] - c) ** 2)) / C0
    rk = np.sqrt(np.mean((ens.stiffness_npm[w] - k) ** 2)) / K0
    return float(rc), float(rk)


def test_the_ensemble_with_every_step_given_recovers_the_impedance() -> None:
    trials, onsets, _ = _set(7, kg=np.inf)
    # One onset for every record: shift each record so its movement starts at 0.3 s (it does).
    est = identify_ensemble(trials, onset_s=0.3, cutoff_hz=12.0, grip=RIGID, skew_samples=0)
    rc, rk = _rms_relative(est)
    # Measured: 1.6 % and 5.8 % (the 12 Hz filter's bias on the 0.12 s decay).
    assert rc < 0.05 and rk < 0.1
    assert est.grip is RIGID and est.skew_samples == 0 and est.cutoff_hz == 12.0
    assert est.grip_estimate is None and est.cutoff_choice is None
    assert est.detected_onsets_s is None and est.onset_interval_s is None
    np.testing.assert_array_equal(est.onsets_s, onsets)
    np.testing.assert_array_equal(est.record_index, np.arange(len(trials)))
    # The output grid runs to the horizon (1 s by default, cut to the shortest tail: 1.2 s).
    assert est.fit.ensemble.time_since_onset_s[-1] == pytest.approx(1.0, abs=T)
    # The proposed model fitted to it, from 40 ms (measured: k0 +3 %, the others within 2 %).
    p = fit_proposed(est)
    assert p.mass_kg == pytest.approx(M, rel=0.03)
    assert p.damping0_nspm == pytest.approx(C0, rel=0.05)
    assert p.damping_inf_nspm == pytest.approx(CINF, rel=0.05)
    assert p.stiffness0_npm == pytest.approx(K0, rel=0.1)
    assert p.stiffness_inf_npm == pytest.approx(KINF, rel=0.05)
    assert p.tau_s == pytest.approx(TAU, rel=0.05)
    law = proposed_law(p)
    assert law.shape == "exponential" and law.tau_s == p.tau_s
    assert law.k0_npm == max(p.stiffness0_npm, 0.0)


def test_the_ensemble_detects_and_realigns_the_onsets() -> None:
    trials, onsets, _ = _set(8, kg=np.inf, pre_excite=True)
    est = identify_ensemble(trials, cutoff_hz=12.0, grip=RIGID, skew_samples=0)
    assert est.detected_onsets_s is not None and est.onset_interval_s is not None
    np.testing.assert_allclose(est.detected_onsets_s, onsets, atol=0.015)
    np.testing.assert_allclose(est.onsets_s, onsets, atol=0.01)
    # Each interval holds its onset and is at least a sample wide either side.
    lo, hi = est.onset_interval_s[:, 0], est.onset_interval_s[:, 1]
    assert (lo < est.onsets_s).all() and (est.onsets_s < hi).all()
    assert ((lo <= onsets + T) & (onsets - T <= hi)).mean() >= 0.75
    rc, rk = _rms_relative(est)
    assert rc < 0.15 and rk < 0.15


def test_the_ensemble_searches_the_grip_and_skew_when_not_given() -> None:
    trials, _, _ = _set(9, skew=1)
    est = identify_ensemble(trials, onset_s=0.3, cutoff_hz=12.0)
    assert est.grip_estimate is not None
    assert est.skew_samples == 1
    assert est.grip.stiffness_npm == pytest.approx(KG, rel=0.15)
    assert est.grip.time_constant_s == pytest.approx(TAU_G, abs=0.0015)
    rc, rk = _rms_relative(est)
    assert rc < 0.1 and rk < 0.1
    # With the grip given, the skew alone is searched, with that grip.
    given = Grip(1.0 / KG, TAU_G)
    est = identify_ensemble(trials, onset_s=0.3, cutoff_hz=12.0, grip=given)
    assert est.grip == given and est.skew_samples == 1
    assert est.grip_estimate is not None and est.grip_estimate.grip == given


def test_the_ensemble_needs_four_movements_and_an_onset_inside_each_record() -> None:
    trials, _, _ = _set(10, n=3, kg=np.inf)
    with pytest.raises(IdentificationError, match="at least 4 movements in all, got 3"):
        identify_ensemble(trials, onset_s=0.3, cutoff_hz=8.0, grip=RIGID, skew_samples=0)
    trials, _, _ = _set(10, n=4, kg=np.inf)
    with pytest.raises(IdentificationError, match=r"onset 99\.0 s is outside the record"):
        identify_ensemble(trials, onset_s=99.0, cutoff_hz=8.0, grip=RIGID, skew_samples=0)


# --- batch least squares and the per-sample pipeline -----------------------------------------
# The batch reference is written from the textbook formulas (normal equations, s^2 (X^T X)^-1,
# the condition numbers of X and of X with unit columns) in plain numpy. The per-sample record
# is two movements (forward, back) of a constant arm about each movement's start.


MS, CS, KS = 1.4, 18.0, 250.0  # the per-sample record's constant arm


def test_batch_least_squares_is_the_textbook_fit() -> None:
    rng = np.random.default_rng(0)
    X = rng.standard_normal((200, 3)) * np.array([1.0, 100.0, 0.01])  # very different units
    y = X @ np.array([2.0, -0.03, 400.0]) + 0.1 * rng.standard_normal(200)
    X[7, 1] = np.nan  # rows with a NaN are left out
    y[11] = np.inf
    res = batch_least_squares(X, y)
    ok = np.isfinite(X).all(1) & np.isfinite(y)
    A, b = X[ok], y[ok]
    theta = np.linalg.solve(A.T @ A, A.T @ b)
    r = b - A @ theta
    s2 = r @ r / (A.shape[0] - 3)
    cov = s2 * np.linalg.inv(A.T @ A)
    np.testing.assert_allclose(res.theta, theta, rtol=1e-9)
    np.testing.assert_allclose(res.covariance, cov, rtol=1e-7)
    np.testing.assert_allclose(res.std_error, np.sqrt(np.diag(cov)), rtol=1e-7)
    assert res.residual_rms == pytest.approx(np.sqrt(np.mean(r**2)), rel=1e-9)
    assert res.n_rows == 198
    sv = np.linalg.svd(A, compute_uv=False)
    assert res.cond_raw == pytest.approx(sv[0] / sv[-1], rel=1e-9)
    sv_s = np.linalg.svd(A / np.linalg.norm(A, axis=0), compute_uv=False)
    assert res.cond_scaled == pytest.approx(sv_s[0] / sv_s[-1], rel=1e-9)
    assert res.cond_scaled < 2.0 < 1e3 < res.cond_raw  # scaling removes the units' spread


def test_batch_least_squares_refuses_what_it_cannot_fit() -> None:
    X = np.ones((5, 2))
    with pytest.raises(IdentificationError) as e:
        batch_least_squares(X, np.ones(4))
    assert str(e.value) == "phi must have shape (N, n) and y shape (N,), got (5, 2) and (4,)"
    with pytest.raises(IdentificationError) as e:
        batch_least_squares(np.ones(5), np.ones(5))
    assert "got (5,) and (5,)" in str(e.value)
    with pytest.raises(IdentificationError) as e:
        batch_least_squares(np.ones((2, 2)), np.ones(2))
    assert str(e.value) == "need at least 3 valid rows for 2 parameters, got 2"
    assert (
        batch_least_squares(np.array([[1.0, 0.0], [0.0, 1.0], [1.0, 1.0]]), np.ones(3)).n_rows == 3
    )
    Z = np.column_stack([np.ones(6), np.zeros(6), np.arange(6.0)])
    with pytest.raises(IdentificationError) as e:
        batch_least_squares(Z, np.ones(6))
    assert str(e.value) == "regressor column(s) [1] are 0"
    D = np.column_stack([np.arange(6.0), 2.0 * np.arange(6.0)])
    with pytest.raises(IdentificationError) as e:
        batch_least_squares(D, np.ones(6))
    assert str(e.value) == "regressor is rank deficient (rank 1 < 2)"


def _record(seed: int = 0) -> tuple[Trial, float]:
    """Forward 0.15 m at 0.5 s and back at 2.5 s (1 s each), perturbed throughout; a constant
    arm about the position where each movement starts. Returns the record and the split time
    (half-way between the movements)."""
    rng = np.random.default_rng(seed)
    t = np.arange(round(4.2 / T) + 1) * T
    x1, v1, a1 = min_jerk(t - 0.5, 0.15, 1.0)
    x2, v2, a2 = min_jerk(t - 2.5, -0.15, 1.0)
    x, v, a = x1 + x2, v1 + v2, a1 + a2
    for _ in range(4):
        w, ph = 2 * np.pi * rng.uniform(2.0, 8.0), rng.uniform(0, 2 * np.pi)
        amp = 8e-4
        x = x + amp * np.sin(w * t + ph)
        v = v + amp * w * np.cos(w * t + ph)
        a = a - amp * w**2 * np.sin(w * t + ph)
    origin = np.where(t < 2.0, x[0], x[round(2.0 / T)])  # each segment's first sample
    f = MS * a + CS * v + KS * (x - origin) + 0.02 * rng.standard_normal(t.size)
    return Trial(t, x, f), 2.0


def test_batch_recovers_each_movement_s_impedance_with_x_from_its_segment_start() -> None:
    rec, split = _record()
    res = identify_samples(rec, method="batch")
    # Two segments, split half-way between the movements (within the 2 Hz filter's smear).
    first = int(np.argmax(res.segment == 1))
    assert res.segment[0] == 0 and res.segment[-1] == 1
    assert abs(rec.time_s[first] - split) < 0.1
    assert set(np.unique(res.segment)) == {0, 1}
    for s in (0, 1):
        m, c, k = res.physical[res.segment == s][0]
        assert m == pytest.approx(MS, rel=0.03)
        assert c == pytest.approx(CS, rel=0.05)
        assert k == pytest.approx(KS, rel=0.03)
        # One estimate per segment, on every sample of it; its condition numbers likewise.
        assert np.ptp(res.physical[res.segment == s], axis=0).max() == 0.0
        assert np.ptp(res.condition_number[res.segment == s]) == 0.0
        assert (
            res.condition_number_raw[res.segment == s][0]
            > res.condition_number[res.segment == s][0]
        )
    np.testing.assert_array_equal(res.coefficients, res.physical)  # physical regressor: m, c, k
    np.testing.assert_array_equal(res.time_s, rec.time_s)
    # The time since onset counts from each segment's detected impedance onset, near the
    # movement starts (the arm's impedance is constant: any onset in the rest fits).
    assert res.onsets_s.shape == (2,)
    for s, start in ((0, 0.5), (1, 2.5)):
        sel = res.segment == s
        np.testing.assert_allclose(res.time_s[sel] - res.time_since_onset_s[sel], res.onsets_s[s])
        assert start - 0.5 <= res.onsets_s[s] <= start + 0.5


def test_without_detection_the_onset_is_the_speed_threshold_crossing_and_given_one_is_used() -> (
    None
):
    rec, _ = _record(1)
    res = identify_samples(rec, method="batch", detect_onsets=False)
    # 20 % of the 0.28 m/s peak, crossed ~0.1 s after each start (zero-phase 2 Hz filter).
    assert 0.5 < res.onsets_s[0] < 0.7 and 2.5 < res.onsets_s[1] < 2.7
    res = identify_samples(rec, method="batch", onset_s=0.5)
    assert (res.segment == 0).all() and res.onsets_s.tolist() == [0.5]
    np.testing.assert_allclose(res.time_since_onset_s, rec.time_s - 0.5)
    with pytest.raises(IdentificationError, match=r"onset 9\.0 s is outside the record"):
        identify_samples(rec, method="batch", onset_s=9.0)


@pytest.mark.parametrize("method", ["ff", "kf"])
def test_recursive_methods_converge_to_the_arm_in_each_movement(method: str) -> None:
    rec, _ = _record(2)
    res = identify_samples(rec, method=method)
    for s, end in ((0, 1.9), (1, 4.1)):
        i = round(end / T)
        assert res.segment[i] == s
        _, c, k = res.physical[i]
        assert k == pytest.approx(KS, rel=0.1) and c == pytest.approx(CS, rel=0.2)
    assert np.isfinite(res.condition_number[round(1.9 / T)])
    # Another tuning gives another answer (it is passed on).
    other = identify_samples(rec, method=method, tuning=DEFAULT_TUNING[method] * 0.5)
    assert not np.array_equal(other.physical, res.physical)


def test_the_paper_regressor_gives_arx_coefficients_and_their_physical_values() -> None:
    full, _ = _record(3)
    first = full.time_s < 2.0  # the first movement alone: one origin
    rec = Trial(full.time_s[first], full.position_m[first], full.force_n[first])
    res = identify_samples(rec, method="batch", regressor="paper", onset_s=0.5)
    a = res.coefficients[-1]
    m, c, k = res.physical[-1]
    # Eqs. 10-11 with eq. 9's force: a1 = m/T^2 + c/T + k, a2 = -2m/T^2 - c/T, a3 = m/T^2
    # (inverted: m = a3 T^2, c = -(a2 + 2 a3) T, k = a1 + a2 + a3).
    assert m == pytest.approx(a[2] * T**2, rel=1e-9)
    assert c == pytest.approx(-(a[1] + 2 * a[2]) * T, rel=1e-9)
    assert k == pytest.approx(a.sum(), rel=1e-6)
    assert k == pytest.approx(KS, rel=0.1)


def test_an_unknown_method_lists_the_valid_ones() -> None:
    rec, _ = _record()
    with pytest.raises(IdentificationError) as e:
        identify_samples(rec, method="ensemble")
    assert str(e.value) == f"unknown method 'ensemble'; valid: {', '.join(METHODS)}"
    assert METHODS == ("ff", "kf", "ng", "ug", "batch", "ensemble")


@pytest.mark.parametrize("staggered", [False, True])
def test_the_onset_intervals_widen_the_detectors_by_the_alignment_s_uncertainty(
    staggered: bool,
) -> None:
    """Each interval is the detector's own (moved with the re-alignment), widened on both sides
    by the standard error of the median offset (1.96 x 1.2533 sigma / sqrt(n), sigma from the
    MAD of detections about the alignment) and half a sample (module docstring of _fit_pass).
    Staggered: every record's movement starts at another time (0.25-0.6 s), so the offsets'
    spread is not the onsets' spread."""
    from coopcarry.identification.segmentation import movement_onset_estimates

    if staggered:
        rng = np.random.default_rng(18)
        shapes = [(amp, dur) for dur in (0.6, 0.9) for amp in (0.12, 0.16, 0.2)]
        trials = [_arm(rng, amp, dur, onset=0.25 + 0.07 * i, kg=np.inf, pre_excite=True)[0]
                  for i, (amp, dur) in enumerate(shapes)]  # fmt: skip
    else:
        trials, _, _ = _set(8, kg=np.inf, pre_excite=True)
    est = identify_ensemble(trials, cutoff_hz=12.0, grip=RIGID, skew_samples=0)
    moves = segment_movements_of(trials)
    det = [
        movement_onset_estimates(tr, [mv], cutoff_hz=30.0)[0]
        for tr, mv in zip(trials, moves, strict=True)
    ]
    np.testing.assert_array_equal(est.detected_onsets_s, [e.onset_s for e in det])
    d = est.detected_onsets_s - est.onsets_s
    sigma = 1.4826 * np.median(np.abs(d - np.median(d)))
    half = 1.96 * 1.2533 * sigma / np.sqrt(d.size) + 0.5 * T
    low = est.onsets_s + np.array([e.low_s - e.onset_s for e in det]) - half
    high = est.onsets_s + np.array([e.high_s - e.onset_s for e in det]) + half
    np.testing.assert_allclose(
        est.onset_interval_s, np.column_stack([low, high]), rtol=0, atol=1e-12
    )


def segment_movements_of(trials):  # type: ignore[no-untyped-def]
    """Each trial's one movement as the pipeline sees it (segment_movements on the trial)."""
    from coopcarry.identification.segmentation import segment_movements

    out = []
    for tr in trials:
        (mv,) = segment_movements(tr.time_s, tr.position_m)
        out.append(mv)
    return out


def test_without_a_cutoff_the_ensemble_chooses_one_by_cross_validation() -> None:
    from coopcarry.identification.bandwidth import choose_cutoff

    trials, onsets, _ = _set(7, kg=np.inf)
    est = identify_ensemble(trials, onset_s=0.3, grip=RIGID, skew_samples=0)
    assert est.cutoff_choice is not None
    choice = choose_cutoff(trials, onsets)
    assert est.cutoff_hz == choice.cutoff_hz
    np.testing.assert_array_equal(est.cutoff_choice.cv_rms_n, choice.cv_rms_n)
    # A noise-free position and 0.02 N of force noise: nothing to smooth, the top candidate.
    assert est.cutoff_hz == 128.0
    rc, rk = _rms_relative(est)
    assert rc < 0.05 and rk < 0.1


# --- the grip search against a direct evaluation -------------------------------------------
# Each candidate (grip, skew) evaluated the plain way: pair the channels by trimming them
# (deskewed), put the arm behind the grip (arm_trial), filter and differentiate that arm's
# position, read every stride-th sample of the window by index and fit (m, c, k) per time
# with lstsq. The search's pencil of Gram matrices and its interpolation must give the same
# residuals, and no grid point may beat what it returns.


def _direct_rms(trials, onsets, grip, skew, *, cutoff=64.0, window=(0.0, 0.5), stride=4,
                origins=None):  # type: ignore[no-untyped-def]  # fmt: skip
    from coopcarry.identification.regressor import central_derivatives, lowpass
    from coopcarry.identification.skew import deskewed

    origins = np.zeros(len(trials)) if origins is None else origins
    js = [j for j in range(int(window[1] / T + 1e-9) + 1) if j * T >= window[0] and j % stride == 0]
    rows: dict[int, list[list[float]]] = {j: [] for j in js}
    for tr, t0, o in zip(trials, onsets, origins, strict=True):
        arm = arm_trial(deskewed(tr, skew), grip)
        x, v, a = central_derivatives(arm.position_m - arm.position_m[0], sample_time_s=T,
                                      cutoff_hz=cutoff)  # fmt: skip
        f = lowpass(arm.force_n, sample_time_s=T, cutoff_hz=cutoff)
        i0 = round((t0 - arm.time_s[0]) / T)
        for j in js:
            rows[j].append([a[i0 + j], v[i0 + j], x[i0 + j] - x[i0] - o, f[i0 + j]])
    return _per_time_rms(rows)


def _per_time_rms(rows: dict[int, list[list[float]]]) -> float:
    """RMS residual of a lstsq fit of (a, v, x) to f at each time, over every row."""
    rss, n = 0.0, 0
    for per_time in rows.values():
        r = np.array(per_time)
        if r.shape[0] == 0:
            continue
        theta = np.linalg.lstsq(r[:, :3], r[:, 3], rcond=None)[0]
        rss += float(np.sum((r[:, 3] - r[:, :3] @ theta) ** 2))
        n += r.shape[0]
    return float(np.sqrt(rss / n))


def test_the_grip_search_residuals_are_the_direct_fits_of_what_it_returns() -> None:
    trials, onsets, _ = _set(11, n=6, skew=1)
    origins = np.linspace(-0.01, 0.01, 6)
    kw = dict(cutoff_hz=64.0, origins_m=origins, window_s=(0.02, 0.45), stride_s=0.003)
    est = estimate_grip(trials, onsets, skews=(-1, 0, 1, 2), **kw)  # type: ignore[arg-type]
    direct = dict(cutoff=64.0, window=(0.02, 0.45), stride=3, origins=origins)
    # (Origins off the truth's zero: the residuals need not be small, only the same.)
    best = est.skew_samples
    assert est.residual_rms_n == pytest.approx(
        _direct_rms(trials, onsets, est.grip, best, **direct), rel=1e-6
    )
    assert est.rigid_residual_rms_n == pytest.approx(
        _direct_rms(trials, onsets, RIGID, 0, **direct), rel=1e-6
    )
    assert est.skew_residual_rms_n[best + 1] == est.residual_rms_n
    assert est.residual_rms_n == est.skew_residual_rms_n.min()
    # No grid point of any skew fits better than what each skew reports.
    for k, skew in enumerate((-1, 0, 1, 2)):
        for tau in (0.0, 0.003, 0.005):
            for kappa in COMPLIANCES_M_PER_N[::4]:
                g = Grip(float(kappa), tau)
                assert est.skew_residual_rms_n[k] <= _direct_rms(
                    trials, onsets, g, skew, **direct
                ) * (1 + 1e-6)
    # The rigid fit is the unskewed one; without skew 0 it is the first skew's.
    est2 = estimate_grip(trials, onsets, skews=(2, 1), time_constants_s=(0.004,), **kw)  # type: ignore[arg-type]
    assert est2.rigid_residual_rms_n == pytest.approx(
        _direct_rms(trials, onsets, RIGID, 2, **direct), rel=1e-6
    )
    # One time constant: no refinement of it, the compliance alone searched.
    assert est2.grip.time_constant_s == 0.004
    np.testing.assert_array_equal(est2.skews, [2, 1])
    assert est2.skew_samples == 1 and est2.skew_residual_rms_n[1] == est2.residual_rms_n
    assert est2.residual_rms_n == pytest.approx(
        _direct_rms(trials, onsets, est2.grip, 1, **direct), rel=1e-6
    )


def _direct_rms_shared_rows(trials, onsets, grip, skew, skews, *, cutoff=64.0, window=(0.0, 0.45),
                            stride=3):  # type: ignore[no-untyped-def]  # fmt: skip
    """The direct fit on the rows every skew of ``skews`` can score. Each record filtered whole
    (its end is inside the window, so trimming it first would move the filter's edge): the
    handle's derivatives at sample p, the force and the derivatives of its lag through the grip
    at p + skew; a fitted time is kept where, at every skew, these exist (one sample inside the
    record at each end)."""
    from coopcarry.identification.grip import lagged_force
    from coopcarry.identification.regressor import central_derivatives, lowpass

    kappa, tau = grip.compliance_m_per_n, grip.time_constant_s
    js = [j for j in range(int(window[1] / T + 1e-9) + 1) if j * T >= window[0] and j % stride == 0]
    rows: dict[int, list[list[float]]] = {j: [] for j in js}
    for tr, t0 in zip(trials, onsets, strict=True):
        n = tr.time_s.size
        p0 = round((t0 - tr.time_s[0]) / T)
        xh, vh, ah = central_derivatives(tr.position_m - tr.position_m[0], sample_time_s=T,
                                         cutoff_hz=cutoff)  # fmt: skip
        y = lagged_force(tr.force_n, sample_time_s=T, time_constant_s=tau)
        xy, vy, ay = central_derivatives(y, sample_time_s=T, cutoff_hz=cutoff)
        f = lowpass(tr.force_n, sample_time_s=T, cutoff_hz=cutoff)
        for j in js:
            p, q = p0 + j, p0 + j + skew
            if all(1 <= p + s <= n - 2 for s in (0, *skews)):
                x = (xh[p] - xh[p0]) - kappa * (xy[q] - xy[p0 + skew])
                rows[j].append([ah[p] - kappa * ay[q], vh[p] - kappa * vy[q], x, f[q]])
    return _per_time_rms(rows)


def test_every_skew_is_scored_on_the_rows_all_skews_share() -> None:
    """Records that end inside the fitted window: a late skew reads the force past their end
    and could only score fewer rows. Every skew and the rigid fit are scored on the rows all
    skews can use (a skew that dropped rows would shed their residual and win for it)."""
    full, onsets, _ = _set(14, n=6, skew=1)
    trials = []
    for i, (tr, t0) in enumerate(zip(full, onsets, strict=True)):
        end = round((t0 - tr.time_s[0]) / T) + 330 + 29 * i  # 330-475 ms after the onset
        trials.append(Trial(tr.time_s[:end], tr.position_m[:end], tr.force_n[:end]))
    skews = (3, 2, 1, 0, -1)  # the last not the one that reads furthest
    kw = dict(cutoff_hz=64.0, origins_m=np.zeros(6), window_s=(0.0, 0.45), stride_s=0.003)
    est = estimate_grip(trials, onsets, skews=skews, **kw)  # type: ignore[arg-type]
    assert est.residual_rms_n == pytest.approx(
        _direct_rms_shared_rows(trials, onsets, est.grip, est.skew_samples, skews), rel=1e-6
    )
    assert est.rigid_residual_rms_n == pytest.approx(
        _direct_rms_shared_rows(trials, onsets, RIGID, 0, skews), rel=1e-6
    )
    given = Grip(1.0 / KG, TAU_G)
    est = estimate_grip(trials, onsets, skews=skews, grip=given, **kw)  # type: ignore[arg-type]
    for k, skew in enumerate(skews):
        assert est.skew_residual_rms_n[k] == pytest.approx(
            _direct_rms_shared_rows(trials, onsets, given, skew, skews), rel=1e-6
        )


def test_every_sample_of_the_window_and_small_residuals_are_scored_as_they_are() -> None:
    """At a stride of one sample every time of the window, both ends included, is fitted; on a
    rigid, nearly noise-free set each skew's residual (below 1 N^2 in sum) is its own."""
    trials, onsets, _ = _set(15, n=5, kg=np.inf, noise_n=0.002)
    window = (0.01, 0.3)
    est = estimate_grip(trials, onsets, cutoff_hz=64.0, origins_m=np.zeros(5), skews=(0, 1, 2),
                        window_s=window, stride_s=T, grip=RIGID)  # fmt: skip
    for k, skew in enumerate((0, 1, 2)):
        want = _direct_rms(trials, onsets, RIGID, skew, window=window, stride=1)
        # (the search's sums of squares are differences of sums ~1e5 N^2: ~1e-8 N^2 absolute)
        assert est.skew_residual_rms_n[k] == pytest.approx(want, rel=1e-3)
    assert est.skew_residual_rms_n[0] ** 2 * 5 * 291 < 1.0  # the premise: a sum below 1 N^2
    assert est.skew_samples == 0 and est.grip is RIGID
    # Force spikes one sample after the window's end and on an odd sample inside it: the
    # window ends where it says, and a stride of one sample takes every sample.
    spiked = []
    for tr, t0 in zip(trials, onsets, strict=True):
        f = tr.force_n.copy()
        i0 = round((t0 - tr.time_s[0]) / T)
        f[i0 + 301] += 20.0
        f[i0 + 151] += 5.0
        spiked.append(Trial(tr.time_s, tr.position_m, f))
    est = estimate_grip(spiked, onsets, cutoff_hz=64.0, origins_m=np.zeros(5), skews=(0,),
                        window_s=window, stride_s=T, grip=RIGID)  # fmt: skip
    want = _direct_rms(spiked, onsets, RIGID, 0, window=window, stride=1)
    assert est.skew_residual_rms_n[0] == pytest.approx(want, rel=1e-3)


def test_two_time_constants_are_enough_to_refine_between_them() -> None:
    trials, onsets, _ = _set(16, n=6)  # grip 4 kN/m, 4 ms
    kw = dict(cutoff_hz=64.0, origins_m=np.zeros(6), skews=(0,))
    est = estimate_grip(trials, onsets, time_constants_s=(0.002, 0.007), **kw)  # type: ignore[arg-type]
    assert 0.002 < est.grip.time_constant_s < 0.007
    assert est.grip.time_constant_s == pytest.approx(TAU_G, abs=1e-3)
    for tau in (0.002, 0.007):  # each grid point alone, at its best compliance
        alone = estimate_grip(trials, onsets, time_constants_s=(tau,), **kw)  # type: ignore[arg-type]
        assert alone.grip.time_constant_s == tau
        assert est.residual_rms_n < alone.residual_rms_n


def test_with_the_grip_given_each_skew_reports_the_direct_fit_of_that_grip() -> None:
    trials, onsets, _ = _set(12, n=5, skew=2)
    given = Grip(1.0 / KG, TAU_G)
    origins = np.full(5, 0.004)
    est = estimate_grip(trials, onsets, cutoff_hz=64.0, origins_m=origins, skews=(0, 1, 2, 3),
                        grip=given)  # fmt: skip
    for k, skew in enumerate((0, 1, 2, 3)):
        assert est.skew_residual_rms_n[k] == pytest.approx(
            _direct_rms(trials, onsets, given, skew, origins=origins), rel=1e-6
        )
    assert est.rigid_residual_rms_n == pytest.approx(
        _direct_rms(trials, onsets, RIGID, 0, origins=origins), rel=1e-6
    )
    assert est.skew_samples == 2 and est.grip is given


# --- the onset re-alignment against a loop over shifts --------------------------------------


def _profile_fit(g, m, c, k):  # type: ignore[no-untyped-def]
    from coopcarry.identification.ensemble import EnsembleResult
    from coopcarry.identification.origin import OriginFit

    J = g.size
    ens = EnsembleResult(g, m, c, k, np.zeros((J, 3)), np.ones(J), np.full(J, 8), np.zeros(8))
    return OriginFit(ens, np.zeros(8), 0.0)


def _refined_by_loops(trials, onsets, g, m, c, k, *, cutoff, window, max_shift):  # type: ignore[no-untyped-def]
    """Each shift tried in turn, the trial's origin fitted by lstsq, the first least cost kept."""
    js = [j for j in range(g.size) if window[0] <= g[j] <= window[1]]
    w = round(max_shift / T)
    shifts = []
    for tr, on in zip(trials, onsets, strict=True):
        x, v, a, f = filtered_signals(tr, cutoff)
        n = tr.time_s.size
        i0 = round((on - tr.time_s[0]) / T)
        best, best_d = np.inf, 0
        for d in range(-w, w + 1):
            if i0 + d < 1 or i0 + d + js[-1] >= n - 1:
                continue
            r, kk = [], []
            for j in js:
                i = i0 + d + j
                r0 = f[i] - m[j] * a[i] - c[j] * v[i] - k[j] * (x[i] - x[i0 + d])
                if np.isfinite([m[j], c[j], k[j], r0]).all():
                    r.append(r0)
                    kk.append(k[j])
            r, kk = np.array(r), np.array(kk)
            o = np.linalg.lstsq(kk[:, None], -r, rcond=None)[0][0] if np.any(kk) else 0.0
            cost = float(np.sum((r + kk * o) ** 2))
            if cost < best:
                best, best_d = cost, d
        shifts.append(best_d)
    s = np.array(shifts, dtype=float)
    return np.asarray(onsets) + (s - np.round(np.median(s))) * T


def _loop_trials(seed: int):  # type: ignore[no-untyped-def]
    """Random multisine records: onsets near the start and near the end of their records (some
    shifts fall off), a record too short for any shift (its onset stays), and ordinary ones."""
    rng = np.random.default_rng(seed)
    trials, onsets = [], []
    for n, i0 in ((900, 2), (900, 450), (700, 520), (800, 300), (260, 200), (1000, 600)):
        t = np.arange(n) * T + rng.uniform(0, 5)
        w = 2 * np.pi * rng.uniform(1, 6, 3)
        x = 0.02 * np.sin(np.outer(t, w) + rng.uniform(0, 6, 3)).sum(1)
        f = 4.0 * np.cos(np.outer(t, w) + rng.uniform(0, 6, 3)).sum(1) + rng.normal(0, 0.3, n)
        trials.append(Trial(t, x, f))
        onsets.append(t[i0])
    return trials, np.array(onsets)


def test_refined_onsets_are_the_least_cost_shifts_of_a_loop_over_shifts() -> None:
    trials, onsets = _loop_trials(21)
    g = np.arange(300) * T
    m = 1.0 + 0.5 * np.sin(20 * g)
    c = 30.0 * np.exp(-g / 0.1) + 5.0
    k = 300.0 * np.exp(-g / 0.1) - 20.0
    m[40], k[75] = np.nan, np.nan  # not identified at two times: those are skipped
    fit = _profile_fit(g, m, c, k)
    for window, max_shift, cut in (((0.01, 0.15), 0.008, 20.0), ((0.0, 0.25), 0.004, 35.0)):
        got = refine_onsets(trials, onsets, fit, cutoff_hz=cut, max_shift_s=max_shift,
                            fit_window_s=window)  # fmt: skip
        want = _refined_by_loops(trials, onsets, g, m, c, k, cutoff=cut, window=window,
                                 max_shift=max_shift)  # fmt: skip
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-12)
        assert not np.array_equal(got, onsets)  # the data make the shifts matter
    # Without stiffness there is no origin to fit: the cost is the plain residual.
    fit0 = _profile_fit(g, m, c, np.zeros_like(k))
    got = refine_onsets(trials, onsets, fit0, cutoff_hz=20.0, max_shift_s=0.006,
                        fit_window_s=(0.0, 0.2))  # fmt: skip
    want = _refined_by_loops(trials, onsets, g, m, c, np.zeros_like(k), cutoff=20.0,
                             window=(0.0, 0.2), max_shift=0.006)  # fmt: skip
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-12)


def test_refined_onsets_with_gaps_in_the_profile_a_soft_arm_and_the_defaults() -> None:
    """The loop over shifts again: on a profile missing a third of its times (those times
    leave the origin fit as well as the cost), on an arm so soft that its stiffness terms sum
    to less than 1 (the closed-form origin holds at any scale), at the default 30 ms shift."""
    trials, onsets = _loop_trials(22)
    g = np.arange(300) * T
    m = 1.0 + 0.5 * np.sin(20 * g)
    c = 30.0 * np.exp(-g / 0.1) + 5.0
    for k in (300.0 * np.exp(-g / 0.1) + 20.0, 0.01 * np.exp(-g / 0.1) + 0.02):
        gap = k.copy()
        gap[::3] = np.nan
        for kk in (gap, k):
            fit = _profile_fit(g, m, c, kk)
            got = refine_onsets(trials, onsets, fit, cutoff_hz=20.0, fit_window_s=(0.0, 0.2))
            want = _refined_by_loops(trials, onsets, g, m, c, kk, cutoff=20.0, window=(0.0, 0.2),
                                     max_shift=0.03)  # fmt: skip
            np.testing.assert_allclose(got, want, rtol=0, atol=1e-12)
            assert np.max(np.abs(got - onsets)) > 0.004  # shifts beyond a few ms are taken
    assert float(np.sum((0.01 * np.exp(-g[:201] / 0.1) + 0.02) ** 2)) < 1.0  # soft: sum k^2 < 1
    # The filtered signals given are used as they are (computed once by the caller)
    fit = _profile_fit(g, m, c, 300.0 * np.exp(-g / 0.1) + 20.0)
    kept = [filtered_signals(tr, 3.0) for tr in trials]
    at_3 = refine_onsets(trials, onsets, fit, cutoff_hz=3.0)
    assert not np.array_equal(at_3, refine_onsets(trials, onsets, fit, cutoff_hz=35.0))
    np.testing.assert_array_equal(
        refine_onsets(trials, onsets, fit, cutoff_hz=35.0, filtered=kept), at_3
    )


def test_the_re_alignment_reaches_the_first_and_last_shifts_a_record_allows() -> None:
    # Force written from the profile at a true onset the shift window only just reaches: one
    # trial's true onset is sample 1 (the first whose derivatives exist), another's leaves the
    # compared window ending on the record's last sample with derivatives. The arm is at rest
    # at the record's ends (where the zero-phase filter is exact) and makes a minimum-jerk
    # movement inside the window. The loop's answer, and the truth, must be found at both edges.
    g = np.arange(200) * T
    prof = (lambda u: 1.2 + 0.0 * u, lambda u: 25 * np.exp(-u / 0.1) + 5,
            lambda u: 250 * np.exp(-u / 0.1) + 30)  # fmt: skip
    fit = _profile_fit(g, *(p(g) for p in prof))
    trials, onsets, truth = [], [], []
    w, window, n = 4, (0.0, 0.15), 700
    j_last = 150
    cases = [
        (1, 1 + w, 40), (n - 2 - j_last, n - 2 - j_last - w, 570),  # the edges, reached
        (0, w, 40), (n - 1 - j_last, n - 1 - j_last - w, 570),  # a sample beyond: not reached
        (300, 302, 320), (350, 347, 380), (400, 400, 430), (450, 448, 470), (480, 481, 500),
    ]  # fmt: skip
    for true_i0, given, move_i in cases:
        t = np.arange(n) * T
        x, v, a = min_jerk(t - t[move_i], 0.05 + 0.01 * move_i / n, 0.09)
        u = np.maximum(t - t[true_i0], 0.0)
        f = prof[0](u) * a + prof[1](u) * v + prof[2](u) * (x - x[true_i0])
        trials.append(Trial(t, x, f))
        onsets.append(t[given])
        truth.append(t[true_i0])
    onsets = np.array(onsets)
    got = refine_onsets(trials, onsets, fit, cutoff_hz=35.0, max_shift_s=w * T,
                        fit_window_s=window)  # fmt: skip
    want = _refined_by_loops(trials, onsets, g, *(p(g) for p in prof), cutoff=35.0,
                             window=window, max_shift=w * T)  # fmt: skip
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-12)
    # The median shift is 0 here, so the refined onsets are the true ones, except where the
    # truth lies a sample beyond what the record allows: there the nearest allowed.
    truth[2], truth[3] = truth[2] + T, truth[3] - T
    np.testing.assert_allclose(got, truth, rtol=0, atol=1e-12)


def test_the_kinematic_onsets_of_segments_cut_from_a_longer_record() -> None:
    # Two movements of one record, each trial a segment of it: the movements' sample indices
    # count from the record's start, the trials' from their own. A third segment starts
    # mid-movement: its fitted onset lies before its first sample and is clipped to its
    # second (the first whose derivatives exist).
    t = np.arange(4000) * T
    x = 0.3 + min_jerk(t - 0.8, 0.15, 0.7)[0] + min_jerk(t - 2.6, -0.12, 0.9)[0]
    segs = [(300, 1900, 0.8, 1.5), (2000, 4000, 2.6, 3.5), (1000, 1900, 0.8, 1.5)]
    trials, moves = [], []
    for a, b, on, end in segs:
        trials.append(Trial(t[a:b], x[a:b], np.zeros(b - a)))
        # Speed-threshold crossings, some samples after the onset and before the end.
        moves.append(Movement(a, b, round((on + 0.06) / T), round((end - 0.06) / T), 1))
    got = _kinematic_onsets(trials, moves)
    np.testing.assert_allclose(got[:2], [0.8, 2.6], atol=2e-4)
    assert got[2] == t[1001]


def test_the_per_sample_pipeline_runs_the_estimator_on_each_segment_s_rows() -> None:
    from coopcarry.identification import ForgettingFactor, physical_regressor
    from coopcarry.identification.recursive import running_condition

    rec, _ = _record(4)
    res = identify_samples(rec, method="ff")
    assert res.segment.dtype == np.int64 and set(np.unique(res.segment)) == {0, 1}
    for a in (res.coefficients, res.physical, res.condition_number, res.condition_number_raw):
        assert a.dtype == np.float64
    # Each segment: the physical regressor at 30 Hz, a fresh estimator with lambda and p0 = 1e4,
    # and the running condition with that forgetting.
    for s in (0, 1):
        sel = np.flatnonzero(res.segment == s)
        sl = slice(sel[0], sel[-1] + 1)
        data = physical_regressor(time_s=rec.time_s[sl], position_m=rec.position_m[sl],
                                  force_n=rec.force_n[sl], cutoff_hz=30.0)  # fmt: skip
        est = ForgettingFactor(DEFAULT_TUNING["ff"], p0=1e4)
        np.testing.assert_array_equal(res.physical[sl], est.run(data.phi, data.y).theta)
        raw, scaled = running_condition(data.phi, data.valid, forgetting=DEFAULT_TUNING["ff"])
        np.testing.assert_array_equal(res.condition_number[sl], scaled)
        np.testing.assert_array_equal(res.condition_number_raw[sl], raw)
    # p0 and the cutoff are passed on.
    assert not np.array_equal(identify_samples(rec, method="ff", p0=10.0).physical, res.physical)
    assert not np.array_equal(
        identify_samples(rec, method="ff", cutoff_hz=12.0).physical, res.physical
    )
    # Onsets are detected by default; without detection, the speed threshold's; a given onset
    # makes the record one movement whether or not detection is asked for.
    detected = identify_samples(rec, method="batch", detect_onsets=True).onsets_s
    np.testing.assert_array_equal(identify_samples(rec, method="batch").onsets_s, detected)
    kinematic = identify_samples(rec, method="batch", detect_onsets=False).onsets_s
    assert not np.allclose(kinematic, detected, atol=1e-3)
    one = identify_samples(rec, method="batch", onset_s=0.4, detect_onsets=False)
    assert (one.segment == 0).all() and one.onsets_s.tolist() == [0.4]


def test_the_channel_model_search_fits_origins_behind_the_grip_at_the_probe_cutoff() -> None:
    from coopcarry.identification.pipeline import _search_channel_model

    trials, onsets, _ = _set(13, n=5, skew=1)
    given = Grip(1.0 / KG, TAU_G)
    window = (0.0, 0.4)
    for grip in (None, given):
        got = _search_channel_model(trials, onsets, (0, 1, 2), grip, window)
        # Origins fitted at 64 Hz on the arm's positions (behind the given grip), over the
        # origin window, then the search at 64 Hz with them.
        arm = trials if grip is None else [arm_trial(tr, grip) for tr in trials]
        al = align_trials(arm, onsets_s=onsets, cutoff_hz=64.0, horizon_s=window[1])
        origins = ensemble_with_origins(al, fit_window_s=window).origins_m
        want = estimate_grip(trials, onsets, cutoff_hz=64.0, origins_m=origins, skews=(0, 1, 2),
                             grip=grip)  # fmt: skip
        np.testing.assert_array_equal(got.skew_residual_rms_n, want.skew_residual_rms_n)
        assert got.grip == want.grip and got.skew_samples == want.skew_samples == 1
    # A window that starts after the onset: the origins are fitted on it, not on (0, 0.5) s.
    late = (0.05, 0.3)
    got = _search_channel_model(trials, onsets, (1,), given, late)
    al = align_trials([arm_trial(tr, given) for tr in trials], onsets_s=onsets, cutoff_hz=64.0,
                      horizon_s=late[1])  # fmt: skip
    origins = ensemble_with_origins(al, fit_window_s=late).origins_m
    assert not np.allclose(origins, ensemble_with_origins(al).origins_m, rtol=0, atol=1e-7)
    want = estimate_grip(trials, onsets, cutoff_hz=64.0, origins_m=origins, skews=(1,),
                         grip=given)  # fmt: skip
    np.testing.assert_array_equal(got.skew_residual_rms_n, want.skew_residual_rms_n)
    # Origins given: used as they are.
    o = np.full(5, 1e-3)
    got = _search_channel_model(trials, onsets, (1,), given, window, origins_m=o)
    want = estimate_grip(trials, onsets, cutoff_hz=64.0, origins_m=o, skews=(1,), grip=given)
    np.testing.assert_array_equal(got.skew_residual_rms_n, want.skew_residual_rms_n)
    # At a sample rate whose highest candidate cutoff is below 64 Hz, that candidate is used.
    from coopcarry.identification.bandwidth import candidate_cutoffs

    slow = [Trial(tr.time_s[::4] * 1.0, tr.position_m[::4], tr.force_n[::4]) for tr in trials]
    top = float(candidate_cutoffs(4 * T)[-1])
    assert top < 64.0
    got = _search_channel_model(slow, onsets, (0,), RIGID, window)
    al = align_trials(slow, onsets_s=onsets, cutoff_hz=top, horizon_s=window[1])
    origins = ensemble_with_origins(al, fit_window_s=window).origins_m
    want = estimate_grip(slow, onsets, cutoff_hz=top, origins_m=origins, skews=(0,), grip=RIGID)
    np.testing.assert_array_equal(got.skew_residual_rms_n, want.skew_residual_rms_n)


def test_the_compliance_refinement_brackets_the_best_grid_point_by_its_neighbours() -> None:
    kap = COMPLIANCES_M_PER_N

    def bowl(target: float):  # type: ignore[no-untyped-def]
        return lambda k: 2.0 + (np.log(k) - np.log(target)) ** 2 if k > 0 else 50.0

    # The stiffest compliant grid point is the best: refined, not taken for rigid.
    rss, kappa = _best_compliance(bowl(0.9 * kap[1]))
    assert kappa == pytest.approx(kap[1], rel=0.02) and rss < 2.02
    # The best is kap[2], the truth between kap[1] and kap[2]: the bracket reaches down to
    # kap[1] (measured grid costs 0.069 at kap[1], 0.045 at kap[2]).
    target = 1.3e-6
    assert kap[1] < target < kap[2]
    rss, kappa = _best_compliance(bowl(target))
    assert kappa == pytest.approx(target, rel=0.02) and rss == pytest.approx(2.0, abs=1e-3)


def test_the_lagged_force_starts_at_rest_at_the_first_sample() -> None:
    from coopcarry.identification.grip import lagged_force

    f = np.concatenate([[2.0], np.full(99, 5.0)])
    y = lagged_force(f, sample_time_s=T, time_constant_s=0.004)
    assert y[0] == pytest.approx(2.0, abs=1e-12)
    # Then the first-order approach to 5 N (Tustin: within 2 % of exp(-t/tau) here).
    t = np.arange(100) * T
    np.testing.assert_allclose(y[5:], 5.0 - 3.0 * np.exp(-(t[5:] - 0.5 * T) / 0.004), atol=0.06)
    assert lagged_force(f.astype(np.float32), sample_time_s=T, time_constant_s=0.0).dtype == float


# --- the ensemble's wiring -------------------------------------------------------------------
# identify_ensemble composes steps tested above on their own. Here each step is replaced by a
# recorder that returns values chosen by hand, so what the pipeline passes to each step and
# keeps of its answer is checked directly (the steps themselves take seconds on real data).


class _Steps:
    """Recorders for the steps of :func:`identify_ensemble`."""

    def __init__(self, monkeypatch, residuals=(0.5, 0.2, 0.1), models=None):  # type: ignore[no-untyped-def]
        import coopcarry.identification.pipeline as pl

        self.searches: list[dict] = []
        self.fits: list[dict] = []
        self.kinematic: list[tuple] = []
        self.residuals = list(residuals)
        # (grip, skew) each search returns, in call order
        self.models = models or [(Grip(1e-4, 0.002), 1), (Grip(2e-4, 0.003), -2),
                                 (Grip(3e-4, 0.004), 2)]  # fmt: skip

        def segments(rec, onset_s):  # type: ignore[no-untyped-def]
            if onset_s is not None:
                return self.real_segments(rec, onset_s)
            n = rec.time_s.size
            moves = [Movement(10, 60, 20, 50, 1), Movement(60, n - 5, 70, 90, -1)]
            return moves, rec.time_s[[25, 75]]

        def kinematic(trials, moves):  # type: ignore[no-untyped-def]
            self.kinematic.append((list(trials), list(moves)))
            return np.array([tr.time_s[3] for tr in trials])

        def search(trials, onsets_s, skews, grip, origin_window_s, origins_m=None):  # type: ignore[no-untyped-def]
            i = len(self.searches)
            self.searches.append({"trials": list(trials), "onsets": np.array(onsets_s),
                                  "skews": skews, "grip": grip, "window": origin_window_s,
                                  "origins": origins_m})  # fmt: skip
            g, s = self.models[i]
            rms = self.residuals[i]
            return pl.GripEstimate(g, s, rms, 9.0, np.asarray(skews), np.zeros(1))

        def fit_pass(raw, moves, onsets_s, **kw):  # type: ignore[no-untyped-def]
            self.fits.append(
                dict(raw=list(raw), moves=list(moves), onsets=np.array(onsets_s), **kw)
            )
            k = len(self.fits)
            fit = type("Fit", (), {"origins_m": np.full(len(raw), 0.01 * k)})()
            return pl._Pass(fit, np.asarray(onsets_s) + 1e-3 * k, None, 7.0 * k, None, None, None)  # type: ignore[arg-type]

        self.real_segments = pl._segments
        monkeypatch.setattr(pl, "_segments", segments)
        monkeypatch.setattr(pl, "_kinematic_onsets", kinematic)
        monkeypatch.setattr(pl, "_search_channel_model", search)
        monkeypatch.setattr(pl, "_fit_pass", fit_pass)


def _records(n: int = 2, size: int = 200, clock_s: float = 10.0) -> list[Trial]:
    """Records told apart by their force (and, by default, their clocks)."""
    return [Trial(np.arange(size) * T + clock_s * r, np.zeros(size), np.arange(size) + 1000.0 * r)
            for r in range(n)]  # fmt: skip


def test_the_ensemble_cuts_each_movement_from_its_record_and_passes_the_defaults(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    from coopcarry.identification.pipeline import MAX_SKEW_SAMPLES

    steps = _Steps(monkeypatch)
    recs = _records()
    est = identify_ensemble(recs)
    # every movement is its record's samples [start, stop), in record order
    first = steps.searches[0]["trials"]
    want = [(r, sl) for r in range(2) for sl in (slice(10, 60), slice(60, 195))]
    assert len(first) == 4
    for tr, (r, sl) in zip(first, want, strict=True):
        assert np.array_equal(tr.time_s, recs[r].time_s[sl])
        assert np.array_equal(tr.force_n, recs[r].force_n[sl])
    assert est.record_index.tolist() == [0, 0, 1, 1] and est.record_index.dtype == np.int64
    # the grip and skew are searched over every skew, without a grip, at both alignments
    ons = np.array([recs[r].time_s[i] for r in range(2) for i in (25, 75)])
    skews = tuple(range(-MAX_SKEW_SAMPLES, MAX_SKEW_SAMPLES + 1))
    assert len(steps.kinematic) == 1 and steps.kinematic[0][1][1] == Movement(60, 195, 70, 90, -1)
    kin = np.array([tr.time_s[3] for tr in first])
    for s, o in zip(steps.searches[:2], (ons, kin), strict=True):
        assert s["skews"] == skews and s["grip"] is None and s["window"] == (0.0, 0.5)
        assert s["origins"] is None and np.array_equal(s["onsets"], o)
    # the kinematic alignment explained the force better (0.2 N against 0.5 N): its model is
    # fitted, at the detected onsets
    fit0 = steps.fits[0]
    assert fit0["grip"] == Grip(2e-4, 0.003) and fit0["skew_samples"] == -2
    assert np.array_equal(fit0["onsets"], ons) and fit0["moves"][3] == Movement(60, 195, 70, 90, -1)
    longest = max(float(tr.time_s[-1]) - o for tr, o in zip(first, ons, strict=True))
    assert longest < 1.0 and fit0["horizon_s"] == longest  # the default 1 s, cut to the data
    assert fit0["cutoff_hz"] is None and fit0["detect"] is True and fit0["window"] == 0
    assert fit0["origin_window_s"] == (0.0, 0.5) and fit0["refine_iterations"] == 15
    assert fit0["refine_max_shift_s"] == 0.03
    # then searched again at that fit's onsets and origins; the model changed, so fitted again
    again = steps.searches[2]
    assert np.array_equal(again["onsets"], ons + 1e-3) and again["grip"] is None
    assert np.array_equal(again["origins"], np.full(4, 0.01)) and again["window"] == (0.0, 0.5)
    assert len(steps.fits) == 2 and np.array_equal(steps.fits[1]["onsets"], ons + 1e-3)
    assert steps.fits[1]["grip"] == Grip(3e-4, 0.004) and steps.fits[1]["skew_samples"] == 2
    assert est.grip == Grip(3e-4, 0.004) and est.skew_samples == 2 and est.cutoff_hz == 14.0
    assert est.grip_estimate is not None and est.grip_estimate.residual_rms_n == 0.1


def test_the_ensemble_keeps_the_alignment_whose_model_explains_the_force_better(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    same = (Grip(1e-4, 0.002), 1)
    steps = _Steps(
        monkeypatch, residuals=(0.2, 0.5, 0.1), models=[same, (Grip(2e-4, 0.003), -2), same]
    )
    est = identify_ensemble(_records())
    assert steps.fits[0]["grip"] == Grip(1e-4, 0.002) and steps.fits[0]["skew_samples"] == 1
    assert len(steps.fits) == 1  # the second search found the same model: no second fit
    assert est.grip == Grip(1e-4, 0.002) and est.cutoff_hz == 7.0


def test_the_ensemble_passes_what_it_is_given(monkeypatch: pytest.MonkeyPatch) -> None:
    steps = _Steps(monkeypatch)
    recs = _records(4, clock_s=0.0)
    given = Grip(5e-4, 0.001)
    est = identify_ensemble(recs, onset_s=0.05, cutoff_hz=9.0, horizon_s=0.1, window=3,
                            origin_window_s=(0.01, 0.3), refine_iterations=2,
                            refine_max_shift_s=0.004, grip=given)  # fmt: skip
    # each record one movement at the onset given: one alignment, no kinematic onsets
    assert steps.kinematic == [] and len(steps.searches) == 2
    s = steps.searches[0]
    assert s["grip"] is given and s["window"] == (0.01, 0.3) and len(s["trials"]) == 4
    assert np.array_equal(s["trials"][3].force_n, recs[3].force_n)
    assert np.array_equal(s["onsets"], np.full(4, 0.05))
    fit0 = steps.fits[0]
    assert fit0["grip"] is given and fit0["skew_samples"] == 1  # the given grip, the found skew
    assert fit0["cutoff_hz"] == 9.0 and fit0["detect"] is False and fit0["horizon_s"] == 0.1
    assert fit0["window"] == 3 and fit0["origin_window_s"] == (0.01, 0.3)
    assert fit0["refine_iterations"] == 2 and fit0["refine_max_shift_s"] == 0.004
    assert steps.searches[1]["grip"] is given
    assert steps.fits[1]["grip"] is given and steps.fits[1]["skew_samples"] == -2
    assert est.grip is given and est.skew_samples == -2
    # with the skew given as well nothing is searched
    steps2 = _Steps(monkeypatch)
    est = identify_ensemble(recs, onset_s=0.05, grip=given, skew_samples=-1)
    assert steps2.searches == [] and len(steps2.fits) == 1 and est.grip_estimate is None
    assert steps2.fits[0]["grip"] is given and steps2.fits[0]["skew_samples"] == -1
    # with the skew alone given, only that skew is searched
    steps3 = _Steps(monkeypatch)
    identify_ensemble(recs, onset_s=0.05, skew_samples=2)
    assert steps3.searches[0]["skews"] == (2,) and steps3.searches[0]["grip"] is None


def test_the_ensemble_needs_four_movements_word_for_word(monkeypatch: pytest.MonkeyPatch) -> None:
    steps = _Steps(monkeypatch)
    with pytest.raises(IdentificationError) as e:
        identify_ensemble(_records(3, clock_s=0.0), onset_s=0.05)
    assert str(e.value) == (
        "the ensemble needs at least 4 movements in all, got 3: give more records, or identify "
        "this one with --method batch or a recursive method (ff, kf)"
    )
    identify_ensemble(_records(4, clock_s=0.0), onset_s=0.05)  # four are enough
    assert len(steps.fits) >= 1


class _PassSteps:
    """Recorders for the steps of one fitting pass (``pipeline._fit_pass``)."""

    def __init__(self, monkeypatch, shifts_s=(0.002, 0.001)):  # type: ignore[no-untyped-def]
        import coopcarry.identification.pipeline as pl
        from coopcarry.identification.bandwidth import CutoffChoice
        from coopcarry.identification.segmentation import OnsetEstimate

        self.log: list[tuple] = []
        self.shifts = list(shifts_s)  # each refinement round moves every onset by this

        def choose(trials, ons):  # type: ignore[no-untyped-def]
            self.log.append(("choose", list(trials), np.array(ons)))
            return CutoffChoice(45.0, np.array([45.0]), np.zeros(1))

        def estimates(tr, moves, *, cutoff_hz):  # type: ignore[no-untyped-def]
            self.log.append(("detect", tr, moves, cutoff_hz))
            on = float(tr.time_s[40 + len([e for e in self.log if e[0] == "detect"])])
            return [OnsetEstimate(on, on - 0.004, on + 0.006)]

        def align(trials, *, onsets_s, cutoff_hz, horizon_s):  # type: ignore[no-untyped-def]
            self.log.append(("align", list(trials), np.array(onsets_s), cutoff_hz, horizon_s))
            return ("aligned", len(self.log))

        def origins(aligned, *, fit_window_s, window):  # type: ignore[no-untyped-def]
            self.log.append(("fit", aligned, fit_window_s, window))
            return ("fit", aligned)

        def filtered(tr, cutoff_hz):  # type: ignore[no-untyped-def]
            return ("filtered", tr, cutoff_hz)

        def refine(trials, ons, fit, *, cutoff_hz, max_shift_s, fit_window_s, filtered):  # type: ignore[no-untyped-def]
            self.log.append(("refine", np.array(ons), fit, cutoff_hz, max_shift_s, fit_window_s,
                             filtered))  # fmt: skip
            return np.asarray(ons) + (self.shifts.pop(0) if self.shifts else 0.0)

        for name, f in (("choose_cutoff", choose), ("movement_onset_estimates", estimates),
                        ("align_trials", align), ("ensemble_with_origins", origins),
                        ("filtered_signals", filtered), ("refine_onsets", refine)):  # fmt: skip
            monkeypatch.setattr(pl, name, f)

    def steps(self, kind: str) -> list[tuple]:
        return [e for e in self.log if e[0] == kind]


def _pass_inputs():  # type: ignore[no-untyped-def]
    t = np.arange(300) * T
    raw = [Trial(t + r, 0.01 * np.sin(t + r), np.cos(3 * t + r)) for r in range(3)]
    moves = [Movement(5 * r, 300 + 5 * r, 20 + 5 * r, 250, 1 - 2 * (r % 2)) for r in range(3)]
    return raw, moves, np.array([0.05, 1.05, 2.05])


def test_a_fitting_pass_corrects_detects_fits_and_re_aligns_with_what_it_is_given(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    from coopcarry.identification.pipeline import _fit_pass
    from coopcarry.identification.skew import deskewed

    steps = _PassSteps(monkeypatch)
    raw, moves, ons = _pass_inputs()
    grip = Grip(1e-4, 0.003)
    p = _fit_pass(raw, moves, ons, grip=grip, skew_samples=2, cutoff_hz=None, detect=True,
                  horizon_s=0.2, window=3, origin_window_s=(0.01, 0.4), refine_iterations=5,
                  refine_max_shift_s=0.007)  # fmt: skip
    # the pass works on the arm behind the grip, with the force channel re-timed
    ((_, trials, at),) = steps.steps("choose")
    assert np.array_equal(at, ons) and len(trials) == 3
    for tr, r in zip(trials, raw, strict=True):
        want = arm_trial(deskewed(r, 2), grip)
        assert np.array_equal(tr.position_m, want.position_m)
        assert np.array_equal(tr.force_n, want.force_n)
    assert p.cutoff_hz == 45.0 and p.cutoff_choice is not None
    # detection on each whole trial (2 samples shorter: re-timed) as one movement, its indices
    # relative to the segment
    det = steps.steps("detect")
    assert [d[1] for d in det] == trials
    assert [d[2] for d in det] == [[Movement(0, 298, 20, 250 - 5 * r, 1 - 2 * (r % 2))]
                                   for r in range(3)]  # fmt: skip
    assert {d[3] for d in det} == {45.0}  # the chosen cutoff, above the detector's 30 Hz
    detected = np.array([trials[i].time_s[41 + i] for i in range(3)])
    assert np.array_equal(p.detected_onsets_s, detected)
    # aligned and fitted at the detections, then refined until no onset moves (two rounds
    # moved them by 2 ms and 1 ms; the third left them), re-aligned and re-fitted each time
    al = steps.steps("align")
    assert len(al) == 3 and all(a[1] == trials and a[3] == 45.0 and a[4] == 0.2 for a in al)
    np.testing.assert_array_equal(al[0][2], detected)
    np.testing.assert_allclose(al[2][2], detected + 0.003, rtol=0, atol=1e-15)
    fits = steps.steps("fit")
    assert len(fits) == 3 and all(f[2] == (0.01, 0.4) and f[3] == 3 for f in fits)
    ref = steps.steps("refine")
    assert len(ref) == 3
    for r, f in zip(ref, fits, strict=True):
        assert r[2] == ("fit", f[1]) and r[3] == 45.0 and r[4] == 0.007 and r[5] == (0.01, 0.4)
        assert r[6] == [("filtered", tr, 45.0) for tr in trials]  # filtered once, reused
    assert p.fit == ("fit", fits[2][1]) and p.aligned == fits[2][1] == ("aligned", 11)  # the last
    np.testing.assert_allclose(p.onsets_s, detected + 0.003, rtol=0, atol=1e-15)
    # every detection moved by the same 3 ms: no spread about the alignment, so each interval
    # is the detector's own (-4, +6 ms) about the re-aligned onset, widened by half a sample
    want = p.onsets_s[:, None] + np.array([-0.004 - 0.5 * T, 0.006 + 0.5 * T])
    np.testing.assert_allclose(p.onset_interval_s, want, rtol=0, atol=1e-12)


def test_a_fitting_pass_with_a_cutoff_and_no_detection_fits_once(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    from coopcarry.identification.pipeline import _fit_pass

    raw, moves, ons = _pass_inputs()
    for cutoff, det_cut in ((12.0, 30.0), (45.5, 45.5)):
        steps = _PassSteps(monkeypatch)
        p = _fit_pass(raw, moves, ons, grip=RIGID, skew_samples=0, cutoff_hz=cutoff, detect=True,
                      horizon_s=0.2, window=0, origin_window_s=(0.0, 0.5), refine_iterations=0,
                      refine_max_shift_s=0.03)  # fmt: skip
        assert steps.steps("choose") == [] and p.cutoff_choice is None and p.cutoff_hz == cutoff
        assert {d[3] for d in steps.steps("detect")} == {det_cut}  # the detector's 30 Hz at least
        assert steps.steps("refine") == [] and len(steps.steps("fit")) == 1
    steps = _PassSteps(monkeypatch)
    p = _fit_pass(raw, moves, ons, grip=RIGID, skew_samples=0, cutoff_hz=12.0, detect=False,
                  horizon_s=0.2, window=0, origin_window_s=(0.0, 0.5), refine_iterations=4,
                  refine_max_shift_s=0.03)  # fmt: skip
    assert steps.steps("detect") == [] and steps.steps("refine") == []
    np.testing.assert_array_equal(steps.steps("align")[0][2], ons)
    assert p.detected_onsets_s is None and p.onset_interval_s is None
    assert steps.steps("align")[0][1][0].force_n is raw[0].force_n  # rigid, unskewed: as given
