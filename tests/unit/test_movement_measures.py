"""The minimum-jerk fit, SPARC and the load-sharing decomposition against independent truth."""

import math

import numpy as np
import pytest
from scipy.integrate import quad

from coopcarry.interaction import internal_force, load_share
from coopcarry.minjerk_fit import fit_minimum_jerk
from coopcarry.smoothness import sparc
from coopcarry.trajectory import minimum_jerk


@pytest.mark.parametrize(
    ("onset", "duration", "start", "amp", "guess_shift"),
    [(1.0, 0.8, 0.0, 0.15, 0.2), (0.7, 1.4, 0.05, -0.19, -0.15), (1.3, 0.4, -0.1, 0.11, 0.1)],
)
def test_fit_recovers_a_minimum_jerk_movement_from_a_rough_guess(
    onset, duration, start, amp, guess_shift
):
    t = np.arange(0.0, 3.5, 1e-3)
    x, _, _ = minimum_jerk(t, start_m=start, end_m=start + amp, duration_s=duration, t0_s=onset)
    fit = fit_minimum_jerk(t, x, onset_guess_s=onset + guess_shift, duration_guess_s=duration * 1.3)
    assert fit.converged
    assert fit.onset_s == pytest.approx(onset, abs=1e-7)
    assert fit.duration_s == pytest.approx(duration, abs=1e-7)
    assert fit.start_m == pytest.approx(start, abs=1e-10)
    assert fit.amplitude_m == pytest.approx(amp, abs=1e-10)
    assert fit.peak_speed_mps == pytest.approx(1.875 * abs(amp) / duration, rel=1e-6)
    assert fit.residual_rms_m < 1e-9


def test_fit_evaluate_is_the_minimum_jerk_profile():
    t = np.arange(0.0, 3.0, 1e-3)
    x, v, _ = minimum_jerk(t, start_m=0.02, end_m=0.17, duration_s=0.9, t0_s=1.1)
    fit = fit_minimum_jerk(t, x, onset_guess_s=1.0, duration_guess_s=1.0)
    xf, vf = fit.evaluate(t)
    assert np.max(np.abs(xf - x)) < 1e-9 and np.max(np.abs(vf - v)) < 1e-7


def _sparc_by_quadrature(duration_s, amp=1.0):
    """SPARC of a minimum-jerk speed profile from its continuous Fourier transform (quadrature),
    on a fine frequency grid: independent of the FFT, its padding and its sampling."""

    def speed(t):
        tau = t / duration_s
        return amp / duration_s * 30 * tau**2 * (1 - tau) ** 2

    def mag(f):
        re = quad(lambda t: speed(t) * math.cos(2 * math.pi * f * t), 0, duration_s)[0]
        im = quad(lambda t: speed(t) * math.sin(2 * math.pi * f * t), 0, duration_s)[0]
        return math.hypot(re, im)

    f = np.linspace(0.0, 10.0, 4001)
    m = np.array([mag(fi) for fi in f]) / mag(0.0)
    keep = np.flatnonzero(m >= 0.05)
    f, m = f[: keep[-1] + 1], m[: keep[-1] + 1]
    return -float(np.sum(np.hypot(np.diff(f) / (f[-1] - f[0]), np.diff(m))))


@pytest.mark.parametrize("duration", [0.6, 1.0])
def test_sparc_of_minimum_jerk_equals_the_continuous_spectrum_arc_length(duration):
    t = np.arange(0.0, duration, 1e-3)
    _, v, _ = minimum_jerk(t, start_m=0.0, end_m=0.15, duration_s=duration)
    got = sparc(np.abs(v), 1000.0)
    assert got == pytest.approx(_sparc_by_quadrature(duration), rel=5e-3)
    assert -1.7 < got < -1.3  # the published range for smooth bell-shaped profiles


