"""Scoring of estimates against a simulated arm's truth, on records worked out by hand.

Each record is short and its truth piecewise constant, so the true onset, the window after it
(20 ms to 400 ms: ``TRUTH_WINDOW_S``), the RMS error and the reference values can be written
down from the numbers in the test, without the scoring code.
"""

from __future__ import annotations

import numpy as np
import pytest

from coopcarry.identification.scoring import (
    NAMES,
    TRUTH_WINDOW_S,
    TruthError,
    profile_errors,
    sample_errors,
    true_onsets,
    truth_profile,
)

T = 0.01  # 10 ms samples: the window [0.02, 0.4] s after an onset is samples +2 ... +40


def _truth(n: int, on: int | None, *, m=2.0, c0=10.0, c1=30.0, k0=100.0, k1=400.0):
    """Mass ``m``; damping and stiffness step from (c0, k0) to (c1, k1) at sample ``on``."""
    c = np.full(n, c0)
    k = np.full(n, k0)
    if on is not None:
        c[on:] = c1
        k[on:] = k1
    return {"mass_kg": np.full(n, m), "damping_nspm": c, "stiffness_npm": k}


def test_the_window_and_the_names_are_the_documented_ones() -> None:
    assert TRUTH_WINDOW_S == (0.02, 0.4)
    assert NAMES == ("mass_kg", "damping_nspm", "stiffness_npm")


def test_the_true_onset_is_the_first_sample_where_the_damping_leaves_its_start_value() -> None:
    c = np.array([5.0, 5.0, 5.0, 7.0, 7.0, 1.0, 1.0, 1.0, 1.0, 2.0])
    # Segments start at 0 and 5: the first moves at 3; the second (start value 1.0) at 9.
    assert true_onsets({"damping_nspm": c}, [0, 5]) == [3, 9]
    # A segment whose damping never moves has no onset; the last segment runs to the end.
    assert true_onsets({"damping_nspm": c}, [0, 5, 6]) == [3, None, 9]
    assert true_onsets({"damping_nspm": np.full(6, 4.0)}, [0]) == [None]
    # A change below 1e-9 N s/m is no change; one just above it is.
    assert true_onsets({"damping_nspm": np.array([1.0, 1.0 + 5e-10, 1.0 + 2e-9])}, [0]) == [2]
    # The stiffness alone moving is not an onset (the rule reads the damping).
    truth = {"damping_nspm": np.ones(4), "stiffness_npm": np.array([1.0, 2.0, 3.0, 4.0])}
    assert true_onsets(truth, [0]) == [None]


def test_sample_errors_are_the_rms_over_the_window_after_the_true_onset() -> None:
    # Samples of 2**-7 s (exact in binary): the window's ends 0.02 s and 0.4 s fall between
    # samples, at 2.56 and 51.2 of them, so the window is samples +3 ... +51 after the onset.
    n, on, dt = 120, 10, 2.0**-7
    t = np.arange(n) * dt
    truth = _truth(n, on)
    est = np.column_stack([truth[k] for k in NAMES]).copy()
    window = np.arange(on + 3, on + 52)
    est[window, 0] += 0.5  # mass off by 0.5 kg inside the window
    est[window[::2], 1] += 3.0  # damping off by 3 on every other window sample
    est[:on, 2] += 1e6  # the stiffness is wrong only before the onset: outside the window
    est[on : on + 3, 2] += 1e6  # ... and in the first 20 ms after it
    est[on + 52 :, 2] -= 1e6  # ... and after the window
    err = sample_errors(t, est, np.zeros(n, dtype=np.int64), truth)
    assert isinstance(err, TruthError)
    np.testing.assert_allclose(err.rms, [0.5, 3.0 * np.sqrt(25 / 49), 0.0], rtol=1e-12, atol=1e-12)
    # The references: the mean true mass in the window, the peak true c and k from the onset.
    np.testing.assert_allclose(err.reference, [2.0, 30.0, 400.0])
    np.testing.assert_allclose(err.relative, err.rms / np.array([2.0, 30.0, 400.0]))


