"""Trials of one movement each, movement-onset detection and alignment at onset."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .errors import IdentificationError
from .regressor import UNIFORM_SAMPLING_RTOL, central_derivatives, lowpass, sample_time

FloatArray = NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class Trial:
    """One recorded movement: uniformly sampled time, arm position and force on the arm.

    Attributes:
        time_s: Sample times, shape ``(N,)`` [s].
        position_m: Arm position, shape ``(N,)`` [m] (any origin; alignment subtracts the
            position at onset).
        force_n: Force acting on the arm, shape ``(N,)`` [N].
    """

    time_s: FloatArray
    position_m: FloatArray
    force_n: FloatArray

    def __post_init__(self) -> None:
        t = np.asarray(self.time_s, dtype=float)
        x = np.asarray(self.position_m, dtype=float)
        f = np.asarray(self.force_n, dtype=float)
        if t.ndim != 1 or x.shape != t.shape or f.shape != t.shape:
            raise IdentificationError(
                "Trial arrays must be 1-D of equal length, got shapes "
                f"{t.shape}, {x.shape}, {f.shape}"
            )
        sample_time(t)  # validates uniform sampling
        object.__setattr__(self, "time_s", t)
        object.__setattr__(self, "position_m", x)
        object.__setattr__(self, "force_n", f)

    @property
    def sample_time_s(self) -> float:
        """Sample time [s]."""
        return sample_time(self.time_s)


def detect_onset(
    trial: Trial,
    *,
    threshold_mps: float = 0.02,
    floor_mps: float = 2e-4,
    rest_samples: int = 10,
    cutoff_hz: float | None = 30.0,
    filter_order: int = 4,
) -> float:
    """Movement onset: where the speed first exceeds a threshold, refined backwards.

    Detection: ``i1`` is the first sample whose speed, from the zero-phase low-pass filtered
    position, exceeds ``threshold_mps`` (robust to noise). Refinement: from ``i1`` walk back
    on the *unfiltered* central-difference speed (the zero-phase filter would smear the start
    of the movement tens of milliseconds backwards in time) to the last run of
    ``rest_samples`` consecutive samples at or below the floor ``max(floor_mps, 5 * sigma)``,
    ``sigma`` being a robust (MAD) estimate of the unfiltered speed's spread before ``i1``;
    the onset is the last sample of that run (the last sample at rest). Requiring a run, not a
    single sample, ignores velocity zero crossings of an oscillation after the start.

    Accuracy: the result is late by the time the movement needs to exceed the floor (or, for
    quantised position, one quantum): for a pure minimum-jerk start (x ≈ 10 A t³/tf³) and a
    1 µm quantum, ``(1e-6 tf³ / (10 A))^(1/3)`` = 14 ms for 0.11 m in 1.4 s, 5 ms for 0.19 m
    in 0.4 s. On the unit tests' trials (minimum jerk plus a 2-15 Hz perturbation, 1 µm
    quantisation, noise-free position) it is 0 to 8 ms late, about 2 ms on average. With a
    noisy position the floor, hence the lag, grows with the noise. Give onsets explicitly
    when they are known (e.g. from the robot's command).

    Args:
        trial: The movement.
        threshold_mps: Detection threshold on the filtered speed [m/s].
        floor_mps: Lowest rest floor on the unfiltered speed [m/s].
        rest_samples: Consecutive samples at or below the floor that count as rest.
        cutoff_hz: Low-pass cutoff for the detection [Hz]; ``None`` for none.
        filter_order: Butterworth order of the single pass.

    Returns:
        Onset time [s], one of ``trial.time_s`` (the first sample if no rest run is found).

    Raises:
        IdentificationError: If the filtered speed never exceeds the threshold.
    """
    if rest_samples < 1:
        raise IdentificationError(f"rest_samples must be >= 1, got {rest_samples}")
    T = trial.sample_time_s
    x = trial.position_m - trial.position_m[0]
    _, v, _ = central_derivatives(
        x, sample_time_s=T, cutoff_hz=cutoff_hz, filter_order=filter_order
    )
    above = np.flatnonzero(np.abs(v) > threshold_mps)
    if above.size == 0:
        raise IdentificationError(
            f"no movement: the filtered speed never exceeds threshold_mps={threshold_mps} "
            f"(max {np.nanmax(np.abs(v)):.3g} m/s)"
        )
    i1 = int(above[0])
    _, v_raw, _ = central_derivatives(x, sample_time_s=T)
    speed = np.abs(v_raw)
    before = speed[1:i1]
    sigma = 1.4826 * float(np.median(np.abs(before - np.median(before)))) if before.size else 0.0
    floor = max(floor_mps, 5.0 * sigma)
    run = 0
    i0 = 0
    for i in range(i1 - 1, 0, -1):
        run = run + 1 if speed[i] <= floor else 0
        if run >= rest_samples:
            i0 = i + rest_samples - 1
            break
    return float(trial.time_s[i0])


@dataclass(frozen=True, eq=False)
class AlignedTrials:
    """Trials resampled on a common grid of time since onset.

    Attributes:
        time_since_onset_s: Grid ``j * T``, shape ``(J,)`` [s].
        position_m: Filtered position minus the position at onset, shape ``(n_trials, J)`` [m].
        velocity_mps: Shape ``(n_trials, J)`` [m/s].
        acceleration_mps2: Shape ``(n_trials, J)`` [m/s²].
        force_n: Force on the arm, shape ``(n_trials, J)`` [N].
        onsets_s: Onset of each trial in its own time base, shape ``(n_trials,)`` [s].
        sample_time_s: Grid spacing ``T`` [s].

    Samples outside a trial's record are NaN.
    """

    time_since_onset_s: FloatArray
    position_m: FloatArray
    velocity_mps: FloatArray
    acceleration_mps2: FloatArray
    force_n: FloatArray
    onsets_s: FloatArray
    sample_time_s: float

    @property
    def valid(self) -> NDArray[np.bool_]:
        """Samples with all signals finite, shape ``(n_trials, J)``."""
        return (
            np.isfinite(self.position_m)
            & np.isfinite(self.velocity_mps)
            & np.isfinite(self.acceleration_mps2)
            & np.isfinite(self.force_n)
        )


def align_trials(
    trials: Sequence[Trial],
    *,
    onsets_s: ArrayLike | None = None,
    cutoff_hz: float | None = 30.0,
    filter_order: int = 4,
    filter_force: bool = True,
    horizon_s: float | None = None,
    threshold_mps: float = 0.02,
) -> AlignedTrials:
    """Differentiate each trial and resample it at ``onset + j * T``.

    Derivatives are central differences of the zero-phase filtered position (see
    :func:`coopcarry.identification.regressor.central_derivatives`), computed on each trial's
    own samples and linearly interpolated to the grid (exact when the onset is a sample time).

    Args:
        trials: Trials with a common sample time.
        onsets_s: Onset per trial [s]; ``None`` detects them (:func:`detect_onset` with
            ``threshold_mps`` and its default filter).
        cutoff_hz: Low-pass cutoff for the position [Hz]; ``None`` for no filter.
        filter_order: Butterworth order of the single pass.
        filter_force: Filter the force with the same filter (default: raw force).
        horizon_s: Length of the grid after onset [s]; default the longest trial after onset.
        threshold_mps: Onset detection threshold [m/s].

    Raises:
        IdentificationError: No trials, mixed sample times, wrong number of onsets, or an onset
            outside its trial.
    """
    if len(trials) == 0:
        raise IdentificationError("need at least one trial")
    periods = np.array([tr.sample_time_s for tr in trials])
    T = float(periods[0])
    if np.max(np.abs(periods - T)) > UNIFORM_SAMPLING_RTOL * T:
        raise IdentificationError(f"trials must share one sample time, got {np.unique(periods)}")
    if onsets_s is None:
        onsets = np.array([detect_onset(tr, threshold_mps=threshold_mps) for tr in trials])
    else:
        onsets = np.asarray(onsets_s, dtype=float).reshape(-1)
        if onsets.size != len(trials):
            raise IdentificationError(f"got {onsets.size} onsets for {len(trials)} trials")
    for i, (tr, t0) in enumerate(zip(trials, onsets, strict=True)):
        if not tr.time_s[0] <= t0 < tr.time_s[-1]:
            raise IdentificationError(
                f"onset {t0} s of trial {i} is outside its record "
                f"[{tr.time_s[0]}, {tr.time_s[-1]}] s"
            )
    if horizon_s is None:
        horizon_s = max(float(tr.time_s[-1] - t0) for tr, t0 in zip(trials, onsets, strict=True))
    J = int(np.floor(horizon_s / T + 1e-9)) + 1
    grid = np.arange(J, dtype=float) * T
    shape = (len(trials), J)
    xs, vs, accs, fs = (np.full(shape, np.nan) for _ in range(4))
    for i, (tr, t0) in enumerate(zip(trials, onsets, strict=True)):
        x, v, a = central_derivatives(
            tr.position_m - tr.position_m[0],
            sample_time_s=T,
            cutoff_hz=cutoff_hz,
            filter_order=filter_order,
        )
        f = tr.force_n
        if filter_force and cutoff_hz is not None:
            f = lowpass(f, sample_time_s=T, cutoff_hz=cutoff_hz, order=filter_order)
        tq = t0 + grid
        x0 = float(np.interp(t0, tr.time_s, x))
        for out, sig in ((xs, x - x0), (vs, v), (accs, a), (fs, f)):
            out[i] = np.interp(tq, tr.time_s, sig, left=np.nan, right=np.nan)
    return AlignedTrials(grid, xs, vs, accs, fs, onsets, T)
