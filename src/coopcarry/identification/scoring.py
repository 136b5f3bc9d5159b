"""Estimates scored against a simulated arm's ground truth (runs that log it).

A testbed run of Experiment 1 logs the follower arm's true ``m, c(t), k(t)``.  The errors here
are the RMS differences over :data:`TRUTH_WINDOW_S` after each movement's **true** onset (the
first sample where the logged damping leaves its value at the segment's start), relative to the
true mass and to the peak true damping and stiffness from onset to the window's end: the
numbers ``coopcarry identify`` prints and ``coopcarry reproduce`` tabulates.
"""

from __future__ import annotations

import itertools
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

#: Window after the true onset over which errors are reported [s].
TRUTH_WINDOW_S = (0.02, 0.4)
#: The truth's keys, in the order of every (m, c, k) array here.
NAMES = ("mass_kg", "damping_nspm", "stiffness_npm")


@dataclass(frozen=True)
class TruthError:
    """RMS error of (m, c, k) and what it is relative to.

    Attributes:
        rms: RMS errors ``(m [kg], c [N s/m], k [N/m])`` over the window.
        reference: True mean mass, peak damping and peak stiffness ``(3,)``.
    """

    rms: FloatArray
    reference: FloatArray

    @property
    def relative(self) -> FloatArray:
        """``rms / reference`` [-]."""
        return np.asarray(self.rms / self.reference)


def true_onsets(truth: Mapping[str, FloatArray], starts: Sequence[int]) -> list[int | None]:
    """First sample of each segment where the true damping leaves its segment-start value.

    Args:
        truth: Per-sample truth with key ``damping_nspm``.
        starts: First sample of each segment, increasing.

    Returns:
        One sample index per segment, ``None`` where the damping never moves.
    """
    c = np.asarray(truth["damping_nspm"], dtype=float)
    bounds = [*starts, c.size]
    out: list[int | None] = []
    for a, b in itertools.pairwise(bounds):
        moved = np.flatnonzero(np.abs(c[a:b] - c[a]) > 1e-9)
        out.append(a + int(moved[0]) if moved.size else None)
    return out


def sample_errors(
    time_s: FloatArray,
    physical: FloatArray,
    segment: NDArray[np.int64],
    truth: Mapping[str, FloatArray],
) -> TruthError | None:
    """Errors of per-sample estimates (recursive, batch) of one record.

    Args:
        time_s: Sample times [s], shape ``(N,)``.
        physical: Estimates ``(m, c, k)`` per sample, shape ``(N, 3)``.
        segment: Movement segment of each sample, shape ``(N,)`` (the estimator's split).
        truth: The record's truth per sample.

    Returns:
        The errors, or ``None`` when no true onset lies in the record.
    """
    starts = [int(np.searchsorted(segment, s)) for s in np.unique(segment)]
    mask = np.zeros(time_s.size, dtype=bool)
    peak_mask = mask.copy()
    for on in true_onsets(truth, starts):
        if on is None:
            continue
        since = time_s - time_s[on]
        mask |= (since >= TRUTH_WINDOW_S[0]) & (since <= TRUTH_WINDOW_S[1])
        peak_mask |= (since >= 0.0) & (since <= TRUTH_WINDOW_S[1])
    if not mask.any():
        return None
    true = np.column_stack([truth[n] for n in NAMES])
    rms = np.sqrt(np.nanmean((physical[mask] - true[mask]) ** 2, axis=0))
    ref = np.array([np.mean(true[mask, 0]), *np.max(true[peak_mask, 1:], axis=0)])
    return TruthError(rms, ref)


def truth_profile(
    records: Sequence[tuple[FloatArray, Mapping[str, FloatArray], Sequence[int]]],
    grid_s: FloatArray,
) -> FloatArray | None:
    """The truth averaged over every movement, aligned at its true onset: shape ``(G, 3)``.

    Args:
        records: ``(time_s, truth, segment starts)`` of each record.
        grid_s: Times since onset [s].

    Returns:
        Mean ``(m, c, k)`` per grid time (NaN past the records' ends), or ``None`` when no
        record has a true onset.
    """
    rows = []
    for t, truth, starts in records:
        for on in true_onsets(truth, starts):
            if on is None:
                continue
            rows.append(
                np.column_stack(
                    [np.interp(t[on] + grid_s, t, truth[n], right=np.nan) for n in NAMES]
                )
            )
    if not rows:
        return None
    stack = np.stack(rows)
    count = np.sum(~np.isnan(stack), axis=0)
    total = np.nansum(stack, axis=0)
    # The mean of the records that reach each grid time; NaN (without numpy's empty-slice
    # warning) where none does.
    return np.where(count > 0, total / np.maximum(count, 1), np.nan)


def profile_errors(grid_s: FloatArray, estimate: FloatArray, truth: FloatArray) -> TruthError:
    """Errors of an ensemble profile ``(G, 3)`` against :func:`truth_profile` on one grid."""
    w = (grid_s >= TRUTH_WINDOW_S[0]) & (grid_s <= TRUTH_WINDOW_S[1])
    rms = np.sqrt(np.nanmean((estimate[w] - truth[w]) ** 2, axis=0))
    peak = np.nanmax(truth[grid_s <= TRUTH_WINDOW_S[1], 1:], axis=0)
    return TruthError(rms, np.array([np.nanmean(truth[w, 0]), *peak]))
