"""Trajectory metrics from observable signals (pure numpy; works on any logged run).

Contract v2 (``metrics_version = 2``; ``docs/design.md``, section 7).  Every per-movement number
comes from what a lab measures, the object's position and velocity and the forces of the two
partners; the intended plan serves only to cut the record into movement windows and for the
errors named ``..._vs_plan``.

* **Windows** (half-open, ``[start, end)``).  Movement ``j`` is looked at from the middle of
  the hold before it (the first one, and the first of every repeated trial, from half-way
  between its trial's start and its own start, at most 0.5 s before it) to the end of its
  hold.  The **plan window** runs from ``plan.start_s`` to the last movement's planned end plus
  its hold: the summary is computed over it, so it does not depend on ``duration_s``.
* **Fit.**  A least-squares minimum-jerk movement with free onset, duration, start and
  amplitude is fitted to the measured object position over the movement's window
  (:mod:`coopcarry.minjerk_fit`): ``fit.onset_s``, ``fit.duration_s``, ``fit.amplitude_m``.
* ``velocity_error_fitted``: RMS of (object velocity - fitted minimum-jerk velocity) over the
  fitted movement ``[onset, onset + duration]``, divided by the fit's peak speed
  ``1.875 |A| / D``: the paper's comparison of shapes (its Fig. 16), dimensionless.
  ``summary.velocity_error_fitted_mean``, its mean over movements, is the ranking metric.
* ``velocity_error_vs_plan``: RMS of (object velocity - planned velocity) over the movement's
  window, divided by the planned peak speed.
* ``peak_speed_mps`` (largest speed in the planned direction), ``overshoot_m`` (largest
  excursion past the final rest position, the mean over the window's last 0.2 s: over the
  whole hold when it is shorter, the last sample without one),
  ``sparc`` (spectral arc length of the speed over the window, :mod:`coopcarry.smoothness`),
  ``human_work_j`` (integral of human force times object velocity), ``peak_human_force_n``,
  and the paper's load sharing (its eqs. 2-5, :mod:`coopcarry.interaction`):
  ``internal_force_rms_n``, ``internal_force_peak_n`` and ``load_share_human`` (1: the human
  supplies all of the object's inertial force; 0: the robot does); ``rest_velocity_rms_mps``,
  the RMS object velocity over the last quarter of the hold after the movement, where the
  object should be still: a coupled system that oscillates or creeps shows it here
  (``summary.rest_velocity_rms_max_mps``, the largest over movements).
* ``summary.velocity_rmse_vs_plan_mps`` / ``summary.position_rmse_vs_plan_m``: RMS of (object -
  plan) velocity / position over the plan window.
"""

from __future__ import annotations

import copy
import math
from typing import Any

import numpy as np

from .interaction import internal_force, load_share
from .minjerk_fit import fit_minimum_jerk
from .smoothness import sparc
from .trajectory import MovementPlan

SPEED_FRACTION = 0.05
"""Threshold (fraction of the movement's peak speed) of the crossing that starts the fit."""

#: ``tau`` at which a minimum-jerk speed profile is at SPEED_FRACTION of its peak:
#: root of 16 tau^2 (1 - tau)^2 = SPEED_FRACTION on (0, 0.5).
TAU_AT_FRACTION = 0.5 - math.sqrt(0.25 - math.sqrt(SPEED_FRACTION) / 4.0)

#: Length of the end of a movement's window over which its final rest position is averaged [s]
#: (the whole hold when it is shorter).
REST_AVERAGE_S = 0.2

#: Longest look before the first movement's planned start [s].
FIRST_LEAD_S = 0.5

#: Part of each hold (its end) over which the object's residual motion is measured.
REST_TAIL_FRACTION = 0.25

METRICS_VERSION = 2

#: Per-movement keys whose mean over movements the summary reports as ``<key>_mean``.
_MEANS = ("velocity_error_fitted", "velocity_error_vs_plan", "sparc", "overshoot_m")


def rms(x: np.ndarray) -> float:
    """Root mean square of ``x`` (NaN for an empty array)."""
    return float(np.sqrt(np.mean(np.square(x)))) if x.size else math.nan


