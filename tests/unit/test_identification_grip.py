"""Grip compliance, channel skew and the cross-validated cutoff, checked against closed forms."""

from __future__ import annotations

import numpy as np
import pytest

from coopcarry.identification import Trial
from coopcarry.identification.bandwidth import candidate_cutoffs, choose_cutoff
from coopcarry.identification.grip import RIGID, Grip, _Pencil, arm_trial, lagged_force
from coopcarry.identification.origin import per_time_residual
from coopcarry.identification.skew import deskewed


def test_lagged_force_is_the_first_order_lag_of_the_force() -> None:
    """tau y' + y = sin(w t), y(0) = 0: y = (sin wt - w tau cos wt + w tau e^(-t/tau)) /
    (1 + w^2 tau^2)."""
    T, tau, w = 1e-3, 0.005, 2 * np.pi * 5.0
    t = np.arange(2000) * T
    y = lagged_force(np.sin(w * t), sample_time_s=T, time_constant_s=tau)
    exact = (np.sin(w * t) - w * tau * np.cos(w * t) + w * tau * np.exp(-t / tau)) / (
        1 + (w * tau) ** 2
    )
    # Tustin's error is second order: (w T)^2 / 12 relative, plus the start transient.
    assert np.max(np.abs(y[50:] - exact[50:])) < 2e-4
    assert np.array_equal(lagged_force(np.sin(w * t), sample_time_s=T, time_constant_s=0.0),
                          np.sin(w * t))  # fmt: skip


def test_arm_trial_recovers_the_arm_position_behind_a_spring_grip() -> None:
    """A massless spring grip of 5 kN/m: the handle is ahead of the arm by f / k_g; the
    correction gives the arm's own position back exactly (a sign error doubles the gap)."""
    T = 1e-3
    t = np.arange(1500) * T
    x_arm = 0.1 * np.sin(2 * np.pi * 1.3 * t) + 0.002 * np.sin(2 * np.pi * 17 * t)
    f = 1.2 * np.gradient(np.gradient(x_arm, T), T) + 20 * np.gradient(x_arm, T) + 300 * x_arm
    kg = 5000.0
    handle = Trial(t, x_arm + f / kg, f)
    got = arm_trial(handle, Grip(1.0 / kg, 0.0))
    assert np.max(np.abs(got.position_m - x_arm)) < 1e-12
    assert arm_trial(handle, RIGID) is handle
    assert Grip(1.0 / kg, 0.004).damping_nspm == pytest.approx(20.0)


def test_the_compliance_pencil_is_the_per_time_least_squares_residual() -> None:
    rng = np.random.default_rng(3)
    h = tuple(rng.standard_normal((12, 40)) for _ in range(3))
    y = tuple(rng.standard_normal((12, 40)) for _ in range(3))
    F = rng.standard_normal((12, 40))
    F[2, 5] = np.nan  # skipped rows
    pencil = _Pencil(h, y, F)
    for kappa in (0.0, 1e-4, 0.3, 2.0):
        rows = tuple(a - kappa * b for a, b in zip(h, y, strict=True))
        direct, _ = per_time_residual(*rows, F)
        assert pencil.rss(kappa) == pytest.approx(direct, rel=1e-9)


@pytest.mark.parametrize("skew", [2, -3])
def test_deskewed_pairs_position_i_with_force_i_plus_skew(skew: int) -> None:
    t = np.arange(100) * 1e-3
    tr = Trial(t, np.arange(100.0), 1000.0 + np.arange(100.0))
    out = deskewed(tr, skew)
    assert np.array_equal(out.force_n - 1000.0 - out.position_m, np.full(100 - abs(skew), skew))
    assert np.array_equal(out.time_s, tr.time_s[np.isin(tr.position_m, out.position_m)])


def test_candidate_cutoffs_stay_well_below_nyquist() -> None:
    assert candidate_cutoffs(1e-3).max() <= 150.0
    assert candidate_cutoffs(1e-2).max() <= 15.0


def test_the_cutoff_choice_rejects_noise_beyond_the_signal() -> None:
    """Without any force content above a few Hz, and a noisy encoder, a high cutoff only adds
    noise: the cross-validation picks a low one."""
    rng = np.random.default_rng(0)
    T = 1e-3
    trials, onsets = [], []
    for i in range(12):
        t = np.arange(1200) * T
        on = 0.3 + 0.001 * i
        u = np.clip((t - on) / (0.5 + 0.05 * i), 0.0, 1.0)
        x = (0.1 + 0.01 * i) * (10 * u**3 - 15 * u**4 + 6 * u**5)
        x = x + 0.002 * np.sin(2 * np.pi * (1.5 + 0.2 * i) * t + i)  # slow perturbation
        f = 150.0 * x + 0.05 * rng.standard_normal(t.size)
        xq = np.round(x / 1e-5) * 1e-5  # 10 um encoder
        trials.append(Trial(t, xq, f))
        onsets.append(on)
    choice = choose_cutoff(trials, np.array(onsets))
    assert choice.cutoff_hz <= 16.0, choice
