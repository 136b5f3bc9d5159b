"""Movement smoothness: the spectral arc length SPARC (pure numpy).

SPARC (Balasubramanian, Melendez-Calderon, Roby-Brami & Burdet 2015, "On the analysis of
movement smoothness", J. NeuroEng. Rehabil. 12:112) is the negative arc length of the
movement's normalised speed spectrum:

.. math::

    \\mathrm{SPARC} = -\\int_0^{\\omega_c} \\sqrt{\\left(\\tfrac{1}{\\omega_c}\\right)^2
    + \\left(\\tfrac{d\\hat V(\\omega)}{d\\omega}\\right)^2}\\, d\\omega,
    \\qquad \\hat V = |V| / |V(0)|,

with the cut-off ``omega_c`` adapted to the data: the highest frequency up to ``fc = 10 Hz``
where ``\\hat V`` is still above ``amp_th = 0.05``.  The spectrum is the FFT of the speed,
zero-padded to ``2**(ceil(log2 N) + 4)`` points.  These are the published defaults.  A smooth
bell-shaped profile scores about -1.4 to -1.6.  Every extra sub-movement, oscillation or
tremor lengthens the spectrum's arc, so the score goes down.  It does not depend on the
movement's amplitude or duration.

Only the bins up to the cut-off are used (a few hundred of tens of thousands), so for a speed
(no negative sample: its spectrum peaks at 0 Hz) only those are computed, by Bluestein's chirp
z transform: the same DFT values to rounding (about 1e-16 of the peak), and several times
faster than the whole padded FFT for a movement window of 1-4 s at 1 kHz.

The spectrum ends at the Nyquist frequency: sampled below ``2 fc`` (20 Hz), the cut-off is in
effect Nyquist.  The published code's full FFT goes on into the mirrored bins there: at 12 Hz a
profile of two sub-movements scores -1.546 here and -1.917 there; from 30 Hz up the two agree
to 2e-15.
"""

from __future__ import annotations

import functools
import math

import numpy as np

from .trajectory import FloatArray

#: Published defaults (Balasubramanian et al. 2015).
SPARC_CUTOFF_HZ = 10.0
SPARC_AMPLITUDE_THRESHOLD = 0.05
SPARC_PAD_LEVEL = 4


def sparc(
    speed: FloatArray,
    sample_rate_hz: float,
    *,
    cutoff_hz: float = SPARC_CUTOFF_HZ,
    amplitude_threshold: float = SPARC_AMPLITUDE_THRESHOLD,
    pad_level: int = SPARC_PAD_LEVEL,
) -> float:
    """Spectral arc length of a speed profile (dimensionless, <= 0; closer to 0 is smoother).

    Args:
        speed: Speed samples of one movement [m/s] (any unit: the spectrum is normalised).
        sample_rate_hz: Sampling rate [Hz].
        cutoff_hz: Highest frequency considered [Hz].
        amplitude_threshold: Normalised magnitude below which the spectrum's tail is dropped.
        pad_level: Zero padding: the FFT has ``2**(ceil(log2 N) + pad_level)`` points.

    Returns:
        SPARC, or NaN for fewer than 2 samples or a profile without motion.
    """
    v = np.asarray(speed, dtype=float)
    if v.size < 2:
        return math.nan
    nfft = 1 << (math.ceil(math.log2(v.size)) + int(pad_level))
    df_hz = sample_rate_hz / nfft
    kmax = _last_bin_at_or_below(cutoff_hz, df_hz, nfft // 2)
    if kmax >= 0 and v.min() >= 0.0 and 4 * _chirp_length(v.size, kmax) <= nfft:
        mag = _low_bins(v, nfft, kmax)  # a speed's spectrum peaks at 0 Hz, among these bins
    else:
        mag = np.abs(np.fft.rfft(v, nfft))
    peak = float(mag.max())
    if not peak > 0.0:
        return math.nan
    mag = mag / peak
    freq = np.arange(mag.size) * df_hz
    sel = freq <= cutoff_hz
    f, m = freq[sel], mag[sel]
    above = np.flatnonzero(m >= amplitude_threshold)
    f, m = f[above[0] : above[-1] + 1], m[above[0] : above[-1] + 1]
    if f.size < 2:
        return math.nan
    df = np.diff(f) / (f[-1] - f[0])
    return -float(np.sum(np.sqrt(df * df + np.diff(m) ** 2)))


def _last_bin_at_or_below(cutoff_hz: float, df_hz: float, last: int) -> int:
    """The largest ``k <= last`` with ``k * df_hz <= cutoff_hz`` (as :func:`sparc` selects the
    bins, to the same rounding), or -1."""
    if not cutoff_hz >= 0.0:  # negative or NaN: no bin
        return -1
    if cutoff_hz >= last * df_hz:
        return last
    k = math.floor(cutoff_hz / df_hz)
    while k < last and (k + 1) * df_hz <= cutoff_hz:
        k += 1
    while k >= 0 and k * df_hz > cutoff_hz:
        k -= 1
    return k


def _chirp_length(n: int, kmax: int) -> int:
    """FFT length of the chirp z transform of ``n`` samples to bins ``0..kmax``."""
    return 1 << math.ceil(math.log2(n + kmax))


#: Chirps kept for reuse up to this FFT length (a sweep's runs share their windows' lengths):
#: 16 of at most 1 MiB each.
_CACHED_CHIRP_LENGTH = 1 << 16


def _chirp(n: int, nfft: int, kmax: int) -> tuple[np.ndarray, np.ndarray]:
    """:func:`_make_chirp`, kept for reuse when it is not large."""
    if _chirp_length(n, kmax) <= _CACHED_CHIRP_LENGTH:
        return _cached_chirp(n, nfft, kmax)
    return _make_chirp(n, nfft, kmax)


def _make_chirp(n: int, nfft: int, kmax: int) -> tuple[np.ndarray, np.ndarray]:
    """The chirp ``w_j = exp(-i pi j^2 / nfft)`` for ``j < max(n, kmax + 1)`` and the FFT of the
    convolution kernel ``conj(w)`` at lags ``-(n - 1)..kmax`` (both read-only)."""
    j = np.arange(max(n, kmax + 1), dtype=np.int64)
    w = np.exp((-1j * np.pi / nfft) * ((j * j) % (2 * nfft)))  # j^2 mod 2 nfft: exact phase
    length = _chirp_length(n, kmax)
    kernel = np.zeros(length, dtype=complex)
    kernel[: kmax + 1] = np.conj(w[: kmax + 1])
    kernel[length - n + 1 :] = np.conj(w[1:n][::-1])
    kernel_fft = np.fft.fft(kernel)
    w.flags.writeable = False
    kernel_fft.flags.writeable = False
    return w, kernel_fft


_cached_chirp = functools.lru_cache(maxsize=16)(_make_chirp)


def _low_bins(v: np.ndarray, nfft: int, kmax: int) -> np.ndarray:
    """``|rfft(v, nfft)|`` at bins ``0..kmax`` by Bluestein's chirp z transform: with
    ``k n = (k^2 + n^2 - (k - n)^2) / 2``, ``X_k = w_k sum_n (v_n w_n) conj(w_(k - n))``, a
    convolution done by FFTs of ``len(v) + kmax`` points instead of one of ``nfft``."""
    n = v.size
    w, kernel_fft = _chirp(n, nfft, kmax)
    a = np.zeros(kernel_fft.size, dtype=complex)
    a[:n] = v * w[:n]
    y = np.fft.ifft(np.fft.fft(a) * kernel_fft)[: kmax + 1]
    return np.abs(y)  # |w_k| = 1: the last chirp does not change the magnitude
