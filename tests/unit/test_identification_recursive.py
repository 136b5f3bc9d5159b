"""Recursive estimators against straightforward implementations of the rarx equations."""

from __future__ import annotations

import numpy as np
import pytest

from coopcarry.identification import (
    ESTIMATORS,
    ForgettingFactor,
    IdentificationError,
    KalmanFilter,
    NormalisedGradient,
    UnnormalisedGradient,
    make_estimator,
)

EPS = np.finfo(float).eps


def reference(
    kind: str, tune: float, phi: np.ndarray, y: np.ndarray, p0: float, symmetrise: bool = True
) -> np.ndarray:
    """Textbook loop: eps = y - phi^T theta, theta += K eps, with the variant's K and P.

    ``symmetrise`` replaces P by (P + P^T)/2 after each step: without it the antisymmetric
    round-off of the ff update grows like lam**-t and swamps the comparison after ~500
    samples (measured), whichever implementation is right.
    """
    n = phi.shape[1]
    theta = np.zeros(n)
    P = p0 * np.eye(n)
    out = np.empty_like(phi)
    for t in range(phi.shape[0]):
        f = phi[t]
        if np.isfinite(f).all() and np.isfinite(y[t]):
            e = y[t] - f @ theta
            if kind == "ff":
                K = P @ f / (tune + f @ P @ f)
                P = (P - np.outer(K, f) @ P) / tune
            elif kind == "kf":
                K = P @ f / (1.0 + f @ P @ f)
                P = P - np.outer(K, f) @ P + tune * np.eye(n)
            elif kind == "ng":
                K = tune * f / (EPS + f @ f)
            else:
                K = tune * f
            theta = theta + K * e
            if symmetrise:
                P = 0.5 * (P + P.T)
        out[t] = theta
    return out


TUNING = {"ff": 0.98, "kf": 1e-2, "ng": 0.5, "ug": 1e-2}