def test_sparc_is_invariant_to_amplitude_and_duration_and_falls_with_submovements():
    def profile(duration, amp):
        t = np.arange(0.0, duration, 1e-3)
        return np.abs(minimum_jerk(t, start_m=0.0, end_m=amp, duration_s=duration)[1])

    a = sparc(profile(1.0, 0.15), 1000.0)
    assert sparc(profile(1.0, 0.03), 1000.0) == pytest.approx(a, rel=1e-12)
    assert sparc(profile(0.5, 0.15), 1000.0) == pytest.approx(a, rel=1e-2)
    # Two overlapping sub-movements (a corrective one after the first) are less smooth.
    t = np.arange(0.0, 1.6, 1e-3)
    v1 = minimum_jerk(t, start_m=0.0, end_m=0.1, duration_s=0.8)[1]
    v2 = minimum_jerk(t, start_m=0.0, end_m=0.05, duration_s=0.8, t0_s=0.7)[1]
    assert sparc(np.abs(v1 + v2), 1000.0) < a - 0.3
    assert math.isnan(sparc(np.zeros(100), 1000.0))


def test_internal_force_cases():
    f1 = np.array([3.0, -4.0, 2.0, -1.0, 0.0, 5.0])
    f2 = np.array([-5.0, 1.0, 3.0, -2.0, 4.0, -5.0])
    fi = internal_force(f1, f2)
    assert fi.tolist() == [3.0, -1.0, 0.0, 0.0, 0.0, 5.0]
    # What is left of each force acts along the net force (or is zero), and sums to it.
    net = f1 + f2
    for r in (f1 - fi, f2 + fi):
        assert np.all(r * net >= 0.0)
    assert np.allclose((f1 - fi) + (f2 + fi), net)


def test_load_share_is_the_least_squares_fraction():
    g = np.sin(np.linspace(0, 6, 500))
    assert load_share(2 * g, g) == pytest.approx(2 / 3, abs=1e-14)
    assert load_share(g, 0 * g) == pytest.approx(1.0, abs=1e-14)
    assert load_share(0 * g, g) == pytest.approx(0.0, abs=1e-14)
    assert math.isnan(load_share(g, -g))  # no net force: nothing to share


def test_fit_agrees_with_scipys_least_squares_on_noisy_data():
    """A second, independent optimiser (scipy's trust-region reflective) on the same problem."""
    from scipy.optimize import least_squares

    from coopcarry.minjerk_fit import _shape

    rng = np.random.default_rng(11)
    t = np.arange(0.0, 3.0, 1e-3)
    x, _, _ = minimum_jerk(t, start_m=0.01, end_m=0.16, duration_s=0.7, t0_s=1.05)
    x = x + 0.002 * np.exp(-np.clip(t - 1.75, 0, None) / 0.2) * np.sin(
        12 * np.clip(t - 1.75, 0, None)
    )
    x = x + 3e-4 * rng.standard_normal(t.size)
    ours = fit_minimum_jerk(t, x, onset_guess_s=0.9, duration_guess_s=1.0)

    def res(p):
        s, _ = _shape(t, p[2], p[3])
        return p[0] + p[1] * s - x

    ref = least_squares(res, [0.0, 0.1, 0.9, 1.0], bounds=([-1, -1, -3, 0.02], [1, 1, 3, 6]),
                        xtol=1e-15, ftol=1e-15, gtol=1e-15)  # fmt: skip
    got = np.array([ours.start_m, ours.amplitude_m, ours.onset_s, ours.duration_s])
    assert np.allclose(got, ref.x, rtol=0, atol=1e-7)
    assert ours.residual_rms_m**2 * t.size <= 2 * ref.cost * (1 + 1e-9)


