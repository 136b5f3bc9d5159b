"""Trajectory metrics against minimum jerk (pure numpy; works on any logged run).

Definitions (public contract, ``docs/design.md``, section 7):

* ``summary.velocity_rmse_mps``: RMS over all samples of (object velocity - reference velocity),
  the reference being the leader's intended minimum-jerk plan; ``summary.position_rmse_m`` the
  same for position.
* Per movement ``k`` (window: from the planned start to the next planned start, or the end of
  the record): measured onset and offset where the object's speed crosses 5 % of its own peak
  speed in the movement's direction, extrapolated to the start/end of a minimum-jerk profile
  (a minimum-jerk movement is at 5 % of its peak speed at ``tau = 0.0594`` and
  ``1 - 0.0594``); amplitude (displacement between onset and offset), duration; RMS velocity
  error against (a) the intended movement, normalised by the planned peak speed, and (b) the
  minimum-jerk profile fitted to the measured amplitude, onset and duration (the paper's
  comparison of shapes), normalised by that profile's peak speed ``1.875 |A| / D``;
  peak-velocity ratio, the human's work on the object and the peak human force.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from .trajectory import MovementPlan, minimum_jerk

SPEED_FRACTION = 0.05
"""Onset/offset threshold as a fraction of the movement's measured peak speed."""

#: ``tau`` at which a minimum-jerk speed profile is at SPEED_FRACTION of its peak:
#: root of 16 tau^2 (1 - tau)^2 = SPEED_FRACTION on (0, 0.5).
TAU_AT_FRACTION = 0.5 - math.sqrt(0.25 - math.sqrt(SPEED_FRACTION) / 4.0)


def rms(x: np.ndarray) -> float:
    """Root mean square of ``x`` (NaN for an empty array)."""
    return float(np.sqrt(np.mean(np.square(x)))) if x.size else math.nan


def _nanmax(a: float, b: float) -> float:
    """The larger of two values, NaN if either is (as ``np.max`` over the whole array)."""
    if a != a or b != b:
        return math.nan
    return a if a >= b else b


