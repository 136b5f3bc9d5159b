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
