"""Movements of a record and the onset of the arm's impedance schedule, on analytic records.

The records are written here in closed form: minimum-jerk movements (forward, back), a
follower whose damping and stiffness step up a known time *after* its movement starts and
decay with a known time constant, and the force of eq. 9 computed from them, with noise. No
estimator of the project makes the truth.
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from coopcarry.identification import IdentificationError, Trial
from coopcarry.identification.segmentation import (
    Movement,
    OnsetEstimate,
    _correlation_length,
    detect_impedance_onset,
    impedance_onset,
    movement_onset_estimates,
    movement_onsets,
    segment_movements,
)

from ..analytic import min_jerk

T = 1e-3
M, CR, DC, KR, DK, TAU = 1.5, 8.0, 25.0, 60.0, 300.0, 0.1


def _follower(t, x, v, a, onset_s, rng, noise_n=0.05):  # type: ignore[no-untyped-def]
    """Force on the arm: rest impedance, then a step of (DC, DK) at ``onset_s`` decaying with
    TAU, about the origin 0.0 (the movement's start)."""
    u = t - onset_s
    e = np.where(u >= 0.0, np.exp(-np.maximum(u, 0.0) / TAU), 0.0)
    f = M * a + (CR + DC * e) * v + (KR + DK * e) * x
    return f + noise_n * rng.standard_normal(t.size)


def _perturbed(t, start_s, rng, rms=1e-3):  # type: ignore[no-untyped-def]
    """A 4-sine perturbation (3-8 Hz) faded in from ``start_s``: position, velocity, accel."""
    w = 2 * np.pi * rng.uniform(3.0, 8.0, 4)
    arg = np.outer(t, w) + rng.uniform(0, 2 * np.pi, 4)
    amp = rms * np.sqrt(2.0 / 4)
    s, sd, sdd = (
        amp * np.sin(arg).sum(1),
        amp * (w * np.cos(arg)).sum(1),
        -amp * (w**2 * np.sin(arg)).sum(1),
    )
    r, rd, rdd = min_jerk(t - start_s, 1.0, 0.05)
    return r * s, rd * s + r * sd, rdd * s + 2 * rd * sd + r * sdd


def _late_follower(seed: int, delay_s: float = 0.08) -> tuple[Trial, float]:
    """One 0.15 m, 0.8 s movement from 0.3 s; the impedance steps ``delay_s`` after it."""
    rng = np.random.default_rng(seed)
    t = np.arange(round(1.8 / T) + 1) * T
    x, v, a = min_jerk(t - 0.3, 0.15, 0.8)
    p, pv, pa = _perturbed(t, 0.3, rng)
    x, v, a = x + p, v + pv, a + pa
    onset = 0.3 + delay_s
    f = _follower(t, x, v, a, onset, rng)
    return Trial(t, np.round((x + 0.2) / 1e-6) * 1e-6, f), onset


def test_the_impedance_onset_of_a_late_follower_is_found_where_the_step_is() -> None:
    errors_ms = []
    for seed in range(3, 9):
        trial, onset = _late_follower(seed)
        est = impedance_onset(trial, search_s=(0.1, 0.8))
        assert isinstance(est, OnsetEstimate)
        errors_ms.append(1e3 * (est.onset_s - onset))
        # The 95 % interval holds the truth, with at least one sample either side.
        assert est.low_s <= onset + 1e-9 and onset - 1e-9 <= est.high_s
        assert est.low_s < est.onset_s < est.high_s
        assert est.high_s - est.low_s < 0.05
        # The fast scan alone, on the sample grid.
        fast = detect_impedance_onset(trial, search_s=(0.1, 0.8))
        assert abs(fast - onset) < 12e-3
        assert fast == impedance_onset(trial, search_s=(0.1, 0.8), exact=False).onset_s
        assert fast in trial.time_s
    # Measured on these six records: 0, 0, 0, 1, -1 and 11 ms (the last with a 45 ms interval).
    assert np.median(np.abs(errors_ms)) <= 1.0 and np.max(np.abs(errors_ms)) < 15.0


def test_the_onset_is_searched_only_inside_the_given_range() -> None:
    trial, _ = _late_follower(5)
    est = impedance_onset(trial, search_s=(0.45, 0.8))  # the true onset (0.38 s) is before
    assert 0.45 - 1e-9 <= est.onset_s <= 0.8
    fast = impedance_onset(trial, search_s=(0.1, 0.3), exact=False)  # ... after
    assert 0.1 - 1e-9 <= fast.onset_s <= 0.3
    # The fast scan's interval is one sample either side.
    assert fast.low_s == pytest.approx(fast.onset_s - T) and fast.high_s == pytest.approx(
        fast.onset_s + T
    )


def test_a_window_too_short_for_the_fit_is_refused() -> None:
    trial, _ = _late_follower(6)
    with pytest.raises(IdentificationError, match=r"too short to locate its onset \(\d+ samples"):
        impedance_onset(trial, search_s=(0.4, 0.41), context_s=(0.02, 0.02))


def _back_and_forth(seed: int) -> tuple[Trial, list[float]]:
    """Forward 0.15 m at 0.5 s, back at 2.0 s, each 0.8 s, the follower stepping 80 ms late."""
    rng = np.random.default_rng(seed)
    t = np.arange(round(3.6 / T) + 1) * T
    x1, v1, a1 = min_jerk(t - 0.5, 0.15, 0.8)
    x2, v2, a2 = min_jerk(t - 2.0, -0.15, 0.8)
    p, pv, pa = _perturbed(t, 0.2, rng)
    x, v, a = x1 + x2 + p, v1 + v2 + pv, a1 + a2 + pa
    onsets = [0.58, 2.08]
    u1, u2 = t - onsets[0], t - onsets[1]
    e = np.where(u1 >= 0, np.exp(-np.maximum(u1, 0) / TAU), 0.0) + np.where(
        u2 >= 0, np.exp(-np.maximum(u2, 0) / TAU), 0.0
    )
    f = M * a + (CR + DC * e) * v + (KR + DK * e) * x  # one origin: 9 N of rest force after
    f = f + 0.05 * rng.standard_normal(t.size)
    return Trial(t, x, f), onsets


def test_a_record_is_split_into_its_movements_and_each_onset_found() -> None:
    trial, onsets = _back_and_forth(7)
    mv = segment_movements(trial.time_s, trial.position_m)
    assert [m.direction for m in mv] == [1, -1]
    # Segments tile the record, split half-way between the movements.
    assert mv[0].start == 0 and mv[-1].stop == trial.time_s.size
    assert mv[0].stop == mv[1].start == (mv[0].moving_stop + mv[1].moving_start) // 2
    t = trial.time_s
    # The 2 Hz speed crosses 20 % of its peak (0.28 m/s) near 0.14 of the duration from
    # each start, and falls below it symmetrically before the end.
    for m, start in zip(mv, (0.5, 2.0), strict=True):
        assert start + 0.05 < t[m.moving_start] < start + 0.2
        assert start + 0.6 < t[m.moving_stop] < start + 0.75
    est = movement_onset_estimates(trial, mv)
    for e, onset in zip(est, onsets, strict=True):
        assert abs(e.onset_s - onset) < 3e-3
        assert e.low_s <= onset + 1e-9 <= e.high_s + 2e-9
    fast = movement_onsets(trial, mv)
    np.testing.assert_allclose(fast, onsets, atol=10e-3)
    np.testing.assert_array_equal(
        fast, [e.onset_s for e in movement_onset_estimates(trial, mv, exact=False)]
    )


def test_pauses_shorter_than_the_merge_gap_join_blocks_of_one_direction() -> None:
    t = np.arange(round(3.0 / T) + 1) * T
    # Two 0.1 m strokes forward, 0.2 s apart (under the 0.3 s merge gap): one movement.
    x = min_jerk(t - 0.5, 0.1, 0.6)[0] + min_jerk(t - 1.3, 0.1, 0.6)[0]
    assert len(segment_movements(t, x)) == 1
    # 0.5 s apart: two.
    x = min_jerk(t - 0.5, 0.1, 0.6)[0] + min_jerk(t - 1.6, 0.1, 0.6)[0]
    mv = segment_movements(t, x)
    assert [m.direction for m in mv] == [1, 1]
    # The merge gap as an argument: 0.6 s joins them again.
    assert len(segment_movements(t, x, merge_gap_s=0.6)) == 1


def test_the_speed_threshold_is_the_larger_of_absolute_and_relative() -> None:
    t = np.arange(round(2.0 / T) + 1) * T
    x = min_jerk(t - 0.5, 0.01, 1.0)[0]  # peak speed 0.01875 m/s: under 0.02 m/s
    with pytest.raises(IdentificationError, match=r"never exceeds 0\.02 m/s"):
        segment_movements(t, x)
    assert len(segment_movements(t, x, threshold_mps=0.01)) == 1
    big = min_jerk(t - 0.5, 0.3, 1.0)[0]  # peak 0.5625 m/s: the threshold is 20 %, 0.1125
    (m,) = segment_movements(t, big)
    s = (t[m.moving_start] - 0.5) / 1.0
    # Minimum-jerk speed 30 s^2 (1-s)^2 = 0.2 * 1.875 at s = 0.146; the 2 Hz zero-phase filter
    # widens the bell, so the filtered speed crosses ~25 ms earlier (an absolute 0.02 m/s
    # threshold would cross at s = 0.03).
    assert 0.1 < s < 0.146


def test_the_correlation_length_of_white_and_coloured_residuals() -> None:
    rng = np.random.default_rng(0)
    white = rng.standard_normal(20000)
    assert 0.95 < _correlation_length(white) < 1.1
    # AR(1) with rho = 0.8: 1 + 2 sum rho^k = (1 + rho) / (1 - rho) = 9.
    ar = np.empty(20000)
    ar[0] = 0.0
    for i in range(1, ar.size):
        ar[i] = 0.8 * ar[i - 1] + white[i]
    assert 7.5 < _correlation_length(ar) < 10.5
    # A constant residual (no variance) counts as white; the sum stops at max_lag.
    assert _correlation_length(np.full(50, 3.0)) == 1.0
    slow = np.sin(np.linspace(0, 1.0, 5000))  # positive correlation at every lag
    assert _correlation_length(slow, max_lag=3) == pytest.approx(
        1.0
        + 2.0
        * sum(
            float((slow - slow.mean())[:-k] @ (slow - slow.mean())[k:])
            / float((slow - slow.mean()) @ (slow - slow.mean()))
            for k in (1, 2)
        )
    )


def _window_written_out(trial, search, cutoff=30.0, context=(0.5, 1.2)):  # type: ignore[no-untyped-def]
    """The fitted window by hand: the samples around the search range, scipy's Butterworth on
    position and force, central differences; the first and last samples dropped. Returns
    times, filtered acceleration, velocity and position, raw velocity and position, force."""
    import scipy.signal

    t, T_ = trial.time_s, trial.sample_time_s
    sos = scipy.signal.butter(4, cutoff, fs=1 / T_, output="sos")
    w0, w1 = np.searchsorted(t, search[0] - context[0]), np.searchsorted(t, search[1] + context[1])
    tw, xr, fw = t[w0:w1], trial.position_m[w0:w1] - trial.position_m[w0], trial.force_n[w0:w1]
    xf = scipy.signal.sosfiltfilt(sos, xr)
    ff = scipy.signal.sosfiltfilt(sos, fw)
    k = np.arange(1, tw.size - 1)
    v = (xf[k + 1] - xf[k - 1]) / (2 * T_)
    a = (xf[k + 1] - 2 * xf[k] + xf[k - 1]) / T_**2
    vr = (xr[k + 1] - xr[k - 1]) / (2 * T_)
    return tw[k], a, v, xf[k], vr, xr[k], ff[k], sos


def _exact_profile_written_out(trial, onsets, *, search, tau, cutoff=30.0, context=(0.5, 1.2)):  # type: ignore[no-untyped-def]
    """The exact step-and-decay model's residual at each candidate onset, by hand: the window
    around the search range, scipy's Butterworth, differences, the decaying columns filtered
    after the product, unscaled lstsq with a constant; also the residual at each onset."""
    import scipy.signal

    tw, a, v, x, vr, xr, f, sos = _window_written_out(trial, search, cutoff, context)
    out, res = [], []
    for s in onsets:
        e = np.where(tw >= s, np.exp(-np.maximum(tw - s, 0.0) / tau), 0.0)
        moving = scipy.signal.sosfiltfilt(sos, np.column_stack([e * vr, e * xr, e]), axis=0)
        P = np.column_stack([a, v, moving[:, 0], x, moving[:, 1], np.ones_like(x), moving[:, 2]])
        r = f - P @ np.linalg.lstsq(P, f, rcond=None)[0]
        out.append(float(r @ r))
        res.append(r)
    return np.array(out), res


def _correlation_length_written_out(r):  # type: ignore[no-untyped-def]
    r = r - r.mean()
    total = 1.0
    for lag in range(1, min(200, r.size - 1)):
        rho = np.sum(r[:-lag] * r[lag:]) / np.sum(r * r)
        if rho <= 0:
            break
        total += 2 * rho
    return total


def test_the_exact_onset_and_its_interval_are_the_profile_s_minimum_and_threshold() -> None:
    for seed, delay in ((11, 0.08), (12, 0.05), (13, 0.12)):
        trial, truth = _late_follower(seed, delay_s=delay)
        search = (0.1, 0.8)
        est = impedance_onset(trial, search_s=search, tau_grid_s=(TAU,))
        t = trial.time_s
        i = int(np.searchsorted(t, est.onset_s - 1e-9))
        near = t[i - 40 : i + 41]
        prof, res = _exact_profile_written_out(trial, near, search=search, tau=TAU)
        j = 40
        assert t[i] == est.onset_s and int(np.argmin(prof)) == j  # the profile's minimum
        sigma2 = prof[j] / (res[j].size - 7)
        level = 3.84 * sigma2 * _correlation_length_written_out(res[j])
        inside = prof - prof[j] <= level
        lo, hi = j, j
        while inside[lo - 1]:
            lo -= 1
        while inside[hi + 1]:
            hi += 1
        assert est.low_s == pytest.approx(min(near[lo], est.onset_s - T), abs=1e-12)
        assert est.high_s == pytest.approx(max(near[hi], est.onset_s + T), abs=1e-12)
        assert abs(est.onset_s - truth) < 0.01


def test_the_fast_scan_finds_the_least_cost_onset_of_every_sample_and_time_constant() -> None:
    """detect_impedance_onset (a coarse grid, then every sample near its best) against every
    candidate sample and time constant of the approximate model (the decay times the filtered
    velocity and position), each fitted by lstsq."""

    for seed, delay, search, taus, step in ((21, 0.08, (0.1, 0.8), (0.03, 0.06, 0.12, 0.25), 10),
                                            (22, 0.04, (0.2, 0.6), (0.05, 0.1), 7)):  # fmt: skip
        trial, truth = _late_follower(seed, delay_s=delay)
        got = detect_impedance_onset(trial, search_s=search, tau_grid_s=taus, coarse_step=step)
        tw, a, v, x, _, _, f, _ = _window_written_out(trial, search)
        cands = tw[(tw >= search[0] - 1e-9) & (tw < search[1] - 1e-9)]
        best = (np.inf, None)
        for s in cands:
            for tau in taus:
                e = np.where(tw >= s, np.exp(-np.maximum(tw - s, 0.0) / tau), 0.0)
                P = np.column_stack([a, v, e * v, x, e * x, np.ones_like(x), e])
                r = f - P @ np.linalg.lstsq(P, f, rcond=None)[0]
                if r @ r < best[0]:
                    best = (float(r @ r), s)
        assert got == best[1], (seed, got, best[1])
        assert abs(got - truth) < 0.012


def test_a_flat_profile_gives_the_first_onset_and_the_whole_range_searched() -> None:
    """With no force at all every candidate onset fits exactly (residual 0): the first of
    equal costs wins, in the fast scan and in the exact search, and the interval is every
    onset searched, as far as ``interval_halfwidth_s`` (30 ms) or the search range allows."""
    trial, _ = _late_follower(31)
    flat = Trial(trial.time_s, trial.position_m, np.zeros(trial.time_s.size))
    t = trial.time_s
    assert t[200] == 0.2 and t[220] == 0.22
    assert detect_impedance_onset(flat, search_s=(0.2, 0.5)) == 0.2
    est = impedance_onset(flat, search_s=(0.2, 0.5))
    assert (est.onset_s, est.low_s, est.high_s) == (0.2, t[199], t[230])
    est = impedance_onset(flat, search_s=(0.2, 0.5), interval_halfwidth_s=0.05)
    assert (est.onset_s, est.low_s, est.high_s) == (0.2, t[199], t[250])
    # a range of 20 samples, narrower than the widest interval: all of it
    est = impedance_onset(flat, search_s=(0.2, 0.22))
    assert (est.onset_s, est.low_s, est.high_s) == (0.2, t[199], t[219])
    est = impedance_onset(flat, search_s=(0.2, 0.221))
    assert (est.onset_s, est.low_s, est.high_s) == (0.2, t[199], t[220])


def test_each_movement_s_onset_is_searched_from_its_crossing_less_the_lead_to_plus_the_lag() -> (
    None
):
    """On a record without force the onset found is the first candidate of the search range
    (every candidate fits exactly), which makes the range visible: from the speed crossing
    less ``lead_s`` (default 0.5 s), but not before the segment's first sample plus 50 ms, to
    the crossing plus ``lag_s`` (default 0.5 s), but not after its last sample less 50 ms."""
    trial, _ = _late_follower(32)
    t = trial.time_s
    flat = Trial(t, trial.position_m, np.zeros(t.size))

    def first_from(lo):  # type: ignore[no-untyped-def]
        return t[np.flatnonzero(t >= lo)[0]]

    mv = Movement(100, 1700, 900, 1200, 1)  # the segment 0.1-1.699 s, crossing at 0.9 s
    for kw, lo in (
        ({}, t[900] - 0.5),
        ({"lead_s": 1.5}, t[100] + 0.05),
        ({"lead_s": 0.3}, t[900] - 0.3),
    ):
        est = movement_onset_estimates(flat, [mv], **kw)[0]  # type: ignore[arg-type]
        on = first_from(lo)
        assert (est.onset_s, est.low_s) == (on, on - T) and est.high_s == pytest.approx(on + 0.03)
        assert movement_onsets(flat, [mv], **kw).tolist() == [on]  # type: ignore[arg-type]
        assert movement_onsets(flat, [mv], **kw).dtype == np.float64  # type: ignore[arg-type]
    # a range shorter than 30 ms ends where the lag ends, or 50 ms before the segment does
    est = movement_onset_estimates(flat, [mv], lead_s=0.005, lag_s=0.01)[0]
    lo, hi = first_from(t[900] - 0.005), t[np.flatnonzero(t < t[900] + 0.01)[-1]]
    assert (est.onset_s, est.low_s, est.high_s) == (lo, lo - T, hi)
    short = Movement(100, 950, 900, 940, 1)  # the segment ends at 0.949 s
    est = movement_onset_estimates(flat, [short], lead_s=0.02)[0]
    lo, hi = first_from(t[900] - 0.02), t[np.flatnonzero(t < t[949] - 0.05)[-1]]
    assert (est.onset_s, est.low_s, est.high_s) == (lo, lo - T, hi)
    assert movement_onsets(flat, [short], lead_s=0.02, lag_s=0.5).tolist() == [lo]


def test_the_fast_scan_and_the_movement_onsets_use_the_settings_given() -> None:
    """``detect_impedance_onset`` is ``impedance_onset`` without the exact search, and each
    movement's onset uses the cutoff given; a premise: each setting changes the answer here."""
    trial, _ = _late_follower(33, delay_s=0.1)
    search = (0.15, 0.7)
    kw = {"cutoff_hz": 18.0, "coarse_step": 37, "context_s": (0.25, 0.3)}
    got = detect_impedance_onset(trial, search_s=search, tau_grid_s=(0.12,), **kw)  # type: ignore[arg-type]
    assert (
        got
        == impedance_onset(trial, search_s=search, tau_grid_s=(0.12,), exact=False, **kw).onset_s
    )  # type: ignore[arg-type]
    for name in ("cutoff_hz", "context_s"):  # (the coarse step seldom changes the answer)
        others = {k: v for k, v in kw.items() if k != name}
        alone = detect_impedance_onset(trial, search_s=search, tau_grid_s=(0.12,), **others)  # type: ignore[arg-type]
        assert alone != got, name
    t = trial.time_s
    mv = Movement(0, t.size, 300, 1100, 1)
    lo, hi = max(t[0] + 0.05, t[300] - 0.5), min(t[-1] - 0.05, t[300] + 0.5)
    for cutoff in (12.0, 30.0):
        ref = impedance_onset(trial, search_s=(lo, hi), cutoff_hz=cutoff)
        assert movement_onset_estimates(trial, [mv], cutoff_hz=cutoff)[0] == ref
        fast = impedance_onset(trial, search_s=(lo, hi), cutoff_hz=cutoff, exact=False).onset_s
        assert movement_onsets(trial, [mv], cutoff_hz=cutoff).tolist() == [fast]
    assert movement_onset_estimates(trial, [mv], cutoff_hz=12.0) != movement_onset_estimates(
        trial, [mv]
    )


def test_merged_strokes_end_with_the_last_and_three_movements_tile_the_record() -> None:
    t = np.arange(round(5.0 / T) + 1) * T
    # Two forward strokes 0.2 s apart (one movement): it ends with the second stroke.
    x = min_jerk(t - 0.5, 0.1, 0.6)[0] + min_jerk(t - 1.3, 0.1, 0.6)[0]
    (m,) = segment_movements(t, x)
    assert m.direction == 1 and 1.3 + 0.4 < t[m.moving_stop] < 1.9 and t[m.moving_start] < 0.7
    # Forward, back, forward: each boundary half-way between one movement's end and the
    # next one's start.
    x = (min_jerk(t - 0.5, 0.1, 0.6)[0] + min_jerk(t - 1.8, -0.15, 0.8)[0]
         + min_jerk(t - 3.4, 0.12, 0.7)[0])  # fmt: skip
    mv = segment_movements(t, x)
    assert [m.direction for m in mv] == [1, -1, 1]
    assert mv[0].start == 0 and mv[-1].stop == t.size
    for a, b in itertools.pairwise(mv):
        assert a.stop == b.start == (a.moving_stop + b.moving_start) // 2
    for m, start in zip(mv, (0.5, 1.8, 3.4), strict=True):
        assert start < t[m.moving_start] < start + 0.2


def test_the_onset_fit_needs_a_window_of_64_samples_word_for_word() -> None:
    trial, _ = _late_follower(34)
    t = trial.time_s
    search = (0.4, 0.41)

    def size(c1):  # type: ignore[no-untyped-def]  # the window's rule written out
        return int(np.searchsorted(t, search[1] + c1) - np.searchsorted(t, search[0] - 0.02))

    c64 = next(c for c in np.arange(0.02, 0.06, 1e-4) if size(c) == 64)
    c63 = next(c for c in np.arange(0.02, 0.06, 1e-4) if size(c) == 63)
    est = impedance_onset(trial, search_s=search, context_s=(0.02, c64))
    assert search[0] <= est.onset_s < search[1]
    with pytest.raises(IdentificationError) as e:
        impedance_onset(trial, search_s=search, context_s=(0.02, c63))
    assert str(e.value) == "movement too short to locate its onset (63 samples)"