def test_the_peak_reference_runs_from_the_onset_to_the_window_end_only() -> None:
    n, on, dt = 120, 10, 2.0**-7  # the window is samples +3 ... +51 (previous test)
    t = np.arange(n) * dt
    truth = _truth(n, on)
    truth["damping_nspm"][on] = 80.0  # at the onset itself: before the window, inside the peak
    truth["stiffness_npm"][on - 1] = 9e3  # before the onset: in neither
    truth["stiffness_npm"][on + 52] = 9e3  # after the window end: in neither
    truth["mass_kg"][on + 1] = 50.0  # after the onset, before the window: not in the mean
    est = np.column_stack([truth[k] for k in NAMES])
    err = sample_errors(t, est, np.zeros(n, dtype=np.int64), truth)
    assert err is not None
    np.testing.assert_allclose(err.reference, [2.0, 80.0, 400.0])
    np.testing.assert_allclose(err.rms, 0.0, atol=1e-12)
    truth["damping_nspm"][on + 51] = 95.0  # the window's last sample: in the peak
    err = sample_errors(t, np.column_stack([truth[k] for k in NAMES]), np.zeros(n, np.int64), truth)
    assert err is not None and err.reference[1] == 95.0


def test_sample_errors_join_the_windows_of_every_segment_and_skip_nan_estimates() -> None:
    n = 200
    t = np.arange(n) * 2.0**-7  # windows: samples +3 ... +51 after each onset
    segment = np.repeat([0, 1], [100, 100]).astype(np.int64)
    truth = _truth(n, None)
    truth["damping_nspm"][20:100] = 30.0  # onset at 20 in the first segment
    truth["damping_nspm"][150:] = 50.0  # onset at 150 in the second (start value 10)
    est = np.column_stack([truth[k] for k in NAMES]).copy()
    est[23:72, 1] += 2.0  # the first window
    est[153:, 1] += 4.0  # the second window, cut at the record's end (47 samples)
    est[30, 0] = np.nan  # a NaN estimate is left out of its column's mean, not propagated
    err = sample_errors(t, est, segment, truth)
    assert err is not None
    np.testing.assert_allclose(err.rms[1], np.sqrt((49 * 4.0 + 47 * 16.0) / 96))
    assert err.rms[0] == 0.0
    assert err.reference[1] == 50.0  # the larger of the two peaks


def test_a_record_without_a_true_onset_has_no_errors() -> None:
    n = 60
    truth = _truth(n, None)
    est = np.zeros((n, 3))
    assert sample_errors(np.arange(n) * T, est, np.zeros(n, dtype=np.int64), truth) is None
    # An onset too near the end for any window sample (the window starts 20 ms after it).
    truth = _truth(n, n - 1)
    assert sample_errors(np.arange(n) * T, est, np.zeros(n, dtype=np.int64), truth) is None


def test_the_truth_profile_averages_the_movements_aligned_at_their_onsets() -> None:
    n = 60
    t = np.arange(n) * T
    a = _truth(n, 10, c1=30.0)
    b = _truth(n, 25, c1=50.0)  # a later onset: aligned, not averaged at the same clock time
    grid = np.array([-0.05, 0.0, 0.1, 0.3, 0.5])
    prof = truth_profile([(t, a, [0]), (t, b, [0]), (t, _truth(n, None), [0])], grid)
    assert prof is not None and prof.shape == (5, 3)
    # Before the onsets both are at (10, 100); after at (30, 400) and (50, 400).
    np.testing.assert_allclose(prof[:4, 0], 2.0)
    np.testing.assert_allclose(prof[:3, 1], [10.0, 40.0, 40.0])
    np.testing.assert_allclose(prof[:3, 2], [100.0, 400.0, 400.0])
    # 0.3 s after b's onset (sample 55) is inside b; 0.5 s after it is past b's end: only a's
    # value counts there, and past a's end too the profile is NaN.
    np.testing.assert_allclose(prof[3, 1], 40.0)
    assert np.isnan(prof[4]).all()
    # No record with an onset: no profile.
    assert truth_profile([(t, _truth(n, None), [0])], grid) is None


