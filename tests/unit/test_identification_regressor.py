"""Regressors, the ARX <-> physical conversion and batch least squares."""

from __future__ import annotations

import numpy as np
import pytest

from coopcarry.identification import (
    IdentificationError,
    arx_to_physical,
    arx_to_physical_matrix,
    batch_least_squares,
    central_derivatives,
    paper_regressor,
    physical_regressor,
    physical_to_arx,
)

T = 1e-3
MCK = np.array([1.2, 25.0, 300.0])


def test_conversion_round_trip_and_matrix() -> None:
    rng = np.random.default_rng(3)
    p = rng.uniform([0.1, 1.0, 10.0], [3.0, 100.0, 800.0], size=(50, 3))
    for T_ in (1e-3, 1e-2):
        a = physical_to_arx(p, sample_time_s=T_)
        np.testing.assert_allclose(arx_to_physical(a, sample_time_s=T_), p, rtol=1e-9)
        np.testing.assert_allclose(a @ arx_to_physical_matrix(T_).T, p, rtol=1e-9)
    # eq. 11 coefficients written out
    m, c, k = MCK
    np.testing.assert_allclose(
        physical_to_arx(MCK, sample_time_s=T),
        [(m + c * T + k * T**2) / T**2, -(2 * m + c * T) / T**2, m / T**2],
    )


