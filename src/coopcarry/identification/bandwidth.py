r"""The low-pass cutoff of the ensemble, chosen from the data by cross-validation.

The physical regressor differentiates a low-pass filtered position twice, so the cutoff
trades bias against noise: too low, and the filter smears an impedance that changes within
tens of milliseconds and discards the perturbation that makes :math:`m, c, k` separable; too
high, and the acceleration's noise (encoder quantisation grows as :math:`f_c^{2.5}`) swamps the
estimate. Where the trade-off lies depends on the perturbation's band, the sample rate, the
encoder and the force noise, so no fixed value is right: an outside arm perturbed at 2-20 Hz
had a stiffness error of 101 % of its peak at the old fixed 6 Hz and 0.4 % at 60 Hz.

:func:`choose_cutoff` fits the ensemble at each candidate cutoff on all trials but one fold and
predicts the *unfiltered* force of the held-out trials (their stiffness origin re-fitted in
closed form), the same target for every candidate; the cutoff of least held-out RMS error
wins. Content of the force above the cutoff is then an error, and so is a noisy estimate: the
choice follows the perturbation's band and the noise, and never sees a true impedance. It
assumes the arm model holds over the band, which a compliant grip breaks: estimate the grip
first (:mod:`coopcarry.identification.grip`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from .errors import IdentificationError
from .origin import ensemble_with_origins
from .trials import Trial, align_trials

FloatArray = NDArray[np.float64]

#: Candidate cutoffs [Hz]; those above :data:`MAX_FRACTION_OF_RATE` of the sample rate are dropped.
CANDIDATES_HZ = (4.0, 6.0, 8.0, 12.0, 16.0, 24.0, 32.0, 48.0, 64.0, 96.0, 128.0)
MAX_FRACTION_OF_RATE = 0.15


@dataclass(frozen=True, eq=False)
class CutoffChoice:
    """Result of :func:`choose_cutoff`.

    Attributes:
        cutoff_hz: The chosen cutoff [Hz].
        candidates_hz: Cutoffs tried [Hz], shape ``(K,)``.
        cv_rms_n: Held-out RMS force prediction error of each [N], shape ``(K,)``; NaN for
            candidates the search did not need.
    """

    cutoff_hz: float
    candidates_hz: FloatArray
    cv_rms_n: FloatArray


def candidate_cutoffs(sample_time_s: float) -> FloatArray:
    """:data:`CANDIDATES_HZ` up to :data:`MAX_FRACTION_OF_RATE` of the sample rate [Hz]."""
    limit = MAX_FRACTION_OF_RATE / sample_time_s
    return np.array([c for c in CANDIDATES_HZ if c <= limit])


def unfiltered_force(trials: Sequence[Trial], onsets_s: FloatArray, horizon_s: float) -> FloatArray:
    """Each trial's raw force at ``onset + j T`` for ``j T <= horizon_s`` [N], shape ``(n, J)``
    (linear interpolation; NaN outside the trial)."""
    T = trials[0].sample_time_s
    grid = np.arange(int(np.floor(horizon_s / T + 1e-9)) + 1) * T
    return np.array([
        np.interp(t0 + grid, tr.time_s, tr.force_n, left=np.nan, right=np.nan)
        for tr, t0 in zip(trials, np.asarray(onsets_s, dtype=float), strict=True)
    ])  # fmt: skip


def cross_validated_error(
    trials: Sequence[Trial],
    onsets_s: FloatArray,
    cutoff_hz: float,
    *,
    folds: int = 6,
    window_s: tuple[float, float] = (0.0, 0.5),
    raw_force_n: FloatArray | None = None,
) -> float:
    """Held-out RMS error of the unfiltered force [N] for one cutoff (module docstring).

    Trial ``i`` is in fold ``i % folds``. The stiffness origins of the training trials are
    those of an ensemble fit on all trials at this cutoff. ``raw_force_n`` is
    :func:`unfiltered_force` when the caller keeps it across cutoffs.
    """
    al = align_trials(trials, onsets_s=onsets_s, cutoff_hz=cutoff_hz, horizon_s=window_s[1])
    if raw_force_n is None:
        raw_force_n = unfiltered_force(trials, onsets_s, window_s[1])
    raw = raw_force_n
    fit = ensemble_with_origins(al, fit_window_s=window_s)
    g = al.time_since_onset_s
    sel = (g >= window_s[0]) & (g <= window_s[1])
    X = al.position_m[:, sel] - fit.origins_m[:, None]
    phi = np.stack([al.acceleration_mps2[:, sel], al.velocity_mps[:, sel], X], axis=-1)
    F, R = al.force_n[:, sel], raw[:, sel]
    ok = al.valid[:, sel] & np.isfinite(R)
    phi, F, R = np.nan_to_num(phi), np.nan_to_num(F), np.nan_to_num(R)
    n = phi.shape[0]
    fold = np.arange(n) % folds
    sse, count = 0.0, 0
    for k in range(min(folds, n)):
        train, test = fold != k, fold == k
        P = np.where(ok[train][..., None], phi[train], 0.0)
        scale = np.sqrt(np.einsum("ijk,ijk->jk", P, P))
        scale[scale == 0.0] = 1.0
        Ps = P / scale[None]
        G = np.einsum("ijk,ijl->jkl", Ps, Ps, optimize=True) + 1e-12 * np.eye(3)
        b = np.einsum("ijk,ij->jk", Ps, np.where(ok[train], F[train], 0.0))
        theta = np.linalg.solve(G, b[..., None])[..., 0] / scale  # (J, 3)
        okt = ok[test]
        # The held-out trials' own origins, in closed form: r + k o is least squares in o.
        Pt = phi[test].copy()
        Pt[..., 2] += fit.origins_m[test][:, None]  # back to position relative to onset
        r = np.where(okt, R[test] - np.einsum("ijk,jk->ij", Pt, theta), 0.0)
        kk = np.where(okt, theta[None, :, 2], 0.0)
        den = np.einsum("ij,ij->i", kk, kk)
        o = np.where(den > 0.0, -np.einsum("ij,ij->i", kk, r) / np.where(den > 0, den, 1.0), 0.0)
        r = np.where(okt, r + kk * o[:, None], 0.0)
        sse += float(np.sum(r * r))
        count += int(okt.sum())
    if count == 0:
        raise IdentificationError("no valid samples to cross-validate the cutoff")
    return float(np.sqrt(sse / count))


def choose_cutoff(
    trials: Sequence[Trial],
    onsets_s: FloatArray,
    *,
    candidates_hz: Sequence[float] | None = None,
    folds: int = 6,
    window_s: tuple[float, float] = (0.0, 0.5),
) -> CutoffChoice:
    """The candidate cutoff of least held-out force prediction error (module docstring).

    Args:
        trials: One movement each (arm position, force on the arm).
        onsets_s: Onset of each trial [s].
        candidates_hz: Cutoffs tried [Hz]; default :func:`candidate_cutoffs`.
        folds: Cross-validation folds (trial ``i`` in fold ``i % folds``).
        window_s: Times since onset predicted [s].
    """
    T = trials[0].sample_time_s
    cands = candidate_cutoffs(T) if candidates_hz is None else np.asarray(candidates_hz, float)
    if cands.size == 0:
        raise IdentificationError(f"no candidate cutoff below {MAX_FRACTION_OF_RATE / T:g} Hz")
    raw = unfiltered_force(trials, onsets_s, window_s[1])
    err = np.full(cands.size, np.nan)

    def score(i: int) -> None:
        if np.isnan(err[i]):
            err[i] = cross_validated_error(trials, onsets_s, float(cands[i]), folds=folds,
                                           window_s=window_s, raw_force_n=raw)  # fmt: skip

    # Every other candidate, then the neighbours of the best (the error is smooth in the
    # cutoff); the candidates not needed stay NaN in the result.
    for i in range(0, cands.size, 2):
        score(i)
    best = int(np.nanargmin(err))
    for i in (best - 1, best + 1):
        if 0 <= i < cands.size:
            score(i)
    return CutoffChoice(float(cands[int(np.nanargmin(err))]), cands, err)