def test_profile_errors_use_the_window_and_the_peak_up_to_its_end() -> None:
    grid = np.round(np.arange(-0.1, 0.61, 0.01), 10)
    truth = np.column_stack([np.full(grid.size, 2.0), np.full(grid.size, 10.0), np.zeros(71)])
    truth[:, 2] = np.where(grid >= 0.0, 400.0, 100.0)
    truth[grid > 0.4, 1] = 1e3  # after the window: not the peak
    truth[grid == 0.0, 1] = 60.0  # at the onset: before the window, inside the peak range
    truth[5, 0] = np.nan  # a NaN truth sample outside the window does not matter
    est = truth.copy()
    w = (grid >= 0.02) & (grid <= 0.4)
    est[w, 0] += 0.2
    est[w, 2] -= 40.0
    est[~w] = 1e9  # outside the window anything goes
    err = profile_errors(grid, est, truth)
    np.testing.assert_allclose(err.rms, [0.2, 0.0, 40.0], atol=1e-12)
    np.testing.assert_allclose(err.reference, [2.0, 60.0, 400.0])


@pytest.mark.parametrize("edge", [0.02, 0.4])
def test_both_ends_of_the_profile_window_are_inside_it(edge: float) -> None:
    grid = np.array([0.0, 0.01, edge, 0.5])  # the edge is the window's only grid time
    truth = np.ones((4, 3))
    est = truth.copy()
    est[2] += 1.0
    err = profile_errors(grid, est, truth)
    np.testing.assert_allclose(err.rms, [1.0, 1.0, 1.0])


def test_the_sample_window_includes_both_ends_and_joins_segments_in_any_order() -> None:
    # The onset at time 0 (sample 10) and samples exactly 0.02 s and 0.4 s after it: the
    # window's ends, both inside it (and the peak's).
    n, on = 120, 10
    t = (np.arange(n) - on) * T
    t[on + 2], t[on + 40] = TRUTH_WINDOW_S
    truth = _truth(n, on)
    truth["damping_nspm"][on + 40] = 70.0
    est = np.column_stack([truth[k] for k in NAMES]).copy()
    est[[on + 2, on + 40], 0] += 1.0
    err = sample_errors(t, est, np.zeros(n, dtype=np.int64), truth)
    assert err is not None
    np.testing.assert_allclose(err.rms[0], np.sqrt(2.0 / 39.0), rtol=1e-12)  # samples +2..+40
    assert err.reference[1] == 70.0
    # Two segments: the peak is the larger of both, the first's here.
    n = 200
    t = np.arange(n) * 2.0**-7
    segment = np.repeat([0, 1], [100, 100]).astype(np.int64)
    truth = _truth(n, None)
    truth["damping_nspm"][20:100] = 30.0
    truth["damping_nspm"][25] = 90.0
    truth["damping_nspm"][150:] = 50.0
    err = sample_errors(t, np.column_stack([truth[k] for k in NAMES]), segment, truth)
    assert err is not None and err.reference[1] == 90.0
    # A segment without an onset before one with it: the later window still counts.
    truth = _truth(n, None)
    truth["damping_nspm"][150:] = 50.0
    est = np.column_stack([truth[k] for k in NAMES]).copy()
    est[160, 2] += 7.0
    err = sample_errors(t, est, segment, truth)
    assert err is not None and err.rms[2] == pytest.approx(7.0 / np.sqrt(47.0))  # +3..+49


def test_a_damping_change_of_exactly_1e_9_is_not_an_onset() -> None:
    assert true_onsets({"damping_nspm": np.array([0.0, 0.0, 1e-9, 2e-9])}, [0]) == [3]


def test_the_truth_profile_counts_a_time_one_record_reaches_and_later_segments() -> None:
    n = 60
    t = np.arange(n) * T
    a = _truth(n, 10, c1=30.0)
    b = _truth(n, 25, c1=50.0)
    # c: no onset in its first segment, one at 40 in its second (start value 10)
    c = _truth(n, None)
    c["damping_nspm"][40:] = 70.0
    grid = np.array([0.0, 0.1, 0.4])
    prof = truth_profile([(t, a, [0]), (t, b, [0]), (t, c, [0, 30])], grid)
    assert prof is not None
    # 0.0 and 0.1 s after the onsets: all three; 0.4 s: only a reaches it (b's 65, c's 80
    # are past the end)
    np.testing.assert_allclose(prof[:2, 1], [50.0, 50.0])
    assert prof[2, 1] == 30.0


def test_the_profile_peak_includes_the_window_s_last_time() -> None:
    grid = np.array([0.0, 0.1, 0.4, 0.5])
    truth = np.ones((4, 3))
    truth[2, 1] = 9.0  # at 0.4 s: the window's end
    truth[3, 1] = 99.0  # after it
    err = profile_errors(grid, truth.copy(), truth)
    assert err.reference[1] == 9.0