class MetricsAccumulator:
    """The metrics of one run, accumulated block by block (memory flat in run length).

    Feed the record in time order with :meth:`add`; :meth:`result` gives
    ``{"summary": ..., "movements": [...]}``.  Sums, maxima and counts are accumulated per block
    for the summary and for each movement's window; the object's time, position and velocity are
    kept (24 bytes per sample) for the onset and offset detection and the fitted-profile error of
    each movement, which need the whole window.  The same blocks give the same numbers to the
    last bit, so a run and ``coopcarry inspect`` (which replays the log in the run's blocks)
    agree exactly.

    Args:
        plan: The leader's intended plan (the movement windows).
        expected_samples: How many samples will be added, if known: the kept samples then go
            into arrays of that size, filled in place (no copies when the result is made).
    """

    def __init__(self, plan: MovementPlan, *, expected_samples: int | None = None) -> None:
        self.plan = plan
        cap = int(expected_samples or 0)
        self._store = np.empty((3, cap)) if cap else None
        mvs = plan.movements
        self._lo = [mv.start_time_s for mv in mvs]
        self._hi = [
            mvs[j + 1].start_time_s if j + 1 < len(mvs) else math.inf for j in range(len(mvs))
        ]
        self._sign = [1.0 if mv.amplitude_m >= 0 else -1.0 for mv in mvs]
        k = len(mvs)
        self._n = [0] * k
        self._sq_err_v = [0.0] * k
        self._work = [0.0] * k
        self._peak_f = [0.0] * k
        self._peak_v = [-math.inf] * k
        self._sum_sq_v = 0.0
        self._sum_sq_x = 0.0
        self._peak_force = 0.0
        self._count = 0
        self._t: list[np.ndarray] = []
        self._x: list[np.ndarray] = []
        self._v: list[np.ndarray] = []

    def add(
        self,
        *,
        time_s: np.ndarray,
        object_x_m: np.ndarray,
        object_v_mps: np.ndarray,
        ref_x_m: np.ndarray,
        ref_v_mps: np.ndarray,
        human_force_n: np.ndarray,
    ) -> None:
        """Add the next block of samples (equal-length arrays, SI units, time-ordered)."""
        n = time_s.size
        if n == 0:
            return
        ev = object_v_mps - ref_v_mps
        ex = object_x_m - ref_x_m
        self._sum_sq_v += float(np.dot(ev, ev))
        self._sum_sq_x += float(np.dot(ex, ex))
        self._peak_force = _nanmax(self._peak_force, float(np.max(np.abs(human_force_n))))
        self._count += n
        for j, (lo, hi) in enumerate(zip(self._lo, self._hi, strict=True)):
            a, b = np.searchsorted(time_s, [lo, hi], side="left")
            if b <= a:
                continue
            v = object_v_mps[a:b]
            e = ev[a:b]
            f = human_force_n[a:b]
            self._n[j] += int(b - a)
            self._sq_err_v[j] += float(np.dot(e, e))
            self._work[j] += float(np.dot(f, v))
            self._peak_f[j] = _nanmax(self._peak_f[j], float(np.max(np.abs(f))))
            self._peak_v[j] = _nanmax(self._peak_v[j], float(np.max(self._sign[j] * v)))
        start = self._count - n
        if self._store is not None and start + n <= self._store.shape[1]:
            self._store[0, start : start + n] = time_s
            self._store[1, start : start + n] = object_x_m
            self._store[2, start : start + n] = object_v_mps
        else:
            if self._store is not None:  # more samples than announced: fall back to blocks
                self._t, self._x, self._v = ([self._store[k, :start].copy()] for k in range(3))
                self._store = None
            self._t.append(np.array(time_s, dtype=float))
            self._x.append(np.array(object_x_m, dtype=float))
            self._v.append(np.array(object_v_mps, dtype=float))

    def result(self) -> dict[str, Any]:
        """``{"summary": ..., "movements": [...]}`` of everything added so far."""
        count = self._count
        if self._store is not None:
            time_s, x, v = (self._store[k, :count] for k in range(3))
        else:
            time_s = np.concatenate(self._t) if self._t else np.zeros(0)
            x = np.concatenate(self._x) if self._x else np.zeros(0)
            v = np.concatenate(self._v) if self._v else np.zeros(0)
            self._t, self._x, self._v = [time_s], [x], [v]
        summary: dict[str, Any] = {
            "velocity_rmse_mps": math.sqrt(self._sum_sq_v / count) if count else math.nan,
            "position_rmse_m": math.sqrt(self._sum_sq_x / count) if count else math.nan,
        }
        dt = float(time_s[1] - time_s[0]) if time_s.size > 1 else math.nan
        movements = [self._movement(j, time_s, x, v, dt) for j in range(len(self._lo))]
        for key in (
            "velocity_rms_error_intended",
            "velocity_rms_error_fitted",
            "peak_velocity_ratio",
        ):
            vals = [m[key] for m in movements if key in m]
            summary[f"mean_{key}"] = float(np.mean(vals)) if vals else math.nan
        summary["samples"] = int(count)
        summary["peak_human_force_n"] = self._peak_force
        return {"summary": summary, "movements": movements}

    def _movement(
        self, j: int, time_s: np.ndarray, x: np.ndarray, v: np.ndarray, dt: float
    ) -> dict[str, Any]:
        mvs = self.plan.movements
        mv = mvs[j]
        entry: dict[str, Any] = {
            "index": j,
            "planned_start_s": mv.start_time_s,
            "planned_duration_s": mv.duration_s,
            "planned_amplitude_m": mv.amplitude_m,
            "planned_peak_velocity_mps": mv.peak_velocity_mps,
        }
        peak_ref = abs(mv.peak_velocity_mps)
        n = self._n[j]
        if n == 0 or peak_ref == 0.0:
            return entry
        entry["velocity_rms_error_intended"] = math.sqrt(self._sq_err_v[j] / n) / peak_ref
        sign = self._sign[j]
        signed_peak = self._peak_v[j]
        entry["peak_velocity_ratio"] = signed_peak / peak_ref
        entry["human_work_j"] = self._work[j] * dt
        entry["peak_human_force_n"] = self._peak_f[j]
        # Search a little before the planned start too: a partner may move early.
        t_search = mvs[j - 1].end_time_s if j > 0 else 0.0
        a, b = np.searchsorted(time_s, [max(t_search, mv.start_time_s - 0.5), self._hi[j]])
        moving = sign * v[a:b] > SPEED_FRACTION * max(signed_peak, 0.0)
        if not (signed_peak > 0.0 and moving.any()):
            return entry
        i_on = a + int(np.argmax(moving))
        i_off = a + len(moving) - 1 - int(np.argmax(moving[::-1]))
        t_on, t_off = float(time_s[i_on]), float(time_s[i_off])
        # Extrapolate threshold crossings to the start/end of a minimum-jerk profile.
        duration = (t_off - t_on) / (1.0 - 2.0 * TAU_AT_FRACTION)
        onset = t_on - TAU_AT_FRACTION * duration
        last = time_s.size - 1
        i0 = int(np.clip(np.searchsorted(time_s, onset), 0, last))
        i1 = int(np.clip(np.searchsorted(time_s, onset + duration), 0, last))
        amplitude = float(x[i1] - x[i0])
        entry.update(
            onset_s=onset, offset_s=onset + duration, duration_s=duration, amplitude_m=amplitude
        )
        if duration > 0 and amplitude != 0.0:
            f0 = int(np.searchsorted(time_s, onset, side="left"))
            f1 = int(np.searchsorted(time_s, onset + duration, side="right"))
            tf = time_s[f0:f1]
            _, v_fit, _ = minimum_jerk(
                tf, start_m=0.0, end_m=amplitude, duration_s=duration, t0_s=onset
            )
            peak_fit = 1.875 * abs(amplitude) / duration
            entry["velocity_rms_error_fitted"] = rms(v[f0:f1] - v_fit) / peak_fit
        return entry