def test_the_fits_jacobian_is_the_models_derivative():
    """The analytic Jacobian against central differences of the model, at a point where the
    window holds rest, movement and rest (a wrong column only slows the optimiser down, so the
    fitted results alone would not show it)."""
    from coopcarry.minjerk_fit import _jacobian, _model

    t = np.linspace(0.0, 2.0, 401)
    p = np.array([0.03, -0.17, 0.6, 0.9])
    jac = _jacobian(t, p, np.full((t.size, 4), np.nan))
    for i, h in enumerate((1e-6, 1e-6, 1e-7, 1e-7)):
        dp = np.zeros(4)
        dp[i] = h
        fd = (_model(t, p + dp) - _model(t, p - dp)) / (2 * h)
        assert np.allclose(jac[:, i], fd, rtol=0, atol=1e-6), i
    assert np.any(jac[:, 2] != 0.0) and np.any(jac[:, 3] != 0.0)
    assert np.all(jac[:, 0] == 1.0)


def test_a_fit_started_at_its_exact_answer_reports_convergence():
    """Noise-free data and the true timing as the guess: no step lowers a zero cost, which is a
    minimum, not a failure."""
    t = np.arange(0.0, 3.0, 1e-3)
    x, _, _ = minimum_jerk(t, start_m=0.0, end_m=0.125, duration_s=1.0, t0_s=1.0)
    fit = fit_minimum_jerk(t, x, onset_guess_s=1.0, duration_guess_s=1.0)
    assert fit.converged is True
    assert (fit.onset_s, fit.duration_s) == (1.0, 1.0)
    assert fit.amplitude_m == pytest.approx(0.125, abs=1e-15)


def test_a_ramp_drives_the_fitted_duration_to_twice_the_window():
    """A constant-speed ramp over the whole window is best matched by the middle of an ever
    longer movement, so the duration stops at its upper bound, 2 x the window (here a window
    that does not start at 0)."""
    t = np.arange(5.0, 6.0 + 1e-9, 1e-3)
    fit = fit_minimum_jerk(t, 0.1 * (t - 5.0), onset_guess_s=5.2, duration_guess_s=0.6)
    assert fit.duration_s == pytest.approx(2.0 * (t[-1] - t[0]), abs=1e-12)
    assert 5.0 - (t[-1] - t[0]) <= fit.onset_s <= 5.0


def test_a_step_drives_the_fitted_duration_to_its_lower_bound():
    """A jump between two samples is best matched by the shortest movement allowed."""
    from coopcarry.minjerk_fit import MIN_DURATION_S

    t = np.arange(0.0, 1.0, 1e-3)
    x = np.where(t < 0.5, 0.0, 0.05)
    fit = fit_minimum_jerk(t, x, onset_guess_s=0.45, duration_guess_s=0.1)
    assert fit.duration_s == MIN_DURATION_S
    assert fit.onset_s + fit.duration_s / 2 == pytest.approx(0.4995, abs=1e-3)
    assert fit.amplitude_m == pytest.approx(0.05, rel=0.05)


def test_a_fit_needs_eight_samples():
    t = np.arange(8) * 0.1
    x, _, _ = minimum_jerk(t, start_m=0.0, end_m=0.1, duration_s=0.4, t0_s=0.15)
    assert math.isfinite(fit_minimum_jerk(t, x, onset_guess_s=0.1, duration_guess_s=0.5).onset_s)
    with pytest.raises(ValueError, match=r"^a fit needs at least 8 samples, got 7$"):
        fit_minimum_jerk(t[:7], x[:7], onset_guess_s=0.1, duration_guess_s=0.5)