def movement_windows(plan: MovementPlan) -> list[tuple[float, float]]:
    """``(start_s, end_s)`` of each movement's window (see the module docstring)."""
    out = []
    mvs = plan.movements
    per = plan.per_trial
    for j, mv in enumerate(mvs):
        if j % per == 0:  # a trial's first movement, measured from the trial's start
            lead = mv.start_time_s - (j // per) * plan.trial_period_s
            lo = mv.start_time_s - min(0.5 * lead, FIRST_LEAD_S)
        else:
            lo = mv.start_time_s - 0.5 * mvs[j - 1].hold_s
        out.append((lo, mv.end_time_s + mv.hold_s))
    return out


_COLUMNS = ("t", "x", "v", "xr", "vr", "fh", "fr")


def _sample_time(t: np.ndarray) -> float:
    """The record's sample time [s] from its first two kept samples (NaN with fewer)."""
    return float(t[1] - t[0]) if t.size > 1 else math.nan


class MetricsAccumulator:
    """The metrics of one run, fed block by block (memory bounded by the plan, not the run).

    Feed the record in time order with :meth:`add`; :meth:`result` gives
    ``{"summary": ..., "movements": [...]}``.  Only samples inside the movement windows are kept
    (56 bytes each), so a long run with a short plan costs no more than the plan.  A movement's
    measures are computed as soon as a block reaches past its window (from that window's
    samples, all there by then: the numbers do not depend on the block sizes), so most of the
    work is done while the run goes on: in a sweep on threads, while another batch steps.

    Args:
        plan: The leader's intended plan (the movement windows).
    """

    def __init__(self, plan: MovementPlan) -> None:
        self.plan = plan
        self._windows = movement_windows(plan)
        self._keep = (
            (min(w[0] for w in self._windows), plan.window_end_s) if plan.movements else (0, 0)
        )
        self._parts: list[tuple[np.ndarray, ...]] = []
        self._count = 0
        self._measured: dict[int, dict[str, Any]] = {}  # movements whose windows are complete

    def add(
        self,
        *,
        time_s: np.ndarray,
        object_x_m: np.ndarray,
        object_v_mps: np.ndarray,
        ref_x_m: np.ndarray,
        ref_v_mps: np.ndarray,
        human_force_n: np.ndarray,
        robot_force_n: np.ndarray,
    ) -> None:
        """Add the next block of samples (equal-length arrays, SI units, time-ordered).

        ``human_force_n`` and ``robot_force_n`` are the two partners' forces on the object along
        +x, as measured (the F/T sensor's human-force estimate and the motor force).
        """
        self._count += int(time_s.size)
        a, b = np.searchsorted(time_s, self._keep)  # windows are half-open: [start, end)
        if b > a:
            cols = (time_s, object_x_m, object_v_mps, ref_x_m, ref_v_mps, human_force_n,
                    robot_force_n)  # fmt: skip
            self._parts.append(tuple(np.array(c[a:b], dtype=float) for c in cols))
        j = len(self._measured)
        if time_s.size and j < len(self._windows) and float(time_s[-1]) >= self._windows[j][1]:
            # Samples come in time order: the windows ending at or before this block's last
            # sample hold every sample they will ever hold.
            arrays = self._arrays()
            dt = _sample_time(arrays["t"])
            while j < len(self._windows) and float(time_s[-1]) >= self._windows[j][1]:
                try:
                    self._measured[j] = self._movement(j, arrays, dt)
                except Exception:  # measured (and raised) again by result(), as without this
                    break
                j += 1

    def _arrays(self) -> dict[str, np.ndarray]:
        if not self._parts:
            return {k: np.zeros(0) for k in _COLUMNS}
        if len(self._parts) > 1:
            self._parts = [tuple(np.concatenate(c) for c in zip(*self._parts, strict=True))]
        return dict(zip(_COLUMNS, self._parts[0], strict=True))

    def result(self) -> dict[str, Any]:
        """``{"summary": ..., "movements": [...]}`` of everything added so far, and for a plan of
        repeated trials ``"trials"``: the summary of each trial's movements over its own plan
        window (``trial``, 0-based, and ``first_movement`` name it)."""
        a = self._arrays()
        dt = _sample_time(a["t"])
        movements = [
            copy.deepcopy(self._measured[j]) if j in self._measured else self._movement(j, a, dt)
            for j in range(len(self._windows))
        ]
        out: dict[str, Any] = {
            "summary": {
                **self._summary(a, dt, movements, self.plan.movements),
                "samples": int(self._count),
            },
            "movements": movements,
        }
        plan = self.plan
        if plan.trials > 1:
            n = plan.per_trial
            out["trials"] = [
                {
                    "trial": k,
                    "first_movement": k * n,
                    **self._summary(a, dt, movements[k * n : (k + 1) * n], plan.trial_movements(k)),
                }
                for k in range(plan.trials)
            ]
        return out

    def _summary(
        self, a: dict[str, np.ndarray], dt: float, movements: list[dict[str, Any]], planned: Any
    ) -> dict[str, Any]:
        """The summary of ``movements`` (their entries) over the window of the planned ones."""
        t = a["t"]
        end = planned[-1].end_time_s + planned[-1].hold_s if planned else 0.0
        i0, i1 = np.searchsorted(t, [planned[0].start_time_s if planned else 0.0, end])
        w = slice(int(i0), int(i1))
        fh, fr = a["fh"][w], a["fr"][w]
        summary: dict[str, Any] = {}
        for key in _MEANS:
            summary[f"{key}_mean"] = _mean_all([m[key] for m in movements if key in m],
                                               len(movements))  # fmt: skip
        ratios = [
            m["peak_speed_mps"] / abs(m["planned_peak_velocity_mps"])
            for m in movements
            if "peak_speed_mps" in m
        ]
        durations = [
            m["fit"]["duration_s"] / m["planned_duration_s"] for m in movements if "fit" in m
        ]
        rest = [m["rest_velocity_rms_mps"] for m in movements if "rest_velocity_rms_mps" in m]
        summary.update(
            rest_velocity_rms_max_mps=_max_all(rest, len(movements)),
            velocity_rmse_vs_plan_mps=rms(a["v"][w] - a["vr"][w]),
            position_rmse_vs_plan_m=rms(a["x"][w] - a["xr"][w]),
            peak_speed_ratio_vs_plan_mean=_mean_all(ratios, len(movements)),
            duration_ratio_vs_plan_mean=_mean_all(durations, len(movements)),
            human_work_j=float(np.sum(fh * a["v"][w]) * dt) if fh.size else math.nan,
            peak_human_force_n=float(np.max(np.abs(fh))) if fh.size else math.nan,
            internal_force_rms_n=rms(internal_force(fh, fr)),
            load_share_human=load_share(fh, fr),
            plan_window_s=[float(t[i0]) if i1 > i0 else math.nan, end],
        )
        return summary

    def _movement(self, j: int, a: dict[str, np.ndarray], dt: float) -> dict[str, Any]:
        mv = self.plan.movements[j]
        lo, hi = self._windows[j]
        entry: dict[str, Any] = {
            "index": j,
            "planned_start_s": mv.start_time_s,
            "planned_duration_s": mv.duration_s,
            "planned_amplitude_m": mv.amplitude_m,
            "planned_peak_velocity_mps": mv.peak_velocity_mps,
            "window_s": [lo, hi],
        }
        t = a["t"]
        i0, i1 = (int(i) for i in np.searchsorted(t, [lo, hi]))
        if i1 - i0 < 8 or mv.amplitude_m == 0.0:
            return entry
        tw, x, v = t[i0:i1], a["x"][i0:i1], a["v"][i0:i1]
        fh, fr = a["fh"][i0:i1], a["fr"][i0:i1]
        sign = 1.0 if mv.amplitude_m > 0 else -1.0
        peak = float(np.max(sign * v))
        entry["velocity_error_vs_plan"] = rms(v - a["vr"][i0:i1]) / abs(mv.peak_velocity_mps)
        entry["peak_speed_mps"] = peak
        # the final rest position: the mean over the hold's last REST_AVERAGE_S (all of a
        # shorter hold; the last sample without one), never over the movement itself
        n_rest = max(1, round(min(REST_AVERAGE_S, mv.hold_s) / dt))
        final = float(np.mean(x[-n_rest:]))
        entry["overshoot_m"] = max(0.0, float(np.max(sign * (x - final))))
        entry["sparc"] = sparc(np.abs(v), 1.0 / dt)
        entry["human_work_j"] = float(np.dot(fh, v)) * dt
        entry["peak_human_force_n"] = float(np.max(np.abs(fh)))
        fi = internal_force(fh, fr)
        entry["internal_force_rms_n"] = rms(fi)
        entry["internal_force_peak_n"] = float(np.max(np.abs(fi)))
        entry["load_share_human"] = load_share(fh, fr)
        r0 = int(np.searchsorted(tw, hi - REST_TAIL_FRACTION * mv.hold_s))
        if r0 < tw.size:  # (no hold: r0 is past the window's last sample)
            entry["rest_velocity_rms_mps"] = rms(v[r0:])
        start = fit_start(tw, sign * v, dt)
        if start is None:
            return entry  # no motion in the planned direction: nothing to fit
        fit = fit_minimum_jerk(tw, x, onset_guess_s=start[0], duration_guess_s=start[1])
        entry["fit"] = {
            "onset_s": fit.onset_s,
            "duration_s": fit.duration_s,
            "amplitude_m": fit.amplitude_m,
            "start_m": fit.start_m,
            "residual_rms_m": fit.residual_rms_m,
            "converged": fit.converged,
        }
        inside = (tw >= fit.onset_s) & (tw <= fit.end_s)
        if fit.amplitude_m != 0.0 and inside.any():
            _, v_fit = fit.evaluate(tw[inside])
            entry["velocity_error_fitted"] = rms(v[inside] - v_fit) / fit.peak_speed_mps
        return entry


def fit_start(time_s: np.ndarray, speed_mps: np.ndarray, dt_s: float) -> tuple[float, float] | None:
    """Where the minimum-jerk fit starts: ``(onset_s, duration_s)`` from the first and last
    samples above SPEED_FRACTION of the peak of ``speed_mps`` (the velocity in the planned
    direction), extrapolated to the ends of a minimum-jerk profile that crosses the threshold
    there (at ``tau = TAU_AT_FRACTION`` and ``1 - TAU_AT_FRACTION``).  Exact, to a sample, for a
    minimum-jerk movement; the least-squares fit does not depend on it.  ``None`` without motion
    in the planned direction."""
    peak = float(np.max(speed_mps))
    moving = speed_mps > SPEED_FRACTION * peak
    if not (peak > 0.0 and moving.any()):
        return None
    t_on = float(time_s[int(np.argmax(moving))])
    t_off = float(time_s[len(moving) - 1 - int(np.argmax(moving[::-1]))])
    duration = max((t_off - t_on) / (1.0 - 2.0 * TAU_AT_FRACTION), 2 * dt_s)
    return t_on - TAU_AT_FRACTION * duration, duration


def _max_all(values: list[float], n: int) -> float:
    """Largest of ``values`` if there is one per movement, else NaN."""
    return max(values) if len(values) == n and n else math.nan


def _mean_all(values: list[float], n: int) -> float:
    """Mean of ``values`` if there is one per movement and all are finite, else NaN."""
    if len(values) != n or n == 0 or not all(math.isfinite(v) for v in values):
        return math.nan
    return float(np.mean(values))


def compute_metrics(
    *,
    time_s: np.ndarray,
    object_x_m: np.ndarray,
    object_v_mps: np.ndarray,
    ref_x_m: np.ndarray,
    ref_v_mps: np.ndarray,
    human_force_n: np.ndarray,
    robot_force_n: np.ndarray,
    plan: MovementPlan,
) -> dict[str, Any]:
    """``{"summary": ..., "movements": [...]}`` for whole arrays (equal length, SI units)."""
    acc = MetricsAccumulator(plan)
    acc.add(
        time_s=time_s,
        object_x_m=object_x_m,
        object_v_mps=object_v_mps,
        ref_x_m=ref_x_m,
        ref_v_mps=ref_v_mps,
        human_force_n=human_force_n,
        robot_force_n=robot_force_n,
    )
    return acc.result()


METRICS_SCHEMA = "coopcarry.metrics/2"


def _finite(obj: Any) -> Any:
    """JSON-safe copy: non-finite floats become ``None``."""
    if isinstance(obj, dict):
        return {k: _finite(v) for k, v in obj.items()}
    if isinstance(obj, list):
        return [_finite(v) for v in obj]
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def metrics_document(
    *,
    name: str,
    scenario_sha256: str,
    seed: int,
    leader: str,
    law: str,
    subject: str,
    versions: dict[str, str],
    body: dict[str, Any],
    faults: list[dict[str, Any]] | None = None,
) -> dict[str, Any]:
    """The ``metrics.json`` document (also what ``coopcarry inspect --json`` prints).

    ``faults``: the fault detections the controller reacted to (:func:`coopcarry.faults.
    detections`); with any, ``status`` is ``"degraded"``, else ``"complete"``.
    """
    faults = list(faults or [])
    return _finite(
        {
            "schema": METRICS_SCHEMA,
            "metrics_version": METRICS_VERSION,
            "status": "degraded" if faults else "complete",
            "scenario": {
                "name": name,
                "sha256": scenario_sha256,
                "seed": seed,
                "leader": leader,
                "law": law,
                "subject": subject,
            },
            "versions": dict(versions),
            "faults": faults,
            **body,
        }
    )
