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


def summary_errors(
    *, object_x_m: np.ndarray, object_v_mps: np.ndarray, ref_x_m: np.ndarray, ref_v_mps: np.ndarray
) -> dict[str, float]:
    """``velocity_rmse_mps`` and ``position_rmse_m`` over all samples."""
    return {
        "velocity_rmse_mps": rms(object_v_mps - ref_v_mps),
        "position_rmse_m": rms(object_x_m - ref_x_m),
    }


def movement_metrics(
    *,
    time_s: np.ndarray,
    object_x_m: np.ndarray,
    object_v_mps: np.ndarray,
    ref_v_mps: np.ndarray,
    human_force_n: np.ndarray,
    plan: MovementPlan,
) -> list[dict[str, Any]]:
    """Per-movement metrics (see the module docstring), one dict per planned movement."""
    out: list[dict[str, Any]] = []
    mvs = plan.movements
    dt = float(time_s[1] - time_s[0]) if time_s.size > 1 else math.nan
    for j, mv in enumerate(mvs):
        t_lo = mv.start_time_s
        t_hi = mvs[j + 1].start_time_s if j + 1 < len(mvs) else float(time_s[-1]) + dt
        # Search a little before the planned start too: a partner may move early.
        t_search = mvs[j - 1].end_time_s if j > 0 else 0.0
        win = (time_s >= t_lo) & (time_s < t_hi)
        search = (time_s >= max(t_search, t_lo - 0.5)) & (time_s < t_hi)
        entry: dict[str, Any] = {
            "index": j,
            "planned_start_s": mv.start_time_s,
            "planned_duration_s": mv.duration_s,
            "planned_amplitude_m": mv.amplitude_m,
            "planned_peak_velocity_mps": mv.peak_velocity_mps,
        }
        peak_ref = abs(mv.peak_velocity_mps)
        if not win.any() or peak_ref == 0.0:
            out.append(entry)
            continue
        v_win = object_v_mps[win]
        entry["velocity_rms_error_intended"] = rms(v_win - ref_v_mps[win]) / peak_ref
        sign = 1.0 if mv.amplitude_m >= 0 else -1.0
        idx = np.flatnonzero(search)
        signed_peak = float(np.max(sign * v_win))
        moving = sign * object_v_mps[idx] > SPEED_FRACTION * max(signed_peak, 0.0)
        entry["peak_velocity_ratio"] = signed_peak / peak_ref
        entry["human_work_j"] = float(np.sum(human_force_n[win] * v_win) * dt)
        entry["peak_human_force_n"] = float(np.max(np.abs(human_force_n[win])))
        if signed_peak > 0.0 and moving.any():
            i_on, i_off = (
                int(idx[np.argmax(moving)]),
                int(idx[len(moving) - 1 - np.argmax(moving[::-1])]),
            )
            t_on, t_off = float(time_s[i_on]), float(time_s[i_off])
            # Extrapolate threshold crossings to the start/end of a minimum-jerk profile.
            duration = (t_off - t_on) / (1.0 - 2.0 * TAU_AT_FRACTION)
            onset = t_on - TAU_AT_FRACTION * duration
            i0 = int(np.clip(np.searchsorted(time_s, onset), 0, time_s.size - 1))
            i1 = int(np.clip(np.searchsorted(time_s, onset + duration), 0, time_s.size - 1))
            amplitude = float(object_x_m[i1] - object_x_m[i0])
            entry.update(
                onset_s=onset, offset_s=onset + duration, duration_s=duration, amplitude_m=amplitude
            )
            if duration > 0 and amplitude != 0.0:
                fit = (time_s >= onset) & (time_s <= onset + duration)
                _, v_fit, _ = minimum_jerk(
                    time_s[fit], start_m=0.0, end_m=amplitude, duration_s=duration, t0_s=onset
                )
                peak_fit = 1.875 * abs(amplitude) / duration
                entry["velocity_rms_error_fitted"] = rms(object_v_mps[fit] - v_fit) / peak_fit
        out.append(entry)
    return out


def compute_metrics(
    *,
    time_s: np.ndarray,
    object_x_m: np.ndarray,
    object_v_mps: np.ndarray,
    ref_x_m: np.ndarray,
    ref_v_mps: np.ndarray,
    human_force_n: np.ndarray,
    plan: MovementPlan,
) -> dict[str, Any]:
    """``{"summary": ..., "movements": [...]}`` for one run (arrays of equal length, SI units)."""
    summary: dict[str, Any] = summary_errors(
        object_x_m=object_x_m, object_v_mps=object_v_mps, ref_x_m=ref_x_m, ref_v_mps=ref_v_mps
    )
    movements = movement_metrics(
        time_s=time_s,
        object_x_m=object_x_m,
        object_v_mps=object_v_mps,
        ref_v_mps=ref_v_mps,
        human_force_n=human_force_n,
        plan=plan,
    )
    for key in ("velocity_rms_error_intended", "velocity_rms_error_fitted", "peak_velocity_ratio"):
        vals = [m[key] for m in movements if key in m]
        summary[f"mean_{key}"] = float(np.mean(vals)) if vals else math.nan
    summary["samples"] = int(time_s.size)
    summary["peak_human_force_n"] = float(np.max(np.abs(human_force_n))) if time_s.size else 0.0
    return {"summary": summary, "movements": movements}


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
