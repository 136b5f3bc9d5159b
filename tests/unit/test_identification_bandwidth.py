"""The cutoff's cross-validation against a plain re-implementation, and its search order.

The reference below is written from the module docstring with loops and ``np.linalg.lstsq``:
for each fold, the per-time least squares of the training trials' filtered force on
acceleration, velocity and position about their origins, then each held-out trial's raw force
predicted from its position relative to onset, its own origin fitted in closed form. It shares
the alignment and the all-trial origins with the code under test (inputs, tested elsewhere),
not the arithmetic.
"""

from __future__ import annotations

import numpy as np
import pytest

from coopcarry.identification import IdentificationError, Trial, align_trials, bandwidth
from coopcarry.identification.bandwidth import (
    CANDIDATES_HZ,
    candidate_cutoffs,
    choose_cutoff,
    cross_validated_error,
    unfiltered_force,
)
from coopcarry.identification.origin import ensemble_with_origins

T = 1e-3


def _trials(seed: int, n: int = 7) -> tuple[list[Trial], np.ndarray]:
    rng = np.random.default_rng(seed)
    out, onsets = [], []
    for i in range(n):
        t = np.arange(900) * T
        onset = 0.2 + 0.001 * i
        u = np.clip((t - onset) / 0.5, 0, 1)
        x = (0.1 + 0.01 * i) * (10 * u**3 - 15 * u**4 + 6 * u**5)
        for _ in range(3):  # a perturbation that keeps every time's least squares well posed
            x = x + 2e-3 * np.sin(2 * np.pi * rng.uniform(1.5, 6.0) * t + rng.uniform(0, 6))
        v, a = np.gradient(x, T), np.gradient(np.gradient(x, T), T)
        k = 300.0 * np.exp(-np.maximum(t - onset, 0) / 0.1) + 50.0
        f = 1.2 * a + 10.0 * v + k * (x - 0.003 * i) + 0.05 * rng.standard_normal(t.size)
        out.append(Trial(t, x + 0.02 * i, f))
        onsets.append(onset)
    return out, np.array(onsets)


def _reference(trials, onsets, cutoff_hz, folds=6, window_s=(0.0, 0.5)) -> float:  # type: ignore[no-untyped-def]
    al = align_trials(trials, onsets_s=onsets, cutoff_hz=cutoff_hz, horizon_s=window_s[1])
    origins = ensemble_with_origins(al, fit_window_s=window_s).origins_m
    g = al.time_since_onset_s
    js = [j for j in range(g.size) if window_s[0] <= g[j] <= window_s[1]]
    n = len(trials)
    raw = np.full((n, g.size), np.nan)
    for i, (tr, t0) in enumerate(zip(trials, onsets, strict=True)):
        raw[i] = np.interp(t0 + g, tr.time_s, tr.force_n, left=np.nan, right=np.nan)
    sse, count = 0.0, 0
    for k in range(min(folds, n)):
        train = [i for i in range(n) if i % folds != k]
        test = [i for i in range(n) if i % folds == k]
        theta = {}
        for j in js:
            rows = [i for i in train if al.valid[i, j] and np.isfinite(raw[i, j])]
            A = np.array([[al.acceleration_mps2[i, j], al.velocity_mps[i, j],
                           al.position_m[i, j] - origins[i]] for i in rows])  # fmt: skip
            b = np.array([al.force_n[i, j] for i in rows])
            theta[j] = np.linalg.lstsq(A, b, rcond=None)[0]
        for i in test:
            ks, rs = [], []
            for j in js:
                if not (al.valid[i, j] and np.isfinite(raw[i, j])):
                    continue
                m, c, kj = theta[j]
                pred = m * al.acceleration_mps2[i, j] + c * al.velocity_mps[i, j]
                rs.append(raw[i, j] - pred - kj * al.position_m[i, j])
                ks.append(kj)
            ks_a, rs_a = np.array(ks), np.array(rs)
            o = -(ks_a @ rs_a) / (ks_a @ ks_a)  # the held-out trial's origin: r + k o least squares
            sse += float(np.sum((rs_a + ks_a * o) ** 2))
            count += rs_a.size
    return float(np.sqrt(sse / count))


def test_the_held_out_error_is_the_plain_cross_validation() -> None:
    trials, onsets = _trials(0)
    got = cross_validated_error(trials, onsets, 8.0)  # 6 folds: trials 0 and 6 share one
    assert got == pytest.approx(_reference(trials, onsets, 8.0), rel=1e-6)
    # A caller's raw force gives the same.
    raw = unfiltered_force(trials, onsets, 0.5)
    assert cross_validated_error(trials, onsets, 8.0, raw_force_n=raw) == got
    # Other folds, cutoff and window.
    w = (0.05, 0.3)
    assert cross_validated_error(trials, onsets, 24.0, folds=3, window_s=w) == pytest.approx(
        _reference(trials, onsets, 24.0, folds=3, window_s=w), rel=1e-6
    )


def test_the_raw_force_is_read_at_the_aligned_times() -> None:
    t = np.arange(100) * T
    tr = Trial(t, np.zeros(100), 10.0 * t)  # force = 10 t
    raw = unfiltered_force([tr, tr], np.array([0.02, 0.0305]), 0.05)
    assert raw.shape == (2, 51)
    np.testing.assert_allclose(raw[0, :3], [0.2, 0.21, 0.22])
    np.testing.assert_allclose(raw[1, 0], 0.305)  # interpolated between samples
    assert raw[1, -1] == pytest.approx(0.805)
    late = unfiltered_force([tr], np.array([0.08]), 0.05)
    assert np.isnan(late[0, -1]) and late[0, 0] == pytest.approx(0.8)  # NaN past the end
    early = unfiltered_force([tr], np.array([-0.01]), 0.02)
    assert np.isnan(early[0, 0]) and early[0, -1] == pytest.approx(0.1)  # ... and before


