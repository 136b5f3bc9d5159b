r"""From records (time, position, force on the arm) to impedance estimates: the steps the CLI runs.

**Records and movements.** A record may hold several movements (a testbed run goes forward and
back). Every estimator works per movement (:func:`coopcarry.identification.segmentation.
segment_movements`), because eq. 9 measures :math:`x` from the start of the movement and the
arm's impedance schedule restarts with each movement:

* recursive estimators (``ff``, ``kf``, ``ng``, ``ug``) and ``batch`` are restarted at the first
  sample of each movement's segment (fresh :math:`\theta_0, P_0`) with :math:`x` relative to
  that sample, which lies in the rest before the movement; a record with one movement is one
  segment starting at its first sample, i.e. :math:`x` relative to the first sample, as the CSV
  contract says. Running one estimator across a whole record instead would carry the first
  movement's estimate and, worse, its position origin into the next (the return movement starts
  0.11-0.19 m away from the first one's origin, which a stiffness of a few hundred N/m turns into
  tens of newtons of spurious force). Every input sample still gets one output row.
* ``ensemble`` treats each movement of each record as one trial, aligned at its impedance onset
  (:func:`coopcarry.identification.segmentation.detect_impedance_onset`, then
  :func:`refine_onsets` against the ensemble profile; or the ``onset_s`` given, then each
  record is one movement) with one fitted stiffness origin per trial
  (:func:`coopcarry.identification.origin.ensemble_with_origins`).

**Filtering.** The physical regressor differentiates a low-pass filtered position; the default
cutoff is 30 Hz for the recursive estimators and ``batch`` (their memory already averages). The
ensemble takes its model from the data (:func:`identify_ensemble`): a grip compliance and a
force-channel skew (:mod:`.grip`, :mod:`.skew`), then the cutoff by cross-validation
(:mod:`.bandwidth`), then the onsets again on the corrected positions. The force is filtered
with the same filter as the position, which keeps the equation exact.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from ..minjerk_fit import fit_minimum_jerk
from .bandwidth import CutoffChoice, candidate_cutoffs, choose_cutoff
from .batch import batch_least_squares
from .errors import IdentificationError
from .grip import RIGID, Grip, GripEstimate, arm_trial, estimate_grip
from .origin import OriginFit, ensemble_with_origins
from .parametric import ProposedModelFit, fit_proposed_model_aligned, hac_lag_samples
from .recursive import make_estimator, running_condition
from .regressor import (
    arx_to_physical,
    central_derivatives,
    lowpass,
    paper_regressor,
    physical_regressor,
)
from .segmentation import (
    Movement,
    movement_onset_estimates,
    movement_onsets,
    segment_movements,
)
from .skew import deskewed
from .trials import AlignedTrials, Trial, align_trials

FloatArray = NDArray[np.float64]

RECURSIVE_METHODS = ("ff", "kf", "ng", "ug")
METHODS = (*RECURSIVE_METHODS, "batch", "ensemble")
#: Default tuning of each recursive method: λ, R1, γ, γ (the estimator classes' defaults).
DEFAULT_TUNING = {"ff": 0.98, "kf": 1e-2, "ng": 0.5, "ug": 1e-2}
DEFAULT_CUTOFF_HZ = {"recursive": 30.0}
#: Cutoff at which the grip compliance is searched [Hz] (capped by the candidate cutoffs).
GRIP_PROBE_CUTOFF_HZ = 64.0
#: Lowest cutoff of the impedance-onset detector [Hz]; it runs again at the chosen cutoff.
DETECTOR_CUTOFF_HZ = 30.0
INITIAL_DETECTOR_CUTOFF_HZ = 30.0
#: Searches of grip and skew again at the onsets and stiffness origins of the previous fit
#: (stopping early when the model does not change).
GRIP_REFINEMENTS = 1

#: Largest force-channel skew searched, either way [samples].
MAX_SKEW_SAMPLES = 3


@dataclass(frozen=True, eq=False)
class SampleEstimates:
    """Per-sample estimates of one record (recursive methods and ``batch``).

    Attributes:
        time_s: Shape ``(N,)`` [s].
        segment: Movement index of each sample, shape ``(N,)``.
        time_since_onset_s: Time since the segment's onset, shape ``(N,)`` [s]; the onset is
            the ``onset_s`` given or the detected impedance onset (NaN if none was found).
        coefficients: Raw estimates, shape ``(N, 3)``: ``[a1, a2, a3]`` [N/m] (paper) or
            ``[m, c, k]`` (physical).
        physical: ``[m, c, k]`` [kg, N s/m, N/m], shape ``(N, 3)``; NaN where undefined.
        condition_number: Condition number of the column-scaled information matrix, shape
            ``(N,)`` (``inf`` while singular).
        condition_number_raw: The same unscaled, shape ``(N,)``.
        onsets_s: Onset per segment [s].
    """

    time_s: FloatArray
    segment: NDArray[np.int64]
    time_since_onset_s: FloatArray
    coefficients: FloatArray
    physical: FloatArray
    condition_number: FloatArray
    condition_number_raw: FloatArray
    onsets_s: FloatArray


@dataclass(frozen=True, eq=False)
class EnsembleEstimates:
    """Ensemble estimate across the movements of several records.

    Attributes:
        fit: Ensemble result and fitted origins.
        onsets_s: Onset of each trial in its record's time base [s].
        record_index: Record of each trial.
        aligned: The trials as the final ensemble used them (aligned at ``onsets_s``,
            filtered; positions relative to each trial's position at onset).
        cutoff_hz: Low-pass cutoff that was used [Hz].
        grip: Grip compliance the positions were corrected for (:data:`~.grip.RIGID`: none).
        cutoff_choice: The cross-validation that chose ``cutoff_hz`` (``None`` if given).
        grip_estimate: The search that found ``grip`` (``None`` if given).
        detected_onsets_s: Onsets as the detector found them, before the ensemble's
            re-alignment (``None`` with ``onset_s`` given).
        skew_samples: Force-channel skew corrected for [samples] (positive: force late);
            ``grip_estimate`` holds the search when it was estimated.
        onset_interval_s: 95 % interval of each onset [s], shape ``(n, 2)``: the detector's
            interval (:func:`~.segmentation.impedance_onset`) moved with the re-alignment
            (``None`` with ``onset_s`` given).
    """

    fit: OriginFit
    onsets_s: FloatArray
    record_index: NDArray[np.int64]
    aligned: AlignedTrials
    cutoff_hz: float
    grip: Grip = RIGID
    cutoff_choice: CutoffChoice | None = None
    grip_estimate: GripEstimate | None = None
    detected_onsets_s: FloatArray | None = None
    skew_samples: int = 0
    onset_interval_s: FloatArray | None = None


def fit_proposed(
    est: EnsembleEstimates, *, fit_window_s: tuple[float, float] = (0.04, 1.0)
) -> ProposedModelFit:
    """Fit the paper's "proposed model" (constant m, exponentially decaying c and k with one
    time constant) to the trials of an ensemble estimate, with each trial's fitted stiffness
    origin applied (:func:`coopcarry.identification.parametric.fit_proposed_model_aligned`).

    The window starts at 40 ms: the ensemble's low-pass filter (6 Hz by default) smears the
    force step where the arm's schedule starts over about that long, and the exponential model
    cannot follow the smear (on the 18-run acceptance set, a window from 0 returns c0 = -9.6
    N s/m for a true 35; from 40 ms, 32.7). The 95 % intervals are statistical only: the
    filter's bias is larger (k0 +18 %, tau -11 % on that set).

    Returns:
        :class:`coopcarry.identification.parametric.ProposedModelFit` with 95 % intervals.
    """
    al = est.aligned
    shifted = replace(al, position_m=al.position_m - est.fit.origins_m[:, None])
    lag = hac_lag_samples(est.cutoff_hz, al.sample_time_s)
    return fit_proposed_model_aligned(shifted, fit_window_s=fit_window_s, hac_lag_samples=lag)


def _segments(record: Trial, onset_s: float | None) -> tuple[list[Movement], FloatArray]:
    n = record.time_s.size
    if onset_s is not None:
        if not record.time_s[0] <= onset_s < record.time_s[-1]:
            raise IdentificationError(
                f"onset {onset_s} s is outside the record [{record.time_s[0]}, "
                f"{record.time_s[-1]}] s"
            )
        return [Movement(0, n, 0, n, 1)], np.array([onset_s])
    moves = segment_movements(record.time_s, record.position_m)
    return moves, movement_onsets(record, moves, cutoff_hz=INITIAL_DETECTOR_CUTOFF_HZ)


def identify_samples(
    record: Trial,
    *,
    method: str,
    regressor: Literal["paper", "physical"] = "physical",
    tuning: float | None = None,
    p0: float = 1e4,
    cutoff_hz: float | None = None,
    onset_s: float | None = None,
    detect_onsets: bool = True,
) -> SampleEstimates:
    """Run a recursive method or ``batch`` over each movement of a record.

    Args:
        record: Time, position and force on the arm.
        method: ``ff``, ``kf``, ``ng``, ``ug`` or ``batch``.
        regressor: ``paper`` (eqs. 10-11) or ``physical``.
        tuning: λ (ff), R1 (kf) or γ (ng, ug); default :data:`DEFAULT_TUNING`.
        p0: Initial covariance scale (ff, kf).
        cutoff_hz: Position/force low-pass of the physical regressor [Hz]; default 30 Hz;
            the paper regressor is used unfiltered.
        onset_s: Onset time; the record is then one movement.
        detect_onsets: Locate impedance onsets (only for ``time_since_onset_s``); without,
            the segment's kinematic start is used.
    """
    if method not in (*RECURSIVE_METHODS, "batch"):
        raise IdentificationError(f"unknown method {method!r}; valid: {', '.join(METHODS)}")
    t, x, f = record.time_s, record.position_m, record.force_n
    N = t.size
    if onset_s is not None or detect_onsets:
        moves, onsets = _segments(record, onset_s)
    else:
        moves = segment_movements(t, x)
        onsets = np.array([t[m.moving_start] for m in moves])
    coef = np.full((N, 3), np.nan)
    cond = np.full(N, np.nan)
    cond_raw = np.full(N, np.nan)
    segment = np.zeros(N, dtype=np.int64)
    since = np.full(N, np.nan)
    cut = DEFAULT_CUTOFF_HZ["recursive"] if cutoff_hz is None else cutoff_hz
    for i, mv in enumerate(moves):
        sl = slice(mv.start, mv.stop)
        segment[sl] = i
        since[sl] = t[sl] - onsets[i]
        if regressor == "paper":
            data = paper_regressor(time_s=t[sl], position_m=x[sl], force_n=f[sl])
        else:
            data = physical_regressor(time_s=t[sl], position_m=x[sl], force_n=f[sl], cutoff_hz=cut)
        if method == "batch":
            res = batch_least_squares(data.phi, data.y)
            coef[sl] = res.theta
            cond[sl], cond_raw[sl] = res.cond_scaled, res.cond_raw
        else:
            arg = DEFAULT_TUNING[method] if tuning is None else tuning
            est = make_estimator(method, arg, p0=p0)
            rr = est.run(data.phi, data.y, conditioning=False)
            coef[sl] = rr.theta
            lam = est.info_forgetting
            c_raw, c_s = running_condition(data.phi, data.valid, forgetting=lam)
            cond[sl], cond_raw[sl] = c_s, c_raw
    if regressor == "paper":
        phys = arx_to_physical(coef, sample_time_s=record.sample_time_s)
    else:
        phys = coef.copy()
    return SampleEstimates(t, segment, since, coef, phys, cond, cond_raw, onsets)


def identify_ensemble(
    records: Sequence[Trial],
    *,
    onset_s: float | None = None,
    cutoff_hz: float | None = None,
    horizon_s: float = 1.0,
    window: int = 0,
    origin_window_s: tuple[float, float] = (0.0, 0.5),
    refine_iterations: int = 15,
    refine_max_shift_s: float = 0.03,
    grip: Grip | None = None,
    skew_samples: int | None = None,
) -> EnsembleEstimates:
    """Ensemble estimate over every movement of every record (module docstring).

    Steps, each skipped when its result is given: (1) impedance onsets detected at 30 Hz;
    (2) grip compliance and force-channel skew searched with the movements aligned at those
    onsets and at their minimum-jerk onsets, the alignment whose best model explains the force
    better kept (:func:`~.grip.estimate_grip`); (3) positions corrected, the cutoff chosen by
    cross-validation (:func:`~.bandwidth.choose_cutoff`); (4) onsets detected again on the
    corrected positions at the chosen cutoff (at least 30 Hz) with 95 % intervals, re-aligned
    against the ensemble profile (:func:`refine_onsets`), and a fit; (5) when the grip or skew
    was searched, searched again at that fit's onsets and stiffness origins and, if the model
    changed, steps (3)-(4) again (:data:`GRIP_REFINEMENTS`).

    Args:
        records: Records with a common sample time.
        onset_s: Onset time of every record (each record is then one movement); ``None``
            locates the impedance onset of each movement.
        cutoff_hz: Low-pass of position and force [Hz]; ``None`` chooses it by
            cross-validation (:func:`~.bandwidth.choose_cutoff`).
        horizon_s: Length of the output grid after onset [s] (cut to the data).
        window: Pooling half-width [samples].
        origin_window_s: Times since onset that fit the stiffness origins [s].
        refine_iterations: Most rounds of :func:`refine_onsets` after detection (not with
            ``onset_s``); stops early when no onset moves. Each round re-fits the ensemble:
            on 18 testbed runs the onsets' spread falls from 10 ms (detection) to 3 ms.
        refine_max_shift_s: Largest onset shift per round [s].
        grip: Grip compliance to correct the positions for; ``None`` estimates it
            (:func:`~.grip.estimate_grip`), :data:`~.grip.RIGID` for none.
        skew_samples: Samples by which the force channel is late (:func:`~.skew.deskewed`);
            ``None`` estimates it with the grip (:func:`~.grip.estimate_grip`).
    """
    trials: list[Trial] = []
    onsets: list[float] = []
    owner: list[int] = []
    moves_all: list[Movement] = []
    for r, rec in enumerate(records):
        try:
            moves, ons = _segments(rec, onset_s)
        except IdentificationError as exc:
            exc.record = r  # which input: the caller names its file
            raise
        for mv, on in zip(moves, ons, strict=True):
            sl = slice(mv.start, mv.stop)
            trials.append(Trial(rec.time_s[sl], rec.position_m[sl], rec.force_n[sl]))
            onsets.append(float(on))
            owner.append(r)
            moves_all.append(mv)
    if len(trials) < 4:
        raise IdentificationError(
            f"the ensemble needs at least 4 movements in all, got {len(trials)}: give more "
            "records, or identify this one with --method batch or a recursive method (ff, kf)"
        )
    longest = max(float(tr.time_s[-1]) - on for tr, on in zip(trials, onsets, strict=True))
    horizon = min(horizon_s, longest)
    ons = np.array(onsets)
    search = grip is None or skew_samples is None
    skews = (
        tuple(range(-MAX_SKEW_SAMPLES, MAX_SKEW_SAMPLES + 1))
        if skew_samples is None
        else (int(skew_samples),)
    )
    grip_est: GripEstimate | None = None
    if search:
        # Grip and skew, with the trials aligned at the impedance onsets detected so far and,
        # when detecting, also at the minimum-jerk onsets of their motion: on a compliant grip
        # the detector, which assumes a rigid one, can be tens of ms off; on an arm whose
        # impedance starts a reaction time after the motion the kinematic alignment is
        # inconsistent. The alignment whose best model explains the force better wins.
        alignments = [ons] if onset_s is not None else [ons, _kinematic_onsets(trials, moves_all)]
        searched = [_search_channel_model(trials, o, skews, grip, origin_window_s)
                    for o in alignments]  # fmt: skip
        grip_est = min(searched, key=lambda g: g.residual_rms_n)
        model = (grip if grip is not None else grip_est.grip, grip_est.skew_samples)
    else:
        assert grip is not None and skew_samples is not None
        model = (grip, int(skew_samples))

    def fit_at(model: tuple[Grip, int], start_s: FloatArray) -> _Pass:
        return _fit_pass(
            trials, moves_all, start_s, grip=model[0], skew_samples=model[1],
            cutoff_hz=cutoff_hz, detect=onset_s is None, horizon_s=horizon, window=window,
            origin_window_s=origin_window_s, refine_iterations=refine_iterations,
            refine_max_shift_s=refine_max_shift_s,
        )  # fmt: skip

    state = fit_at(model, ons)
    for _ in range(GRIP_REFINEMENTS if search else 0):
        # Search again at this fit's onsets and stiffness origins: the first search aligned the
        # movements at onsets found without a grip and fitted origins without one, which
        # biases it (18 testbed runs: 26 kN/m, 1.2 ms and a false one-sample skew at the first
        # search; 22.5 kN/m, 3.4 ms and no skew at the second; scene grip 20 kN/m, 3 ms).
        grip_est = _search_channel_model(trials, state.onsets_s, skews, grip, origin_window_s,
                                         origins_m=state.fit.origins_m)  # fmt: skip
        new_model = (grip if grip is not None else grip_est.grip, grip_est.skew_samples)
        if new_model == model:
            break
        model = new_model
        state = fit_at(model, state.onsets_s)
    return EnsembleEstimates(
        state.fit, state.onsets_s, np.array(owner, dtype=np.int64), state.aligned,
        state.cutoff_hz, model[0], state.cutoff_choice, grip_est, state.detected_onsets_s,
        model[1], state.onset_interval_s,
    )  # fmt: skip


@dataclass(frozen=True, eq=False)
class _Pass:
    """One pass of :func:`identify_ensemble` at a fixed grip and skew."""

    fit: OriginFit
    onsets_s: FloatArray
    aligned: AlignedTrials
    cutoff_hz: float
    cutoff_choice: CutoffChoice | None
    detected_onsets_s: FloatArray | None
    onset_interval_s: FloatArray | None


def _kinematic_onsets(trials: Sequence[Trial], moves: Sequence[Movement]) -> FloatArray:
    """The onset of a least-squares minimum-jerk fit to each movement's position (free onset,
    duration and amplitude; a zero-mean perturbation only adds to the residual)."""
    out = []
    for tr, mv in zip(trials, moves, strict=True):
        t = tr.time_s
        i0 = min(max(mv.moving_start - mv.start, 0), t.size - 1)
        i1 = min(max(mv.moving_stop - mv.start, i0 + 1), t.size - 1)
        dur = float(t[i1] - t[i0])
        fit = fit_minimum_jerk(t, tr.position_m, onset_guess_s=float(t[i0]) - 0.1 * dur,
                               duration_guess_s=1.2 * dur)  # fmt: skip
        out.append(float(np.clip(fit.onset_s, t[1], t[-2])))
    return np.array(out)


def _search_channel_model(
    trials: Sequence[Trial],
    onsets_s: FloatArray,
    skews: Sequence[int],
    grip: Grip | None,
    origin_window_s: tuple[float, float],
    origins_m: FloatArray | None = None,
) -> GripEstimate:
    """Grip and skew of least residual at the probe cutoff (a given grip: the skew alone), at
    the stiffness origins ``origins_m``; ``None`` fits them without a grip."""
    probe = min(GRIP_PROBE_CUTOFF_HZ, float(candidate_cutoffs(trials[0].sample_time_s)[-1]))
    if origins_m is None:
        corrected = trials if grip is None else [arm_trial(tr, grip) for tr in trials]
        al0 = align_trials(corrected, onsets_s=onsets_s, cutoff_hz=probe,
                           horizon_s=origin_window_s[1])  # fmt: skip
        origins_m = ensemble_with_origins(al0, fit_window_s=origin_window_s).origins_m
    # A given grip is applied inside the search, to the force as each skew pairs it with the
    # position (applied before, to the force as recorded, it shifted the skew found).
    return estimate_grip(trials, onsets_s, cutoff_hz=probe, origins_m=origins_m, skews=skews,
                         grip=grip)  # fmt: skip


def _fit_pass(
    raw: Sequence[Trial],
    moves: Sequence[Movement],
    onsets_s: FloatArray,
    *,
    grip: Grip,
    skew_samples: int,
    cutoff_hz: float | None,
    detect: bool,
    horizon_s: float,
    window: int,
    origin_window_s: tuple[float, float],
    refine_iterations: int,
    refine_max_shift_s: float,
) -> _Pass:
    """Correct for grip and skew, choose the cutoff, detect and re-align the onsets, fit."""
    trials = [arm_trial(deskewed(tr, skew_samples), grip) for tr in raw]
    ons = np.asarray(onsets_s, dtype=float)
    choice: CutoffChoice | None = None
    if cutoff_hz is None:
        choice = choose_cutoff(trials, ons)
        cut = choice.cutoff_hz
    else:
        cut = float(cutoff_hz)
    detected = None
    spread = None
    if detect:
        # Detect again on the arm's positions, as sharp as the data allow.
        det_cut = max(DETECTOR_CUTOFF_HZ, cut)
        ests = [
            movement_onset_estimates(tr, [Movement(0, tr.time_s.size, mv.moving_start - mv.start,
                                                   mv.moving_stop - mv.start, mv.direction)],
                                     cutoff_hz=det_cut)[0]
            for tr, mv in zip(trials, moves, strict=True)
        ]  # fmt: skip
        ons = np.array([e.onset_s for e in ests])
        spread = np.array([[e.low_s - e.onset_s, e.high_s - e.onset_s] for e in ests])
        detected = ons.copy()
    aligned = align_trials(trials, onsets_s=ons, cutoff_hz=cut, horizon_s=horizon_s)
    fit = ensemble_with_origins(aligned, fit_window_s=origin_window_s, window=window)
    if detect:
        kept = [filtered_signals(tr, cut) for tr in trials] if refine_iterations else None
        for _ in range(refine_iterations):
            new = refine_onsets(
                trials, ons, fit, cutoff_hz=cut, max_shift_s=refine_max_shift_s,
                fit_window_s=origin_window_s, filtered=kept,
            )  # fmt: skip
            if np.array_equal(new, ons):
                break
            ons = new
            aligned = align_trials(trials, onsets_s=ons, cutoff_hz=cut, horizon_s=horizon_s)
            fit = ensemble_with_origins(aligned, fit_window_s=origin_window_s, window=window)
    interval = None
    if spread is not None and detected is not None:
        # The re-aligned onsets share the detectors' median offset; its uncertainty (the
        # standard error of a median, 1.2533 sigma / sqrt(n), sigma from the MAD of the
        # detections about the alignment) and half a sample (the truth lies between samples)
        # widen each detection's own interval.
        d = detected - ons
        mad = 1.4826 * float(np.median(np.abs(d - np.median(d))))
        half = 1.96 * 1.2533 * mad / np.sqrt(d.size) + 0.5 * trials[0].sample_time_s
        interval = ons[:, None] + spread + np.array([-half, half])
    return _Pass(fit, ons, aligned, cut, choice, detected, interval)


def filtered_signals(tr: Trial, cutoff_hz: float) -> tuple[FloatArray, ...]:
    """A trial's low-passed position (from its first sample), velocity, acceleration and force
    as :func:`refine_onsets` compares them."""
    T = tr.sample_time_s
    x, v, a = central_derivatives(
        tr.position_m - tr.position_m[0], sample_time_s=T, cutoff_hz=cutoff_hz
    )
    return x, v, a, lowpass(tr.force_n, sample_time_s=T, cutoff_hz=cutoff_hz)


def refine_onsets(
    trials: Sequence[Trial],
    onsets_s: FloatArray,
    fit: OriginFit,
    *,
    cutoff_hz: float,
    max_shift_s: float = 0.03,
    fit_window_s: tuple[float, float] = (0.0, 0.5),
    filtered: Sequence[tuple[FloatArray, ...]] | None = None,
) -> FloatArray:
    r"""Shift each trial's onset to best match the ensemble profile (template alignment).

    For each trial and each shift :math:`\delta` of its onset within ``max_shift_s`` (whole
    samples), the force residual against the current profile :math:`(m, c, k)(t)` on
    ``fit_window_s``, with the trial's origin re-fitted in closed form, is evaluated; the
    shift of least residual wins. The median shift is removed: alignment fixes the onsets only
    relative to each other, the absolute onset stays the detector's (the median, so one
    detection that is tens of ms off does not move every onset).

    Args:
        trials: One movement each.
        onsets_s: Current onsets [s] (sample times).
        fit: Ensemble fit at those onsets.
        cutoff_hz: Low-pass used for the fit [Hz].
        max_shift_s: Largest shift tried [s].
        fit_window_s: Times since onset compared [s].
        filtered: :func:`filtered_signals` of each trial, when the caller keeps them across
            rounds (they do not depend on the onsets).

    Returns:
        The refined onsets [s].
    """
    ens = fit.ensemble
    g = ens.time_since_onset_s
    sel = (g >= fit_window_s[0]) & (g <= fit_window_s[1])
    m, c, k = ens.mass_kg[sel], ens.damping_nspm[sel], ens.stiffness_npm[sel]
    good = np.isfinite(m) & np.isfinite(c) & np.isfinite(k)
    j = np.flatnonzero(sel)
    T = trials[0].sample_time_s
    w = round(max_shift_s / T)
    shifts = np.zeros(len(trials))
    for i, (tr, on) in enumerate(zip(trials, onsets_s, strict=True)):
        x, v, a, f = filtered[i] if filtered is not None else filtered_signals(tr, cutoff_hz)
        i0 = round((on - tr.time_s[0]) / T)
        # Every shift at once: rows are shifts d = -w..w, columns the compared times.
        ds = np.arange(-w, w + 1)
        keep = (i0 + ds >= 1) & (i0 + ds + j[-1] < tr.time_s.size - 1)
        if not keep.any():
            continue
        ds = ds[keep]
        idx = i0 + ds[:, None] + j[None, :]
        r0 = f[idx] - m * a[idx] - c * v[idx] - k * (x[idx] - x[i0 + ds][:, None])
        ok = good[None, :] & np.isfinite(r0)
        kk = np.where(ok, k[None, :], 0.0)
        rr = np.where(ok, r0, 0.0)
        kk2 = np.einsum("dj,dj->d", kk, kk)
        o = np.where(kk2 > 0.0, -np.einsum("dj,dj->d", kk, rr) / np.where(kk2 > 0, kk2, 1.0), 0.0)
        cost = np.einsum("dj,dj->d", rr + kk * o[:, None], rr + kk * o[:, None])
        shifts[i] = ds[int(np.argmin(cost))]  # the first of equal costs, as a loop would
    shifts -= np.round(np.median(shifts))
    return np.asarray(onsets_s + shifts * T, dtype=float)