def _sparc_by_direct_dft(v, fs, cutoff=10.0, threshold=0.05, pad=4):
    """SPARC written out from its definition with a direct DFT (no FFT): the spectrum at the
    padded grid k fs / nfft, normalised by its largest value, kept up to ``cutoff`` and trimmed
    to where it is last above ``threshold``."""
    n = len(v)
    nfft = 2 ** (math.ceil(math.log2(n)) + pad)
    k = np.arange(nfft // 2 + 1)
    f = k * fs / nfft
    spec = np.abs(np.exp(-2j * np.pi * np.outer(k, np.arange(n)) / nfft) @ np.asarray(v))
    m = spec / spec.max()
    keep = f <= cutoff
    f, m = f[keep], m[keep]
    last = np.flatnonzero(m >= threshold)[-1]
    f, m = f[: last + 1], m[: last + 1]
    arc = 0.0
    for i in range(len(f) - 1):
        arc += math.hypot((f[i + 1] - f[i]) / (f[-1] - f[0]), m[i + 1] - m[i])
    return -arc


@pytest.mark.parametrize(
    ("fs", "tremor_hz", "cutoff", "pad"),
    [(1024.0, 10.0, 10.0, 4), (500.0, 4.0, 10.0, 4), (1024.0, 10.0, 6.0, 2)],
)
def test_sparc_matches_its_definition_written_out(fs, tremor_hz, cutoff, pad):
    """Two sub-movements with a tremor, against a direct DFT of the definition: the padding, the
    cut-off (a bin exactly at 10 Hz with fs = 1024 Hz and 1024 samples, kept), the threshold
    trim and the normalisation of the frequency axis."""
    t = np.arange(int(fs)) / fs
    v = (
        30 * np.clip(t / 0.5, 0, 1) ** 2 * (1 - np.clip(t / 0.5, 0, 1)) ** 2
        + 15 * np.clip((t - 0.4) / 0.5, 0, 1) ** 2 * (1 - np.clip((t - 0.4) / 0.5, 0, 1)) ** 2
        + 1.5 * (1 + np.sin(2 * np.pi * tremor_hz * t))
    )
    got = sparc(v, fs, cutoff_hz=cutoff, pad_level=pad)
    assert got == pytest.approx(_sparc_by_direct_dft(v, fs, cutoff, 0.05, pad), rel=1e-12)


def test_sparc_of_tiny_speeds_and_of_two_samples():
    """SPARC does not depend on units (speeds of micrometres per second score the same), and
    two samples are enough: here exactly two bins (0 and 6.25 Hz) lie below the cut-off."""
    t = np.linspace(0.0, 1.0, 1001)
    v = 30 * t**2 * (1 - t) ** 2
    assert sparc(1e-9 * v, 1000.0) == pytest.approx(sparc(v, 1000.0), rel=1e-12)
    two = sparc(np.array([1.0, 1.0]), 200.0)
    assert two == pytest.approx(_sparc_by_direct_dft([1.0, 1.0], 200.0), rel=1e-12)
    assert -1.01 < two < -1.0
    assert math.isnan(sparc(np.array([1.0]), 200.0))
    assert math.isnan(sparc(np.zeros(50), 200.0))


def test_the_load_share_does_not_depend_on_the_force_units():
    from coopcarry.interaction import load_share

    f1 = np.array([0.3, 0.2, -0.4, 0.1])
    f2 = np.array([0.1, -0.05, -0.1, 0.2])
    share = load_share(f1, f2)
    # By hand: only tick 1 is opposed, |0.2| > |-0.05|, so its internal force is +0.05 and
    # f1 - f_i = [.3, .15, -.4, .1] against net = [.4, .15, -.5, .3]: 0.3725 / 0.5225.
    assert share == pytest.approx(0.3725 / 0.5225, rel=1e-12)
    assert load_share(1e-3 * f1, 1e-3 * f2) == pytest.approx(share, rel=1e-12)  # N -> kN
    assert load_share(1e3 * f1, 1e3 * f2) == pytest.approx(share, rel=1e-12)


@pytest.mark.parametrize("n", [2, 3, 800, 1024, 1025, 2100, 3203, 4096])
@pytest.mark.parametrize(
    ("pad", "fs", "cutoff"), [(4, 1000.0, 10.0), (2, 500.0, 20.0), (4, 1024.0, 10.0)]
)
def test_the_bins_below_the_cut_off_are_the_padded_fft_s(n, pad, fs, cutoff):
    """The chirp z transform SPARC uses for a speed gives numpy's whole padded FFT's magnitudes
    at every bin up to the cut-off (a wrong lag, chirp phase or last bin fails here), and the
    score equals the one from the whole spectrum."""
    from coopcarry.smoothness import _last_bin_at_or_below, _low_bins

    rng = np.random.default_rng(n)
    t = np.arange(n) / fs
    v = np.abs(np.sin(np.pi * t / max(t[-1], 1e-9)) + 0.2 * rng.standard_normal(n))
    nfft = 2 ** (math.ceil(math.log2(n)) + pad)
    full = np.abs(np.fft.rfft(v, nfft))
    keep = np.arange(full.size) * (fs / nfft) <= cutoff
    kmax = _last_bin_at_or_below(cutoff, fs / nfft, nfft // 2)
    assert kmax == np.flatnonzero(keep)[-1]
    np.testing.assert_allclose(
        _low_bins(v, nfft, kmax), full[: kmax + 1], rtol=0, atol=1e-13 * full[0]
    )
    f, m = np.arange(full.size)[keep] * (fs / nfft), full[keep] / full.max()
    above = np.flatnonzero(m >= 0.05)
    f, m = f[above[0] : above[-1] + 1], m[above[0] : above[-1] + 1]
    whole = -np.sum(np.hypot(np.diff(f) / (f[-1] - f[0]), np.diff(m))) if f.size > 1 else math.nan
    got = sparc(v, fs, cutoff_hz=cutoff, pad_level=pad)
    assert got == pytest.approx(whole, rel=1e-12, nan_ok=True)


def test_the_last_bin_at_or_below_the_cut_off():
    """Exactly on a bin it is kept; beyond the Nyquist bin, the last; no bin for a negative or
    NaN cut-off."""
    from coopcarry.smoothness import _last_bin_at_or_below

    assert _last_bin_at_or_below(10.0, 1000.0 / 16384, 8192) == 163  # 163.84 bins to 10 Hz
    assert _last_bin_at_or_below(10.0, 0.625, 100) == 16  # 16 x 0.625 = 10 exactly: kept
    assert _last_bin_at_or_below(9.999, 0.625, 100) == 15
    assert _last_bin_at_or_below(1e9, 0.625, 100) == 100
    assert _last_bin_at_or_below(math.inf, 0.625, 100) == 100
    assert _last_bin_at_or_below(0.0, 0.625, 100) == 0
    assert _last_bin_at_or_below(-1.0, 0.625, 100) == -1
    # where cutoff / df rounds the other way from k * df <= cutoff (found by search)
    df = 333.3 / 128
    assert math.floor(4059 * df / df) == 4058 and _last_bin_at_or_below(4059 * df, df, 9999) == 4059
    df = 1e3 / 3 / 32768
    below = math.nextafter(18 * df, 0.0)
    assert math.floor(below / df) == 18 and _last_bin_at_or_below(below, df, 9999) == 17
    assert _last_bin_at_or_below(math.nan, 0.625, 100) == -1


def test_a_steady_squeeze_under_the_paper_s_model_shows_as_load_share():
    """The documented limit of the per-instant decomposition: f_h = m a + f_i, f_r = -f_i (the
    paper's eqs. 4-5, alpha = 1) with a constant f_i gives load share 1 without a squeeze, about
    0.72 with 2 N on a 5 kg, 0.15 m / 1 s minimum-jerk movement, 0.5 above the peak m a."""
    from coopcarry.interaction import load_share
    from coopcarry.trajectory import minimum_jerk

    t = np.arange(0.0, 1.0, 0.001)
    _, _, a = minimum_jerk(t, start_m=0.0, end_m=0.15, duration_s=1.0, t0_s=0.0)
    inertial = 5.0 * a
    share = {fi: load_share(inertial + fi, -fi + 0 * a) for fi in (0.0, 2.0, 10.0)}
    assert share[0.0] == pytest.approx(1.0, abs=1e-12)
    assert share[2.0] == pytest.approx(0.72, abs=0.01)
    assert np.abs(inertial).max() < 10.0 and share[10.0] == pytest.approx(0.5, abs=1e-12)
