r"""Split a record into movements and locate where the arm's impedance schedule starts.

A record (a CSV, a testbed run) may hold several movements (forward and back). Two steps:

1. :func:`segment_movements` finds each movement from the position alone: the speed of the
   position low-pass filtered at ``cutoff_hz`` (2 Hz by default: far below a 3-12 Hz
   identification perturbation, which would otherwise look like movement) must exceed
   ``max(threshold_mps, relative_threshold * peak speed)``; blocks of one direction closer than
   ``merge_gap_s`` are merged. Each movement owns the samples from half-way after the previous
   movement to half-way before the next one.
2. :func:`detect_impedance_onset` finds, inside one movement, the time :math:`s` at which the
   impedance starts to change, by fitting the force with a *step-and-decay* impedance

   .. math::  f = m\ddot x + (c_r + \Delta c\,e(t))\dot x + (k_r + \Delta k\,e(t))(x - o),
              \quad e(t) = H(t - s)\,e^{-(t-s)/\tau}

   (rest values :math:`c_r, k_r` before the onset, the paper's decaying shape after it, an
   unknown origin :math:`o`) for each candidate :math:`s` on a grid and a few :math:`\tau`; for
   fixed :math:`(s, \tau)` the model is linear in
   :math:`[m, c_r, \Delta c, k_r, \Delta k, -k_r o, -\Delta k\,o]`, and the onset is the
   :math:`s` of least squared residual. The fit uses the whole shape, not a threshold on one
   sample, so it finds the step in impedance of a follower that reacts late (the testbed's
   follower keeps its rest impedance for its reaction delay after it feels the movement) as
   well as a schedule that starts with the movement. Measured on the 36 movements of 18
   perturbed testbed runs (3 amplitudes x 6 durations): 8 ms late on average (the F/T sensor
   sees the step through the grip's ~15 ms rise and one sample of sensor delay), spread 6 ms,
   worst 22 ms. The kinematic onset (:func:`coopcarry.identification.trials.detect_onset`) is
   hundreds of ms early there.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..impedance import exponential_decay
from .errors import IdentificationError
from .regressor import central_derivatives, lowpass, sample_time
from .trials import Trial

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class Movement:
    """One movement of a record, as sample indices into it.

    Attributes:
        start: First sample of the movement's segment (inclusive).
        stop: End of the segment (exclusive).
        moving_start: First sample above the speed threshold.
        moving_stop: First sample after the movement falls below the threshold again.
        direction: +1 for a movement towards +x, -1 towards -x.
    """

    start: int
    stop: int
    moving_start: int
    moving_stop: int
    direction: int


def segment_movements(
    time_s: ArrayLike,
    position_m: ArrayLike,
    *,
    cutoff_hz: float = 2.0,
    threshold_mps: float = 0.02,
    relative_threshold: float = 0.2,
    merge_gap_s: float = 0.3,
) -> list[Movement]:
    """Movements of a record (see the module docstring).

    Args:
        time_s: Uniform sample times, shape ``(N,)`` [s].
        position_m: Position, shape ``(N,)`` [m].
        cutoff_hz: Low-pass cutoff of the position for the speed [Hz].
        threshold_mps: Lowest speed threshold [m/s].
        relative_threshold: Threshold as a fraction of the peak filtered speed.
        merge_gap_s: Blocks of one direction separated by less than this merge [s].

    Returns:
        The movements in time order; segments tile the record.

    Raises:
        IdentificationError: If nothing moves faster than the threshold.
    """
    t = np.asarray(time_s, dtype=float)
    x = np.asarray(position_m, dtype=float)
    T = sample_time(t)
    _, v, _ = central_derivatives(x - x[0], sample_time_s=T, cutoff_hz=cutoff_hz)
    v = np.nan_to_num(v)
    speed = np.abs(v)
    thr = max(threshold_mps, relative_threshold * float(speed.max()))
    on = np.concatenate([[False], speed > thr, [False]]).astype(np.int8)
    d = np.diff(on)
    begins, ends = np.flatnonzero(d == 1), np.flatnonzero(d == -1)
    if begins.size == 0:
        raise IdentificationError(
            f"no movement: the {cutoff_hz:g} Hz filtered speed never exceeds {thr:.3g} m/s"
        )
    blocks: list[list[int]] = []
    gap = merge_gap_s / T
    for b, e in zip(begins.tolist(), ends.tolist(), strict=True):
        sign = 1 if v[b] > 0 else -1
        if blocks and blocks[-1][2] == sign and b - blocks[-1][1] < gap:
            blocks[-1][1] = e
        else:
            blocks.append([b, e, sign])
    out = []
    for i, (b, e, sign) in enumerate(blocks):
        start = 0 if i == 0 else (blocks[i - 1][1] + b) // 2
        stop = t.size if i == len(blocks) - 1 else (e + blocks[i + 1][0]) // 2
        out.append(Movement(start, stop, b, e, sign))
    return out


def _onset_cost(
    u_s: FloatArray, cols: FloatArray, f: FloatArray, tau_s: float
) -> tuple[float, FloatArray]:
    """Residual sum of squares of the step-and-decay model for one (s, tau) by plain least
    squares: the reference the tests hold :func:`_onset_costs` to."""
    a, v, x = cols
    e = np.where(u_s >= 0.0, exponential_decay(u_s, tau_s), 0.0)
    P = np.column_stack([a, v, e * v, x, e * x, np.ones_like(x), e])
    scale = np.linalg.norm(P, axis=0)
    scale[scale == 0.0] = 1.0
    Ps = P / scale
    theta, *_ = np.linalg.lstsq(Ps, f, rcond=1e-10)
    r = f - Ps @ theta
    return float(r @ r), theta / scale


def _onset_costs(
    t_s: FloatArray, cols: FloatArray, f: FloatArray, onsets_s: FloatArray, tau_s: float
) -> FloatArray:
    """Residual sums of squares of the step-and-decay model for many onsets and one ``tau``.

    The same least-squares problems as :func:`_onset_cost`, solved together through their
    normal equations: the columns ``a, v, x, 1`` are shared by every candidate and only
    ``e v, e x, e`` change, so every Gram matrix is a handful of products with the matrix of
    decays ``E`` (candidates x samples).  The columns are scaled to unit norm as in
    :func:`_onset_cost` and the scaled Gram matrices inverted with a pseudo-inverse (relative
    cut-off 1e-12, the square of :func:`_onset_cost`'s ``rcond``).  About 30 times faster.
    """
    a, v, x = cols
    one = np.ones_like(x)
    u = t_s[None, :] - onsets_s[:, None]
    E = np.where(u >= 0.0, np.exp(-np.maximum(u, 0.0) / tau_s), 0.0)  # (K, n)
    fixed = np.stack([a, v, x, one])  # the columns every candidate shares
    moving = np.stack([v, x, one])  # ... multiplied by e
    K, nf, nm = E.shape[0], fixed.shape[0], moving.shape[0]
    G = np.empty((K, nf + nm, nf + nm))
    G[:, :nf, :nf] = fixed @ fixed.T
    cross = np.einsum("in,jn->ijn", fixed, moving).reshape(nf * nm, -1)
    G[:, :nf, nf:] = (E @ cross.T).reshape(K, nf, nm)
    G[:, nf:, :nf] = np.transpose(G[:, :nf, nf:], (0, 2, 1))
    mm = np.einsum("in,jn->ijn", moving, moving).reshape(nm * nm, -1)
    G[:, nf:, nf:] = ((E * E) @ mm.T).reshape(K, nm, nm)
    b = np.empty((K, nf + nm))
    b[:, :nf] = fixed @ f
    b[:, nf:] = E @ (moving * f).T
    scale = np.sqrt(np.maximum(np.einsum("kii->ki", G), 0.0))
    scale[scale == 0.0] = 1.0
    Gs = G / (scale[:, :, None] * scale[:, None, :])
    bs = b / scale
    theta = np.einsum("kij,kj->ki", np.linalg.pinv(Gs, rcond=1e-12, hermitian=True), bs)
    rss = float(f @ f) - np.einsum("ki,ki->k", theta, bs)
    return np.asarray(np.maximum(rss, 0.0))


@dataclass(frozen=True)
class OnsetEstimate:
    """An impedance onset and its 95 % interval [s] (sample times)."""

    onset_s: float
    low_s: float
    high_s: float


def detect_impedance_onset(
    trial: Trial,
    *,
    search_s: tuple[float, float],
    cutoff_hz: float = 30.0,
    tau_grid_s: tuple[float, ...] = (0.03, 0.06, 0.12, 0.25),
    coarse_step: int = 10,
    context_s: tuple[float, float] = (0.5, 1.2),
) -> float:
    """Time at which the impedance schedule starts (see the module docstring).

    Args:
        trial: The movement (time, position, force on the arm).
        search_s: Candidate onsets ``(earliest, latest)`` [s].
        cutoff_hz: Zero-phase low-pass of position and force for the fit [Hz]: high, so the
            step stays sharp (its placement, not the parameter values, is what matters here).
        tau_grid_s: Decay time constants tried [s].
        coarse_step: Spacing of the coarse onset grid [samples]; refined to 1 sample after.
        context_s: Data fitted before the earliest and after the latest candidate [s].

    Returns:
        The onset [s], one of ``trial.time_s``.
    """
    return impedance_onset(trial, search_s=search_s, cutoff_hz=cutoff_hz, tau_grid_s=tau_grid_s,
                           coarse_step=coarse_step, context_s=context_s,
                           exact=False).onset_s  # fmt: skip


def impedance_onset(
    trial: Trial,
    *,
    search_s: tuple[float, float],
    cutoff_hz: float = 30.0,
    tau_grid_s: tuple[float, ...] = (0.03, 0.06, 0.12, 0.25),
    coarse_step: int = 10,
    context_s: tuple[float, float] = (0.5, 1.2),
    interval_halfwidth_s: float = 0.03,
    exact: bool = True,
) -> OnsetEstimate:
    r""":func:`detect_impedance_onset` with a 95 % interval from the profile of the residual.

    Around the best onset :math:`\hat s` (at its best :math:`\tau`) the residual sum of squares
    :math:`R(s)` is evaluated sample by sample; the interval holds the onsets with
    :math:`R(s) - R(\hat s) \le 3.84\,\hat\sigma^2 \ell`, the likelihood-ratio interval of
    one parameter, with :math:`\hat\sigma^2 = R(\hat s)/(n - 7)` and :math:`\ell = 1 + 2
    \sum_k \rho_k` the residual's correlation length (the filter and any unmodelled dynamics
    make the residual coloured; white-noise theory would make the interval far too narrow).
    At least one sample on either side.

    Args:
        interval_halfwidth_s: Widest interval searched on either side [s]; also the range
            of the exact model's search around the fast scan's best onset.
        exact: Refine with the exact model and compute the interval; without, the fast scan's
            onset with a one-sample interval (:func:`detect_impedance_onset`).
        (others as :func:`detect_impedance_onset`)
    """
    t = trial.time_s
    T = trial.sample_time_s
    lo_s, hi_s = search_s
    w0 = int(np.searchsorted(t, lo_s - context_s[0]))
    w1 = int(np.searchsorted(t, hi_s + context_s[1]))
    tw, xw, fw = t[w0:w1], trial.position_m[w0:w1], trial.force_n[w0:w1]
    if tw.size < 64:
        raise IdentificationError(f"movement too short to locate its onset ({tw.size} samples)")
    x, v, a = central_derivatives(xw - xw[0], sample_time_s=T, cutoff_hz=cutoff_hz)
    xr, vr, _ = central_derivatives(xw - xw[0], sample_time_s=T)
    f = lowpass(fw, sample_time_s=T, cutoff_hz=cutoff_hz)
    ok = np.isfinite(a)
    raw = np.stack([vr[ok], xr[ok]])
    tw, cols, f = tw[ok], np.stack([a[ok], v[ok], x[ok]]), f[ok]
    i_lo = int(np.searchsorted(tw, lo_s))
    i_hi = max(i_lo + 1, int(np.searchsorted(tw, hi_s)))
    best = (np.inf, float(tw[i_lo]), tau_grid_s[0])

    def scan(indices: range) -> None:
        nonlocal best
        idx = np.asarray(indices, dtype=np.int64)
        if idx.size == 0:
            return
        cand = tw[idx]
        # Candidates in order, tau inner: the first of equal costs wins, as in a plain loop.
        costs = np.stack([_onset_costs(tw, cols, f, cand, tau) for tau in tau_grid_s], axis=1)
        k = int(np.argmin(costs.ravel()))
        if costs.ravel()[k] < best[0]:
            best = (float(costs.ravel()[k]), float(cand[k // len(tau_grid_s)]),
                    tau_grid_s[k % len(tau_grid_s)])  # fmt: skip

    scan(range(i_lo, i_hi, max(1, coarse_step)))
    ib = int(np.searchsorted(tw, best[1]))
    scan(range(max(i_lo, ib - coarse_step), min(i_hi, ib + coarse_step + 1)))
    if not exact:
        return OnsetEstimate(best[1], best[1] - T, best[1] + T)
    # Then the exact model near the best onset: the filter applied to the products e v, e x,
    # e rather than e times filtered signals. The fast scan's approximation places the
    # onset late (the filtered force change grows with v and x after the step).
    tau = best[2]
    ib = int(np.searchsorted(tw, best[1]))
    h = max(coarse_step, round(interval_halfwidth_s / T))
    idx = np.arange(max(i_lo, ib - h), min(i_hi, ib + h + 1))
    profile = _exact_costs(tw, cols, raw, f, tw[idx], tau, T, cutoff_hz)
    j = int(np.argmin(profile))
    onset, rss_min = float(tw[idx[j]]), float(profile[j])
    _, r = _exact_cost(tw, cols, raw, f, onset, tau, T, cutoff_hz)
    sigma2 = float(r @ r) / max(r.size - 7, 1)
    ell = _correlation_length(r)
    inside = profile - rss_min <= 3.84 * sigma2 * ell
    lo_j, hi_j = j, j
    while lo_j > 0 and inside[lo_j - 1]:
        lo_j -= 1
    while hi_j < idx.size - 1 and inside[hi_j + 1]:
        hi_j += 1
    low = min(float(tw[idx[lo_j]]), onset - T)
    high = max(float(tw[idx[hi_j]]), onset + T)
    return OnsetEstimate(onset, low, high)


def _exact_cost(
    t_s: FloatArray,
    cols: FloatArray,
    raw: FloatArray,
    f: FloatArray,
    onset_s: float,
    tau_s: float,
    T: float,
    cutoff_hz: float,
) -> tuple[float, FloatArray]:
    """Residual sum of squares and residual of the step-and-decay model with the filter
    applied to each product column (exact for the model, unlike :func:`_onset_cost`)."""
    vr, xr = raw
    u = t_s - onset_s
    e = np.where(u >= 0.0, exponential_decay(np.maximum(u, 0.0), tau_s), 0.0)
    moving = lowpass(np.column_stack([e * vr, e * xr, e]), sample_time_s=T, cutoff_hz=cutoff_hz)
    return _exact_fit(cols, moving[:, 0], moving[:, 1], moving[:, 2], f)


def _exact_fit(
    cols: FloatArray, ev: FloatArray, ex: FloatArray, e: FloatArray, f: FloatArray
) -> tuple[float, FloatArray]:
    """Residual sum of squares and residual of the step-and-decay model's least squares on the
    columns ``a, v, (e v), x, (e x), 1, (e)``, the filtered products given, each column scaled
    to unit norm."""
    a, v, x = cols
    P = np.column_stack([a, v, ev, x, ex, np.ones_like(x), e])
    scale = np.linalg.norm(P, axis=0)
    scale[scale == 0.0] = 1.0
    theta, *_ = np.linalg.lstsq(P / scale, f, rcond=1e-10)
    r = f - (P / scale) @ theta
    return float(r @ r), r


def _exact_costs(
    t_s: FloatArray,
    cols: FloatArray,
    raw: FloatArray,
    f: FloatArray,
    onsets_s: FloatArray,
    tau_s: float,
    T: float,
    cutoff_hz: float,
) -> FloatArray:
    """:func:`_exact_cost`'s residual sum of squares for many onsets, the filter run once over
    every candidate's product columns (the filter acts on each column alone: the same numbers
    as one candidate at a time, tested)."""
    vr, xr = raw
    u = t_s[None, :] - onsets_s[:, None]
    e = np.where(u >= 0.0, exponential_decay(np.maximum(u, 0.0), tau_s), 0.0)  # (K, n)
    products = np.concatenate([e * vr, e * xr, e]).T  # (n, 3K): e v, e x, e of every candidate
    moving = lowpass(products, sample_time_s=T, cutoff_hz=cutoff_hz)
    K = onsets_s.size
    return np.array([
        _exact_fit(cols, moving[:, j], moving[:, K + j], moving[:, 2 * K + j], f)[0]
        for j in range(K)
    ])  # fmt: skip


def _correlation_length(r: FloatArray, max_lag: int = 200) -> float:
    """``1 + 2 sum_k rho_k`` of a residual, summed until its autocorrelation first drops
    below zero (the usual truncation of a noisy estimate)."""
    r = r - r.mean()
    n = r.size
    var = float(r @ r) / n
    if var <= 0.0:
        return 1.0
    total = 1.0
    for k in range(1, min(max_lag, n - 1)):
        rho = float(r[:-k] @ r[k:]) / (n * var)
        if rho <= 0.0:
            break
        total += 2.0 * rho
    return total


def movement_onsets(
    trial: Trial,
    movements: list[Movement],
    *,
    lead_s: float = 0.5,
    lag_s: float = 0.5,
    cutoff_hz: float = 30.0,
) -> FloatArray:
    """Impedance onset of each movement, searched around its kinematic start
    (:func:`movement_onset_estimates` without the intervals).

    Args:
        trial: The whole record.
        movements: Its movements (:func:`segment_movements`).
        lead_s: Search this long before the speed threshold is crossed [s].
        lag_s: ... and this long after [s].
        cutoff_hz: Low-pass cutoff of the fit [Hz].

    Returns:
        Onset per movement [s], shape ``(len(movements),)``.
    """
    ests = movement_onset_estimates(trial, movements, lead_s=lead_s, lag_s=lag_s,
                                    cutoff_hz=cutoff_hz, exact=False)  # fmt: skip
    return np.array([e.onset_s for e in ests], dtype=float)


def movement_onset_estimates(
    trial: Trial,
    movements: list[Movement],
    *,
    lead_s: float = 0.5,
    lag_s: float = 0.5,
    cutoff_hz: float = 30.0,
    exact: bool = True,
) -> list[OnsetEstimate]:
    """:func:`movement_onsets` with each onset's 95 % interval (:func:`impedance_onset`;
    ``exact=False``: the fast scan alone, one-sample intervals)."""
    t = trial.time_s
    out = []
    for mv in movements:
        seg = Trial(t[mv.start : mv.stop], trial.position_m[mv.start : mv.stop],
                    trial.force_n[mv.start : mv.stop])  # fmt: skip
        t_cross = float(t[mv.moving_start])
        lo = max(float(seg.time_s[0]) + 0.05, t_cross - lead_s)
        hi = min(float(seg.time_s[-1]) - 0.05, t_cross + lag_s)
        out.append(impedance_onset(seg, search_s=(lo, hi), cutoff_hz=cutoff_hz, exact=exact))
    return out
