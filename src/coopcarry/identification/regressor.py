r"""Regressors for the arm model :math:`m\ddot x + c\dot x + k x = f` (paper eq. 9).

``f`` is the force acting on the arm [N], ``x`` the position [m] relative to the start of the
movement (by default the first sample). Two equivalent linear-in-parameters forms:

``paper`` (eqs. 10-11)
    Backward differences at sample time :math:`T` give
    :math:`f(t) = a_1 x(t) + a_2 x(t-1) + a_3 x(t-2)` with
    :math:`a_1 = (m + cT + kT^2)/T^2`, :math:`a_2 = -(2m + cT)/T^2`, :math:`a_3 = m/T^2`;
    regressor :math:`\varphi = [x(t), x(t-1), x(t-2)]`, :math:`\theta = [a_1, a_2, a_3]`.
    The three columns are nearly collinear at :math:`T` = 1 ms (the mass direction
    :math:`[1, -2, 1]` carries only :math:`T^2\ddot x`): badly conditioned.

``physical``
    :math:`\varphi = [\ddot x, \dot x, x]`, :math:`\theta = [m, c, k]`, with the derivatives
    from central differences of the (optionally zero-phase low-pass filtered) position.

Rows whose regressor is undefined (the first samples of ``paper``, the first and last sample
of ``physical``) are NaN; the estimators skip them.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .errors import IdentificationError

FloatArray = NDArray[np.float64]

#: Relative tolerance on the spacing of ``time_s`` for it to count as uniformly sampled.
UNIFORM_SAMPLING_RTOL = 1e-6


@dataclass(frozen=True, eq=False)
class RegressorData:
    """A regressor matrix and its target.

    Attributes:
        form: ``"paper"`` or ``"physical"``.
        time_s: Sample times, shape ``(N,)`` [s].
        phi: Regressor matrix, shape ``(N, 3)``; NaN rows where undefined.
        y: Target (force on the arm), shape ``(N,)`` [N].
        sample_time_s: Sample time of the rows (after decimation) [s].
    """

    form: Literal["paper", "physical"]
    time_s: FloatArray
    phi: FloatArray
    y: FloatArray
    sample_time_s: float

    @property
    def valid(self) -> NDArray[np.bool_]:
        """Rows with a finite regressor and target, shape ``(N,)``."""
        return np.isfinite(self.phi).all(axis=1) & np.isfinite(self.y)


def sample_time(time_s: ArrayLike) -> float:
    """Sample time of a uniformly sampled time vector.

    Args:
        time_s: Sample times, shape ``(N,)`` with ``N >= 2`` [s].

    Returns:
        The mean spacing [s].

    Raises:
        IdentificationError: If ``time_s`` is not 1-D, too short, not increasing or not
            uniformly sampled (relative tolerance ``UNIFORM_SAMPLING_RTOL``).
    """
    t = np.asarray(time_s, dtype=float)
    if t.ndim != 1 or t.size < 2:
        raise IdentificationError(f"time_s must be 1-D with >= 2 samples, got shape {t.shape}")
    dt = np.diff(t)
    period = float((t[-1] - t[0]) / (t.size - 1))
    if not period > 0.0:
        raise IdentificationError("time_s must be strictly increasing")
    if np.max(np.abs(dt - period)) > UNIFORM_SAMPLING_RTOL * period:
        raise IdentificationError(
            "time_s must be uniformly sampled "
            f"(spacing {dt.min():.6g}..{dt.max():.6g} s, mean {period:.6g} s)"
        )
    return period


def _check_signals(
    time_s: ArrayLike, position_m: ArrayLike, force_n: ArrayLike, min_samples: int
) -> tuple[FloatArray, FloatArray, FloatArray, float]:
    t = np.asarray(time_s, dtype=float)
    x = np.asarray(position_m, dtype=float)
    f = np.asarray(force_n, dtype=float)
    if t.ndim != 1 or x.shape != t.shape or f.shape != t.shape:
        raise IdentificationError(
            "time_s, position_m and force_n must be 1-D of equal length, got shapes "
            f"{t.shape}, {x.shape}, {f.shape}"
        )
    if t.size < min_samples:
        raise IdentificationError(f"need at least {min_samples} samples, got {t.size}")
    return t, x, f, sample_time(t)


@functools.lru_cache(maxsize=64)
def _butter_sos(order: int, cutoff_hz: float, fs_hz: float) -> tuple[FloatArray, FloatArray, int]:
    """The Butterworth design in second-order sections, its step-response initial state
    (``sosfilt_zi``) and ``sosfiltfilt``'s default padding [samples], read-only and cached: an
    ensemble filters thousands of windows with one design, and the design and the initial
    state cost more than the filtering.

    ``scipy.signal`` is imported here, where it is used, and not with the module: its import
    (with ``scipy.stats``) costs about 2 s, which every command that reads identification input
    paid before it could reject a missing file or a bad option."""
    import scipy.signal

    sos = np.asarray(scipy.signal.butter(order, cutoff_hz, btype="low", fs=fs_hz, output="sos"))
    zi = np.asarray(scipy.signal.sosfilt_zi(sos))
    ntaps = 2 * len(sos) + 1 - min(int((sos[:, 2] == 0).sum()), int((sos[:, 5] == 0).sum()))
    sos.setflags(write=False)
    zi.setflags(write=False)
    return sos, zi, 3 * ntaps


def _sosfiltfilt(sos: FloatArray, zi: FloatArray, padlen: int, s: FloatArray) -> FloatArray:
    """``scipy.signal.sosfiltfilt(sos, s, axis=0)`` with its default odd padding, step by step
    as scipy does it, with ``zi = sosfilt_zi(sos)`` given (the same numbers, bit for bit:
    tested against scipy)."""
    import scipy.signal

    ext = np.concatenate((2 * s[:1] - s[padlen:0:-1], s, 2 * s[-1:] - s[-2 : -(padlen + 2) : -1]))
    z = zi.reshape((len(sos), 2) + (1,) * (s.ndim - 1))
    sos_w = np.array(sos)  # scipy wants a writable array
    y, _ = scipy.signal.sosfilt(sos_w, ext, axis=0, zi=z * ext[:1])
    y, _ = scipy.signal.sosfilt(sos_w, y[::-1], axis=0, zi=z * y[-1:])
    return np.asarray(y[::-1][padlen:-padlen], dtype=float)


def lowpass(
    signal: ArrayLike, *, sample_time_s: float, cutoff_hz: float, order: int = 4
) -> FloatArray:
    """Zero-phase Butterworth low-pass filter along the first axis.

    ``scipy.signal.butter`` in second-order sections with ``sosfiltfilt`` (the SOS form of
    ``filtfilt``, numerically safer at low ``cutoff_hz`` / sampling rate). Forward-backward
    filtering squares the magnitude response: -6 dB at ``cutoff_hz``, effective order
    ``2 * order``, no phase lag.

    Args:
        signal: Samples, shape ``(N, ...)``.
        sample_time_s: Sample time [s].
        cutoff_hz: Cutoff frequency of the single-pass filter [Hz], below Nyquist.
        order: Butterworth order of the single pass.

    Returns:
        The filtered signal, same shape.

    Raises:
        IdentificationError: If the cutoff is not in (0, Nyquist) or the signal is too short
            for the filter's edge padding.
    """
    s = np.asarray(signal, dtype=float)
    fs = 1.0 / sample_time_s
    if not 0.0 < cutoff_hz < 0.5 * fs:
        raise IdentificationError(
            f"cutoff_hz must be in (0, {0.5 * fs:g}) Hz (Nyquist), got {cutoff_hz}"
        )
    if order < 1:
        raise IdentificationError(f"filter order must be >= 1, got {order}")
    sos, zi, padlen = _butter_sos(order, float(cutoff_hz), fs)
    if s.shape[0] <= padlen:
        raise IdentificationError(
            f"signal too short for the filter: {s.shape[0]} samples, need > {padlen}"
        )
    return _sosfiltfilt(sos, zi, padlen, s)


def central_derivatives(
    position_m: ArrayLike,
    *,
    sample_time_s: float,
    cutoff_hz: float | None = None,
    filter_order: int = 4,
) -> tuple[FloatArray, FloatArray, FloatArray]:
    r"""Position, velocity and acceleration by central differences.

    :math:`\dot x_i = (x_{i+1} - x_{i-1}) / 2T`, :math:`\ddot x_i = (x_{i+1} - 2x_i + x_{i-1})/T^2`
    (second-order accurate), of the position low-pass filtered first when ``cutoff_hz`` is
    given (:func:`lowpass`). The first and last samples of the derivatives are NaN.

    Args:
        position_m: Position, shape ``(N,)`` or ``(N, ...)`` [m].
        sample_time_s: Sample time [s].
        cutoff_hz: Low-pass cutoff [Hz]; ``None`` for no filter.
        filter_order: Butterworth order of the single pass.

    Returns:
        ``(x, xd, xdd)``: the (filtered) position [m], velocity [m/s], acceleration [m/s²].
    """
    x = np.asarray(position_m, dtype=float)
    if x.shape[0] < 3:
        raise IdentificationError(f"need at least 3 samples to differentiate, got {x.shape[0]}")
    if cutoff_hz is not None:
        x = lowpass(x, sample_time_s=sample_time_s, cutoff_hz=cutoff_hz, order=filter_order)
    xd = np.full_like(x, np.nan)
    xdd = np.full_like(x, np.nan)
    xd[1:-1] = (x[2:] - x[:-2]) / (2.0 * sample_time_s)
    xdd[1:-1] = (x[2:] - 2.0 * x[1:-1] + x[:-2]) / sample_time_s**2
    return x, xd, xdd


def _check_decimation(decimation: int) -> None:
    if not isinstance(decimation, int | np.integer) or decimation < 1:
        raise IdentificationError(f"decimation must be an integer >= 1, got {decimation!r}")


def paper_regressor(
    *,
    time_s: ArrayLike,
    position_m: ArrayLike,
    force_n: ArrayLike,
    origin_m: float | None = None,
    decimation: int = 1,
) -> RegressorData:
    r"""The paper's ARX regressor :math:`\varphi(t) = [x(t), x(t-1), x(t-2)]` (eq. 11).

    Args:
        time_s: Sample times, uniformly spaced, shape ``(N,)`` [s].
        position_m: Position of the arm, shape ``(N,)`` [m].
        force_n: Force acting on the arm, shape ``(N,)`` [N].
        origin_m: Position subtracted from ``position_m`` (the movement start) [m];
            ``None`` uses the first sample.
        decimation: Keep every ``decimation``-th sample (no anti-alias filter) before forming
            the rows; the sample time of the ARX model grows accordingly.

    Returns:
        Rows for :math:`\theta = [a_1, a_2, a_3]`; the first two rows are NaN.
    """
    _check_decimation(decimation)
    t, x, f, period = _check_signals(time_s, position_m, force_n, 3 * decimation)
    x = x - (x[0] if origin_m is None else origin_m)
    t, x, f = t[::decimation], x[::decimation], f[::decimation]
    phi = np.full((t.size, 3), np.nan)
    phi[:, 0] = x
    phi[1:, 1] = x[:-1]
    phi[2:, 2] = x[:-2]
    phi[:2] = np.nan
    return RegressorData("paper", t, phi, f.copy(), period * decimation)


def physical_regressor(
    *,
    time_s: ArrayLike,
    position_m: ArrayLike,
    force_n: ArrayLike,
    origin_m: float | None = None,
    cutoff_hz: float | None = None,
    filter_order: int = 4,
    filter_force: bool = True,
    decimation: int = 1,
) -> RegressorData:
    r"""The physical regressor :math:`\varphi = [\ddot x, \dot x, x]`, :math:`\theta = [m, c, k]`.

    The position (minus ``origin_m``) is low-pass filtered at the original rate if
    ``cutoff_hz`` is given, then decimated, then differentiated by central differences at the
    decimated sample time (:func:`central_derivatives`).

    The force is left unfiltered by default: its noise then stays white (honest residual
    statistics), and force content above the cutoff is orthogonal to the filtered regressors,
    so it adds variance but no bias. ``filter_force=True`` applies the same filter to the
    force, which keeps the equation exact for constant parameters.

    Args:
        time_s: Sample times, uniformly spaced, shape ``(N,)`` [s].
        position_m: Position of the arm, shape ``(N,)`` [m].
        force_n: Force acting on the arm, shape ``(N,)`` [N].
        origin_m: Position subtracted from ``position_m`` [m]; ``None`` uses the first sample.
        cutoff_hz: Butterworth cutoff [Hz]; ``None`` for no filter. With decimation it must be
            below the decimated Nyquist frequency (no aliasing).
        filter_order: Butterworth order of the single pass.
        filter_force: Filter the force with the same filter.
        decimation: Keep every ``decimation``-th sample after filtering.

    Returns:
        Rows for :math:`\theta = [m, c, k]`; the first and last rows are NaN.
    """
    _check_decimation(decimation)
    t, x, f, period = _check_signals(time_s, position_m, force_n, 3 * decimation)
    x = x - (x[0] if origin_m is None else origin_m)
    if cutoff_hz is not None:
        if decimation > 1 and not cutoff_hz < 0.5 / (period * decimation):
            raise IdentificationError(
                f"cutoff_hz={cutoff_hz} aliases after decimation by {decimation}: must be below "
                f"{0.5 / (period * decimation):g} Hz"
            )
        x = lowpass(x, sample_time_s=period, cutoff_hz=cutoff_hz, order=filter_order)
        if filter_force:
            f = lowpass(f, sample_time_s=period, cutoff_hz=cutoff_hz, order=filter_order)
    t, x, f = t[::decimation], x[::decimation], f[::decimation]
    x, xd, xdd = central_derivatives(x, sample_time_s=period * decimation)
    phi = np.column_stack([xdd, xd, x])
    phi[np.isnan(xd)] = np.nan
    return RegressorData("physical", t, phi, f.copy(), period * decimation)


def arx_to_physical_matrix(sample_time_s: float) -> FloatArray:
    r"""Linear map :math:`A` with :math:`[m, c, k] = A\,[a_1, a_2, a_3]` (inverse of eq. 10-11).

    :math:`m = a_3 T^2`, :math:`c = -(a_2 + 2a_3)T`, :math:`k = a_1 + a_2 + a_3`. Use
    :math:`A C A^T` to map a covariance.

    Args:
        sample_time_s: Sample time :math:`T` of the ARX model [s].
    """
    T = float(sample_time_s)
    return np.array([[0.0, 0.0, T * T], [0.0, -T, -2.0 * T], [1.0, 1.0, 1.0]])


def arx_to_physical(theta_arx: ArrayLike, *, sample_time_s: float) -> FloatArray:
    r"""ARX coefficients :math:`[a_1, a_2, a_3]` to physical :math:`[m, c, k]`.

    Args:
        theta_arx: Coefficients, shape ``(..., 3)`` [N/m].
        sample_time_s: Sample time :math:`T` [s].

    Returns:
        ``[m, c, k]`` in [kg, N s/m, N/m], shape ``(..., 3)``.
    """
    a = np.asarray(theta_arx, dtype=float)
    if a.shape[-1:] != (3,):
        raise IdentificationError(f"theta_arx must have shape (..., 3), got {a.shape}")
    T = float(sample_time_s)
    a1, a2, a3 = a[..., 0], a[..., 1], a[..., 2]
    return np.stack([a3 * T * T, -(a2 + 2.0 * a3) * T, a1 + a2 + a3], axis=-1)


def physical_to_arx(theta_mck: ArrayLike, *, sample_time_s: float) -> FloatArray:
    r"""Physical :math:`[m, c, k]` to ARX :math:`[a_1, a_2, a_3]` (eqs. 10-11).

    Args:
        theta_mck: ``[m, c, k]`` in [kg, N s/m, N/m], shape ``(..., 3)``.
        sample_time_s: Sample time :math:`T` [s].

    Returns:
        ``[a1, a2, a3]`` [N/m], shape ``(..., 3)``.
    """
    p = np.asarray(theta_mck, dtype=float)
    if p.shape[-1:] != (3,):
        raise IdentificationError(f"theta_mck must have shape (..., 3), got {p.shape}")
    T = float(sample_time_s)
    m, c, k = p[..., 0], p[..., 1], p[..., 2]
    return np.stack([(m + c * T + k * T * T) / T**2, -(2.0 * m + c * T) / T**2, m / T**2], axis=-1)