def smooth_position(n: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    t = np.arange(n) * T
    x = 0.15 * (1 - np.cos(2 * np.pi * 0.7 * t)) / 2
    for f in rng.uniform(2, 15, 4):
        x += 1e-3 * np.sin(2 * np.pi * f * t + rng.uniform(0, 2 * np.pi))
    return x - x[0]


def test_eq10_backward_differences_reproduce_arx_and_batch_recovers_exactly() -> None:
    n = 3000
    t = np.arange(n) * T
    x = smooth_position(n)
    xd = np.full(n, np.nan)
    xdd = np.full(n, np.nan)
    xd[1:] = np.diff(x) / T
    xdd[2:] = (x[2:] - 2 * x[1:-1] + x[:-2]) / T**2
    f = MCK[0] * xdd + MCK[1] * xd + MCK[2] * x  # eq. 10 with backward differences
    reg = paper_regressor(time_s=t, position_m=x, force_n=f)
    assert np.isnan(reg.phi[:2]).all() and reg.valid[2:].all()
    a = physical_to_arx(MCK, sample_time_s=T)
    np.testing.assert_allclose(reg.phi[2:] @ a, f[2:], rtol=1e-9, atol=1e-9 * np.nanmax(np.abs(f)))
    res = batch_least_squares(reg.phi, reg.y)
    np.testing.assert_allclose(arx_to_physical(res.theta, sample_time_s=T), MCK, rtol=1e-8)
    assert res.cond_raw > 1e5  # the paper's regressor is badly conditioned at 1 kHz
    assert res.n_rows == n - 2


def test_physical_form_recovers_analytic_truth() -> None:
    # Minimum jerk (0.15 m, 1 s) plus a small multisine, all analytic; force from eq. 9.
    n = 1501
    t = np.arange(n) * T
    s = np.clip(t, 0, 1.0)
    x = 0.15 * (10 * s**3 - 15 * s**4 + 6 * s**5)
    v = np.where(t <= 1, 0.15 * (30 * s**2 - 60 * s**3 + 30 * s**4), 0)
    a = np.where(t <= 1, 0.15 * (60 * s - 180 * s**2 + 120 * s**3), 0)
    for amp, fr, ph in ((1e-3, 3.1, 0.3), (7e-4, 7.7, 1.1), (5e-4, 12.9, 2.0)):
        w = 2 * np.pi * fr
        x = x + amp * (np.sin(w * t + ph) - np.sin(ph))
        v = v + amp * w * np.cos(w * t + ph)
        a = a - amp * w**2 * np.sin(w * t + ph)
    f = MCK[0] * a + MCK[1] * v + MCK[2] * x
    reg = physical_regressor(time_s=t, position_m=x, force_n=f)
    res = batch_least_squares(reg.phi, reg.y)
    # Central differences are O(T^2), plus local errors at the jerk steps of minimum jerk at
    # t = 0 and 1 s: measured relative error 4.6e-4 on m, 5e-5 on c; tolerance 1e-3.
    np.testing.assert_allclose(res.theta, MCK, rtol=1e-3)
    # With the default same filter on both sides (30 Hz), still within 0.5 %.
    regf = physical_regressor(time_s=t, position_m=x, force_n=f, cutoff_hz=30.0)
    np.testing.assert_allclose(batch_least_squares(regf.phi, regf.y).theta, MCK, rtol=5e-3)
    # Decimation by 5 (200 Hz, filter 30 Hz below the new Nyquist): the O(T^2) error of the
    # second difference at 5 ms is 1.4 % for the 12.9 Hz component; measured 1.1 % on m.
    regd = physical_regressor(time_s=t, position_m=x, force_n=f, cutoff_hz=30.0, decimation=5)
    assert regd.sample_time_s == pytest.approx(5 * T)
    np.testing.assert_allclose(batch_least_squares(regd.phi, regd.y).theta, MCK, rtol=2e-2)


def test_batch_covariance_and_conditioning() -> None:
    rng = np.random.default_rng(1)
    phi = rng.normal(size=(500, 3)) * [10.0, 1.0, 0.01]
    y = phi @ MCK + 0.1 * rng.standard_normal(500)
    res = batch_least_squares(phi, y)
    r = y - phi @ res.theta
    sigma2 = r @ r / (500 - 3)
    np.testing.assert_allclose(res.covariance, sigma2 * np.linalg.inv(phi.T @ phi), rtol=1e-8)
    assert res.cond_raw == pytest.approx(np.linalg.cond(phi))
    scaled = phi / np.linalg.norm(phi, axis=0)
    assert res.cond_scaled == pytest.approx(np.linalg.cond(scaled))
    assert res.cond_scaled < res.cond_raw / 100
    assert res.residual_rms == pytest.approx(np.sqrt(np.mean(r**2)))


def test_bad_input_raises() -> None:
    t = np.arange(10) * T
    with pytest.raises(IdentificationError, match="equal length"):
        paper_regressor(time_s=t, position_m=np.zeros(9), force_n=np.zeros(10))
    with pytest.raises(IdentificationError, match="uniformly"):
        physical_regressor(time_s=t**2, position_m=t, force_n=t)
    with pytest.raises(IdentificationError, match="at least"):
        paper_regressor(time_s=t[:2], position_m=t[:2], force_n=t[:2])
    with pytest.raises(IdentificationError, match="Nyquist"):
        central_derivatives(np.zeros(100), sample_time_s=T, cutoff_hz=600.0)
    with pytest.raises(IdentificationError, match="too short"):
        central_derivatives(np.zeros(10), sample_time_s=T, cutoff_hz=30.0)
    with pytest.raises(IdentificationError, match="aliases"):
        physical_regressor(
            time_s=np.arange(200) * T,
            position_m=np.zeros(200),
            force_n=np.zeros(200),
            cutoff_hz=100.0,
            decimation=10,
        )
    with pytest.raises(IdentificationError, match="rows"):
        batch_least_squares(np.ones((3, 3)), np.ones(3))
    with pytest.raises(IdentificationError, match="rank"):
        batch_least_squares(np.ones((10, 3)), np.ones(10))


def _rows_written_out(t, x, f, *, origin, cutoff, order, filter_force, d):  # type: ignore[no-untyped-def]
    """physical_regressor's rows by hand: scipy's Butterworth, decimation, differences."""
    import scipy.signal

    x = x - (x[0] if origin is None else origin)
    if cutoff is not None:
        sos = scipy.signal.butter(order, cutoff, fs=1 / T, output="sos")
        x = scipy.signal.sosfiltfilt(sos, x)
        f = scipy.signal.sosfiltfilt(sos, f) if filter_force else f
    x, f, h = x[::d], f[::d], T * d
    rows = np.full((x.size, 3), np.nan)
    for i in range(1, x.size - 1):
        rows[i] = [(x[i + 1] - 2 * x[i] + x[i - 1]) / h**2, (x[i + 1] - x[i - 1]) / (2 * h), x[i]]
    return rows, f


def test_the_regressors_rows_written_out() -> None:
    rng = np.random.default_rng(7)
    n = 600
    t = 3.0 + np.arange(n) * T
    x = 0.2 + smooth_position(n, seed=2) + 1e-5 * rng.standard_normal(n)
    f = rng.normal(0.0, 2.0, n)
    cases = [
        dict(origin=None, cutoff=None, order=4, filter_force=True, d=1),
        dict(origin=0.17, cutoff=25.0, order=2, filter_force=True, d=1),
        dict(origin=None, cutoff=40.0, order=4, filter_force=False, d=3),
        dict(origin=-0.1, cutoff=60.0, order=6, filter_force=True, d=2),
    ]
    for kw in cases:
        reg = physical_regressor(time_s=t, position_m=x, force_n=f, origin_m=kw["origin"],
                                 cutoff_hz=kw["cutoff"], filter_order=kw["order"],
                                 filter_force=kw["filter_force"], decimation=kw["d"])  # fmt: skip
        rows, y = _rows_written_out(t, x, f, **kw)
        np.testing.assert_allclose(reg.phi, rows, rtol=1e-9, atol=1e-7)
        np.testing.assert_allclose(reg.y, y, rtol=1e-12, atol=1e-12)
        np.testing.assert_array_equal(reg.time_s, t[:: kw["d"]])
        assert reg.form == "physical" and reg.sample_time_s == pytest.approx(T * kw["d"])
        assert np.isnan(reg.phi[[0, -1]]).all() and reg.valid[1:-1].all()
    # By default the force is filtered with the position (order 4).
    reg = physical_regressor(time_s=t, position_m=x, force_n=f, cutoff_hz=30.0)
    rows, y = _rows_written_out(t, x, f, origin=None, cutoff=30.0, order=4, filter_force=True,
                                d=1)  # fmt: skip
    np.testing.assert_allclose(reg.phi, rows, rtol=1e-9, atol=1e-7)
    np.testing.assert_allclose(reg.y, y, rtol=1e-12, atol=1e-12)
    # The paper's rows: [x(t), x(t-1), x(t-2)] of the decimated position minus the origin.
    for origin, d in ((None, 1), (0.25, 2), (None, 3)):
        reg = paper_regressor(time_s=t, position_m=x, force_n=f, origin_m=origin, decimation=d)
        xs = (x - (x[0] if origin is None else origin))[::d]
        want = np.full((xs.size, 3), np.nan)
        for i in range(2, xs.size):
            want[i] = [xs[i], xs[i - 1], xs[i - 2]]
        np.testing.assert_array_equal(reg.phi, want)
        np.testing.assert_array_equal(reg.y, f[::d])
        np.testing.assert_array_equal(reg.time_s, t[::d])
        assert reg.form == "paper" and reg.sample_time_s == pytest.approx(T * d)


def test_the_regressors_need_three_rows_after_decimation_and_no_aliasing() -> None:
    for d in (1, 2, 4):
        for build in (paper_regressor, physical_regressor):
            m = 3 * d
            t = np.arange(m) * T
            build(time_s=t, position_m=t, force_n=t, decimation=d)  # three rows: accepted
            with pytest.raises(
                IdentificationError, match=rf"need at least {m} samples, got {m - 1}"
            ):
                build(time_s=t[:-1], position_m=t[:-1], force_n=t[:-1], decimation=d)
    t = np.arange(400) * T
    z = np.zeros(400)
    # At decimation 2 the Nyquist frequency is 250 Hz: 249 Hz is accepted, 250 Hz refused.
    physical_regressor(time_s=t, position_m=z, force_n=z, cutoff_hz=249.0, decimation=2)
    with pytest.raises(IdentificationError) as e:
        physical_regressor(time_s=t, position_m=z, force_n=z, cutoff_hz=250.0, decimation=2)
    assert str(e.value) == ("cutoff_hz=250.0 aliases after decimation by 2: must be below 250 Hz")
    # Without decimation the filter's own rule applies (below the 500 Hz Nyquist frequency).
    physical_regressor(time_s=t, position_m=z, force_n=z, cutoff_hz=300.0, decimation=1)
    with pytest.raises(IdentificationError, match=r"must be in \(0, 500\) Hz \(Nyquist\)"):
        physical_regressor(time_s=t, position_m=z, force_n=z, cutoff_hz=600.0, decimation=1)


@pytest.mark.parametrize("shape", [(40,), (2000,), (2000, 3), (600, 7)])
@pytest.mark.parametrize("order", [1, 2, 4, 5])
def test_lowpass_is_scipys_sosfiltfilt_bit_for_bit(shape: tuple[int, ...], order: int) -> None:
    """The low-pass repeats ``scipy.signal.sosfiltfilt``'s steps with the design and its
    initial state cached: the same numbers as scipy itself, for odd and even orders (an odd
    order has a first-order section, which changes the padding), 1-D and column stacks; a
    padding, an initial state or a reversal off by one sample would differ."""
    import scipy.signal

    from coopcarry.identification.regressor import lowpass

    rng = np.random.default_rng(order)
    x = rng.standard_normal(shape).cumsum(axis=0)
    for cutoff_hz in (2.0, 30.0, 400.0):
        sos = scipy.signal.butter(order, cutoff_hz, btype="low", fs=1000.0, output="sos")
        want = scipy.signal.sosfiltfilt(sos, x, axis=0)
        got = lowpass(x, sample_time_s=1e-3, cutoff_hz=cutoff_hz, order=order)
        np.testing.assert_array_equal(got, want)
        assert got.shape == x.shape