def compute_metrics(
    *,
    time_s: np.ndarray,
    object_x_m: np.ndarray,
    object_v_mps: np.ndarray,
    ref_x_m: np.ndarray,
    ref_v_mps: np.ndarray,
    human_force_n: np.ndarray,
    plan: MovementPlan,
    block: int | None = None,
) -> dict[str, Any]:
    """``{"summary": ..., "movements": [...]}`` for whole arrays (equal length, SI units).

    Args:
        block: Feed the accumulator in blocks of this many samples (a run's ``log.chunk_steps``,
            to reproduce its numbers to the last bit); ``None``: one block.
    """
    n = time_s.size
    acc = MetricsAccumulator(plan, expected_samples=n)
    step = n if not block else int(block)
    for a in range(0, max(n, 1), max(step, 1)):
        sl = slice(a, a + step)
        acc.add(
            time_s=time_s[sl],
            object_x_m=object_x_m[sl],
            object_v_mps=object_v_mps[sl],
            ref_x_m=ref_x_m[sl],
            ref_v_mps=ref_v_mps[sl],
            human_force_n=human_force_n[sl],
        )
    return acc.result()


METRICS_SCHEMA = "coopcarry.metrics/1"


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
) -> dict[str, Any]:
    """The ``metrics.json`` document (also what ``coopcarry inspect --json`` prints)."""
    return _finite(
        {
            "schema": METRICS_SCHEMA,
            "scenario": {
                "name": name,
                "sha256": scenario_sha256,
                "seed": seed,
                "leader": leader,
                "law": law,
                "subject": subject,
            },
            "versions": dict(versions),
            **body,
        }
    )