def random_data(n: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    phi = rng.normal(size=(2000, n)) * np.geomspace(3.0, 0.3, n)
    y = phi @ rng.normal(size=n) * 10 + 0.1 * rng.standard_normal(2000)
    phi[[5, 77, 1500]] = np.nan  # skipped rows
    y[900] = np.nan
    return phi, y


@pytest.mark.parametrize("kind", ["ff", "kf", "ng", "ug"])
@pytest.mark.parametrize("n", [3, 5])
def test_run_matches_reference_equations(kind: str, n: int) -> None:
    phi, y = random_data(n, seed=n)
    expected = reference(kind, TUNING[kind], phi, y, p0=1e4)
    est = ESTIMATORS[kind](TUNING[kind], theta0=np.zeros(n), p0=1e4)
    got = est.run(phi, y).theta
    scale = np.max(np.abs(expected))
    assert np.max(np.abs(got - expected)) <= 1e-9 * scale
    assert not np.allclose(expected[0], expected[-1])  # the data did move the estimate


@pytest.mark.parametrize("kind", ["ff", "kf"])
def test_short_run_matches_unsymmetrised_textbook_form(kind: str) -> None:
    phi, y = random_data(3)
    expected = reference(kind, TUNING[kind], phi[:300], y[:300], p0=1e4, symmetrise=False)
    got = ESTIMATORS[kind](TUNING[kind]).run(phi[:300], y[:300]).theta
    assert np.max(np.abs(got - expected)) <= 1e-9 * np.max(np.abs(expected))


@pytest.mark.parametrize("kind", ["ff", "kf", "ng", "ug"])
def test_update_loop_equals_run(kind: str) -> None:
    phi, y = random_data(3)
    a = ESTIMATORS[kind](TUNING[kind])
    b = ESTIMATORS[kind](TUNING[kind])
    hist = np.array([a.update(phi[i], y[i]) for i in range(len(y))])
    np.testing.assert_array_equal(hist, b.run(phi, y).theta)


def test_nan_rows_keep_estimate_and_covariance() -> None:
    phi, y = random_data(3)
    res = ForgettingFactor().run(phi, y)
    np.testing.assert_array_equal(res.theta[5], res.theta[4])
    assert res.trace_p[5] == res.trace_p[4]
    assert not res.valid[5] and res.valid[4]


def test_trace_p_matches_reference_covariance() -> None:
    phi, y = random_data(3)
    est = KalmanFilter(1e-2)
    res = est.run(phi[:50], y[:50])
    P = 1e4 * np.eye(3)
    for f in phi[:50]:
        if np.isfinite(f).all():
            K = P @ f / (1 + f @ P @ f)
            P = P - np.outer(K, f) @ P + 1e-2 * np.eye(3)
    assert res.trace_p[-1] == pytest.approx(np.trace(P), rel=1e-9)
    assert est.P is not None
    np.testing.assert_allclose(est.P, P, rtol=1e-9, atol=1e-12)
    assert np.isnan(NormalisedGradient().run(phi[:5], y[:5]).trace_p).all()


def test_cond_info_is_condition_of_weighted_information_matrix() -> None:
    phi, y = random_data(3)
    lam = 0.98
    res = ForgettingFactor(lam).run(phi, y)
    R = np.zeros((3, 3))
    for t in range(200):
        if np.isfinite(phi[t]).all() and np.isfinite(y[t]):
            R = lam * R + np.outer(phi[t], phi[t])
    assert res.cond_info[199] == pytest.approx(np.linalg.cond(R), rel=1e-8)
    d = np.sqrt(np.diag(R))
    assert res.cond_info_scaled[199] == pytest.approx(np.linalg.cond(R / np.outer(d, d)), rel=1e-8)
    assert np.isinf(res.cond_info[:2]).all()  # fewer than 3 rows: singular
    ug = UnnormalisedGradient().run(phi[:200], y[:200])  # no forgetting for gradient variants
    R1 = sum(np.outer(f, f) for f in phi[:200] if np.isfinite(f).all())
    assert ug.cond_info[-1] == pytest.approx(np.linalg.cond(R1), rel=1e-8)


def test_registry_and_errors() -> None:
    assert set(ESTIMATORS) == {"ff", "kf", "ng", "ug"}
    assert isinstance(make_estimator("ff", 0.99), ForgettingFactor)
    with pytest.raises(IdentificationError, match="valid: ff, kf, ng, ug"):
        make_estimator("rls")
    with pytest.raises(IdentificationError, match="lam"):
        ForgettingFactor(1.5)
    with pytest.raises(IdentificationError, match="symmetric"):
        ForgettingFactor(p0=np.array([[1.0, 2.0, 0], [0, 1, 0], [0, 0, 1]]))
    with pytest.raises(IdentificationError, match="shape"):
        ForgettingFactor().run(np.zeros((4, 2)), np.zeros(4))
    assert issubclass(IdentificationError, ValueError)


@pytest.mark.parametrize("kind", ["ff", "kf", "ng", "ug"])
@pytest.mark.parametrize("n", [3, 5])
def test_update_sample_by_sample_matches_the_reference(kind: str, n: int) -> None:
    phi, y = random_data(n, seed=10 + n)
    phi[40, 1] = np.nan  # one non-finite entry skips the sample too
    phi[41, n - 1] = np.inf
    y[42] = -np.inf
    expected = reference(kind, TUNING[kind], phi[:400], y[:400], p0=1e4)
    est = ESTIMATORS[kind](TUNING[kind], theta0=np.zeros(n), p0=1e4)
    got = np.array([est.update(list(phi[i]), float(y[i])) for i in range(400)])
    assert np.max(np.abs(got - expected)) <= 1e-9 * np.max(np.abs(expected))
    for i in (40, 41, 42):
        np.testing.assert_array_equal(got[i], got[39])
    assert got.dtype == np.float64 and got.shape == (400, n)
    # The estimate returned is a copy: changing it does not change the estimator.
    out = est.update(phi[400], y[400])
    out[:] = 99.0
    assert not np.any(est.theta == 99.0)
    if n != 3:  # (three parameters take the fast path of three floats)
        with pytest.raises(
            IdentificationError, match=rf"must have shape \({n},\), got \({n + 1},\)"
        ):
            est.update(np.ones(n + 1), 1.0)


def test_the_defaults_bounds_and_initial_covariance_of_each_estimator() -> None:
    """Defaults are the documented tunings (pipeline.DEFAULT_TUNING); each bound admits its
    edge; an initial covariance given as a full symmetric matrix is the one the filter starts
    from, element by element."""
    from coopcarry.identification.pipeline import DEFAULT_TUNING

    assert ForgettingFactor().lam == DEFAULT_TUNING["ff"] == 0.98
    assert KalmanFilter().drift == DEFAULT_TUNING["kf"] == 1e-2
    assert NormalisedGradient().gain == DEFAULT_TUNING["ng"] == 0.5
    assert UnnormalisedGradient().gain == DEFAULT_TUNING["ug"] == 1e-2
    assert ForgettingFactor(1.0).lam == 1.0 and KalmanFilter(0.0).drift == 0.0
    above = 1.0 + 1e-12
    for make, bad, msg in ((ForgettingFactor, 0.0, "lam must be in (0, 1], got 0.0"),
                           (ForgettingFactor, above, f"lam must be in (0, 1], got {above}"),
                           (UnnormalisedGradient, 0.0, "gain must be > 0, got 0.0"),
                           (NormalisedGradient, -0.0, "gain must be > 0, got -0.0")):  # fmt: skip
        with pytest.raises(IdentificationError) as e:
            make(bad)
        assert str(e.value) == msg
    p0 = np.array([[4.0, 0.5, -0.3], [0.5, 2.0, 0.7], [-0.3, 0.7, 3.0]])
    for est in (ForgettingFactor(p0=p0), KalmanFilter(p0=p0)):
        assert est.P is not None
        np.testing.assert_array_equal(est.P, p0)
        est.update([1.0, 2.0, 3.0], 1.0)
        est.reset()
        np.testing.assert_array_equal(est.P, p0)
    kf = KalmanFilter(p0=7.0)
    assert kf.P is not None
    np.testing.assert_array_equal(kf.P, 7.0 * np.eye(3))
    # the first step of the Kalman filter from that prior: K = P phi / (1 + phi' P phi)
    f = np.array([1.0, -2.0, 0.5])
    theta = kf.update(f, 3.0)
    np.testing.assert_allclose(theta, 7.0 * f / (1.0 + 7.0 * f @ f) * 3.0, rtol=1e-12)


@pytest.mark.parametrize("n", [3, 5])
def test_a_run_reports_its_estimator_trace_and_no_conditioning_when_not_asked(n: int) -> None:
    phi, y = random_data(n)
    for kind, cls in (("ff", ForgettingFactor), ("kf", KalmanFilter)):
        res = cls(theta0=np.zeros(n)).run(phi[:40], y[:40], conditioning=False)
        assert res.estimator == kind
        assert res.cond_info.shape == res.cond_info_scaled.shape == (40,)
        assert np.isnan(res.cond_info).all() and np.isnan(res.cond_info_scaled).all()
        again = cls(theta0=np.zeros(n))
        traces = []
        for f, yk in zip(phi[:40], y[:40], strict=True):
            again.update(f, yk)
            assert again.P is not None
            traces.append(np.trace(again.P))
        np.testing.assert_allclose(res.trace_p, traces, rtol=1e-12)
        assert res.theta.shape == (40, n)


def test_the_running_condition_without_valid_rows_or_with_a_zero_column() -> None:
    from coopcarry.identification.recursive import running_condition

    phi = np.random.default_rng(3).normal(size=(30, 3))
    cond, cond_s = running_condition(phi, np.zeros(30, dtype=bool))
    assert np.isinf(cond).all() and np.isinf(cond_s).all()
    one = np.zeros(30, dtype=bool)
    one[4] = True  # one row: R is rank one, singular
    cond, cond_s = running_condition(phi, one)
    assert np.isinf(cond).all() and np.isinf(cond_s).all()
    phi[:, 1] = 0.0  # a column never excited: singular, and its scaling undefined
    cond, cond_s = running_condition(phi, np.ones(30, dtype=bool))
    assert np.isinf(cond).all() and np.isinf(cond_s).all() and cond.dtype == np.float64
    # without a forgetting factor R is the plain sum of the rows' outer products
    phi = np.random.default_rng(4).normal(size=(30, 3))
    cond, cond_s = running_condition(phi, np.ones(30, dtype=bool))
    R = phi[:20].T @ phi[:20]
    assert cond[19] == pytest.approx(np.linalg.cond(R), rel=1e-10)
    d = np.sqrt(np.diag(R))
    assert cond_s[19] == pytest.approx(np.linalg.cond(R / np.outer(d, d)), rel=1e-10)