def test_nothing_valid_to_predict_is_refused() -> None:
    trials, onsets = _trials(1, n=4)
    raw = np.full((4, 501), np.nan)
    with pytest.raises(IdentificationError, match="no valid samples to cross-validate the cutoff"):
        cross_validated_error(trials, onsets, 8.0, raw_force_n=raw)


def test_the_candidates_stop_below_the_rate_limit() -> None:
    assert CANDIDATES_HZ[0] == 4.0
    np.testing.assert_array_equal(
        candidate_cutoffs(1e-3), [4, 6, 8, 12, 16, 24, 32, 48, 64, 96, 128]
    )
    np.testing.assert_array_equal(candidate_cutoffs(0.01), [4.0, 6.0, 8.0, 12.0])  # 15 Hz at 100 Hz
    assert candidate_cutoffs(0.04).size == 0  # 3.75 Hz: none
    tr = Trial(np.arange(200) * 0.04, np.zeros(200), np.zeros(200))
    with pytest.raises(IdentificationError, match=r"no candidate cutoff below 3\.75 Hz"):
        choose_cutoff([tr], np.array([1.0]))


def test_the_search_scores_every_other_candidate_then_the_best_ones_neighbours(monkeypatch) -> None:
    """A made-up error curve with its minimum at 24 Hz: scored at 4, 8, 16, 32, 64, 128 Hz
    (every other one), then at 24 and 48 (the neighbours of the best so far, 32)."""
    curve = {c: abs(np.log(c / 24.0)) for c in CANDIDATES_HZ}
    seen = []

    def fake(trials, onsets, cutoff_hz, *, folds, window_s, raw_force_n):  # type: ignore[no-untyped-def]
        seen.append((cutoff_hz, folds, window_s, raw_force_n.shape))
        return curve[cutoff_hz]

    monkeypatch.setattr(bandwidth, "cross_validated_error", fake)
    trials, onsets = _trials(2, n=3)
    choice = choose_cutoff(trials, onsets, folds=4, window_s=(0.0, 0.3))
    assert [s[0] for s in seen] == [4.0, 8.0, 16.0, 32.0, 64.0, 128.0, 24.0, 48.0]
    assert {s[1:] for s in seen} == {(4, (0.0, 0.3), (3, 301))}
    assert choice.cutoff_hz == 24.0
    np.testing.assert_array_equal(choice.candidates_hz, CANDIDATES_HZ)
    scored = ~np.isnan(choice.cv_rms_n)
    assert scored.sum() == 8 and np.isnan(choice.cv_rms_n[[1, 3, 9]]).all()
    # The best at an end: only its one neighbour is added.
    seen.clear()
    curve.update({c: c for c in CANDIDATES_HZ})
    assert choose_cutoff(trials, onsets, candidates_hz=[4.0, 6.0, 8.0]).cutoff_hz == 4.0
    assert [s[0] for s in seen] == [4.0, 8.0, 6.0]
    seen.clear()
    curve.update({c: -c for c in CANDIDATES_HZ})
    assert choose_cutoff(trials, onsets, candidates_hz=[4.0, 6.0, 8.0, 12.0]).cutoff_hz == 12.0
    assert [s[0] for s in seen] == [4.0, 8.0, 6.0, 12.0]


def test_the_held_out_error_leaves_out_samples_missing_in_training_or_test_trials() -> None:
    """The plain cross-validation again, with rows missing: trials that end inside the window
    (in training folds, and as the only trial of a test fold); the refusal's whole message."""
    trials, onsets = _trials(2, n=8)
    for i, end in ((1, 520), (5, 610), (3, 640)):
        tr = trials[i]
        trials[i] = Trial(tr.time_s[:end], tr.position_m[:end], tr.force_n[:end])
    for folds in (6, 4):
        got = cross_validated_error(trials, onsets, 12.0, folds=folds)
        assert got == pytest.approx(_reference(trials, onsets, 12.0, folds=folds), rel=1e-6)
    trials4, onsets4 = _trials(1, n=4)
    with pytest.raises(IdentificationError) as e:
        cross_validated_error(trials4, onsets4, 8.0, raw_force_n=np.full((4, 501), np.nan))
    assert str(e.value) == "no valid samples to cross-validate the cutoff"


def test_the_search_cross_validates_in_six_folds_by_default() -> None:
    trials, onsets = _trials(0)  # 7 trials: six folds and seven differ
    got = choose_cutoff(trials, onsets, candidates_hz=[8.0, 16.0])
    six = [cross_validated_error(trials, onsets, c) for c in (8.0, 16.0)]
    np.testing.assert_allclose(got.cv_rms_n, six, rtol=1e-12)
    seven = cross_validated_error(trials, onsets, 8.0, folds=7)
    assert abs(seven - six[0]) > 1e-6 * six[0]
    assert choose_cutoff(trials, onsets, candidates_hz=[8.0], folds=7).cv_rms_n[0] == (
        pytest.approx(seven, rel=1e-12)
    )


def test_a_candidate_at_exactly_the_rate_limit_is_kept() -> None:
    from coopcarry.identification.bandwidth import MAX_FRACTION_OF_RATE

    # 15 % of the sample rate is exactly 64 Hz here (0.15 / (0.15 / 64) == 64.0 in binary)
    T64 = MAX_FRACTION_OF_RATE / 64.0
    assert MAX_FRACTION_OF_RATE == 0.15 and MAX_FRACTION_OF_RATE / T64 == 64.0
    assert candidate_cutoffs(T64)[-1] == 64.0
