"""Metrics against analytic values on synthetic trajectories."""

import math

import numpy as np
import pytest

from coopcarry.metrics import TAU_AT_FRACTION, compute_metrics
from coopcarry.trajectory import MovementPlan, minimum_jerk

DT = 1e-3


def _plan():
    return MovementPlan.from_segments(
        start_s=1.0, start_m=0.0, targets_m=[0.15, 0.0], durations_s=[1.0, 0.8], holds_s=[1.5, 1.0]
    )


def _metrics(x, v, plan, t, f=None):
    xr, vr, _ = plan.evaluate(t)
    return compute_metrics(
        time_s=t,
        object_x_m=x,
        object_v_mps=v,
        ref_x_m=xr,
        ref_v_mps=vr,
        human_force_n=np.zeros_like(t) if f is None else f,
        plan=plan,
    )


def test_tau_at_fraction_is_the_root():
    tau = TAU_AT_FRACTION
    assert 30 * tau**2 * (1 - tau) ** 2 / 1.875 == pytest.approx(0.05, rel=1e-12)


def test_perfect_tracking_gives_zero_error_and_recovers_the_plan():
    plan = _plan()
    t = np.arange(0, 6.0, DT)
    x, v, _ = plan.evaluate(t)
    m = _metrics(x, v, plan, t)
    assert m["summary"]["velocity_rmse_mps"] == 0.0 and m["summary"]["position_rmse_m"] == 0.0
    for mv, got in zip(plan.movements, m["movements"], strict=True):
        assert got["onset_s"] == pytest.approx(mv.start_time_s, abs=2 * DT)
        assert got["duration_s"] == pytest.approx(mv.duration_s, abs=3 * DT)
        assert got["amplitude_m"] == pytest.approx(mv.amplitude_m, abs=1e-4)
        assert got["peak_velocity_ratio"] == pytest.approx(1.0, abs=1e-6)
        assert got["velocity_rms_error_fitted"] < 5e-3


def test_scaled_velocity_has_analytic_normalised_error():
    # v = 1.1 v_ref: the error is 0.1 v_ref, whose RMS over a window of length W containing one
    # movement of duration D is 0.1 (A/D) sqrt(10/7) sqrt(D/W), since
    # int_0^1 (30 tau^2 (1-tau)^2)^2 dtau = 10/7.
    plan = _plan()
    t = np.arange(0, 6.0, DT)
    x, v, _ = plan.evaluate(t)
    m = _metrics(x, 1.1 * v, plan, t)
    mv = plan.movements[0]
    w = plan.movements[1].start_time_s - mv.start_time_s
    expected = 0.1 * (0.15 / 1.0) * math.sqrt(10 / 7) * math.sqrt(1.0 / w) / (1.875 * 0.15 / 1.0)
    assert m["movements"][0]["velocity_rms_error_intended"] == pytest.approx(expected, rel=1e-3)
    assert m["movements"][0]["peak_velocity_ratio"] == pytest.approx(1.1, rel=1e-6)
    rmse = m["summary"]["velocity_rmse_mps"]
    assert rmse == pytest.approx(0.1 * math.sqrt(np.mean(v**2)), rel=1e-12)


def test_late_slow_movement_is_measured():
    plan = _plan()
    t = np.arange(0, 6.0, DT)
    # The object does a 0.12 m movement in 1.3 s starting 0.2 s late, then returns on plan.
    x1, v1, _ = minimum_jerk(t, start_m=0.0, end_m=0.12, duration_s=1.3, t0_s=1.2)
    x, v, _ = plan.evaluate(t)
    first = t < plan.movements[1].start_time_s
    x = np.where(first, x1, x)
    v = np.where(first, v1, v)
    got = _metrics(x, v, plan, t)["movements"][0]
    assert got["onset_s"] == pytest.approx(1.2, abs=2 * DT)
    assert got["duration_s"] == pytest.approx(1.3, abs=3 * DT)
    assert got["amplitude_m"] == pytest.approx(0.12, abs=1e-4)
    assert got["velocity_rms_error_fitted"] < 5e-3  # it *is* minimum jerk, just not the plan's
    assert got["velocity_rms_error_intended"] > 0.1
    assert got["peak_velocity_ratio"] == pytest.approx((0.12 / 1.3) / (0.15 / 1.0), rel=1e-4)


def test_work_and_peak_force():
    plan = _plan()
    t = np.arange(0, 6.0, DT)
    x, v, _ = plan.evaluate(t)
    f = np.full_like(t, 2.0)  # constant 2 N along +x: work = 2 N * displacement
    got = _metrics(x, v, plan, t, f)["movements"]
    assert got[0]["human_work_j"] == pytest.approx(2.0 * 0.15, rel=1e-3)
    assert got[1]["human_work_j"] == pytest.approx(-2.0 * 0.15, rel=1e-3)
    assert got[0]["peak_human_force_n"] == 2.0


def _reference_metrics(t, x, v, xr, vr, f, plan):
    """The definitions written out over whole arrays with boolean masks: a second, plain
    implementation the block-wise accumulator is checked against."""

    def rms(a):
        return float(np.sqrt(np.mean(np.square(a)))) if a.size else math.nan

    out = []
    mvs = plan.movements
    dt = float(t[1] - t[0])
    for j, mv in enumerate(mvs):
        t_hi = mvs[j + 1].start_time_s if j + 1 < len(mvs) else float(t[-1]) + dt
        t_search = mvs[j - 1].end_time_s if j > 0 else 0.0
        win = (t >= mv.start_time_s) & (t < t_hi)
        search = (t >= max(t_search, mv.start_time_s - 0.5)) & (t < t_hi)
        peak_ref = abs(mv.peak_velocity_mps)
        e = {"velocity_rms_error_intended": rms(v[win] - vr[win]) / peak_ref}
        sign = 1.0 if mv.amplitude_m >= 0 else -1.0
        signed_peak = float(np.max(sign * v[win]))
        e["peak_velocity_ratio"] = signed_peak / peak_ref
        e["human_work_j"] = float(np.sum(f[win] * v[win]) * dt)
        e["peak_human_force_n"] = float(np.max(np.abs(f[win])))
        idx = np.flatnonzero(search)
        moving = sign * v[idx] > 0.05 * max(signed_peak, 0.0)
        i_on, i_off = (
            int(idx[np.argmax(moving)]),
            int(idx[len(moving) - 1 - np.argmax(moving[::-1])]),
        )
        duration = (t[i_off] - t[i_on]) / (1.0 - 2.0 * TAU_AT_FRACTION)
        onset = t[i_on] - TAU_AT_FRACTION * duration
        i0 = int(np.clip(np.searchsorted(t, onset), 0, t.size - 1))
        i1 = int(np.clip(np.searchsorted(t, onset + duration), 0, t.size - 1))
        amp = float(x[i1] - x[i0])
        fit = (t >= onset) & (t <= onset + duration)
        _, v_fit, _ = minimum_jerk(t[fit], start_m=0.0, end_m=amp, duration_s=duration, t0_s=onset)
        e.update(onset_s=onset, duration_s=duration, amplitude_m=amp)
        e["velocity_rms_error_fitted"] = rms(v[fit] - v_fit) / (1.875 * abs(amp) / duration)
        out.append(e)
    summary = {
        "velocity_rmse_mps": rms(v - vr),
        "position_rmse_m": rms(x - xr),
        "peak_human_force_n": float(np.max(np.abs(f))),
    }
    return summary, out


@pytest.mark.parametrize("block", [None, 1000, 777, 1])
def test_block_wise_metrics_equal_the_whole_array_definitions(block):
    rng = np.random.default_rng(3)
    plan = _plan()
    t = np.arange(0, 6.0, DT)
    xr, vr, _ = plan.evaluate(t)
    # A late, slow, overshooting follower with noise, a rebound and a human force.
    x, v, _ = MovementPlan.from_segments(
        start_s=1.08, start_m=0.0, targets_m=[0.16, -0.01], durations_s=[1.2, 0.9],
        holds_s=[1.3, 1.0],
    ).evaluate(t)  # fmt: skip
    v = v + 0.002 * rng.standard_normal(t.size)
    f = 5.0 * np.sin(2 * np.pi * 0.4 * t) + 0.1 * rng.standard_normal(t.size)
    got = compute_metrics(
        time_s=t, object_x_m=x, object_v_mps=v, ref_x_m=xr, ref_v_mps=vr, human_force_n=f,
        plan=plan, block=block,
    )  # fmt: skip
    summary, movements = _reference_metrics(t, x, v, xr, vr, f, plan)
    for key, want in summary.items():
        assert got["summary"][key] == pytest.approx(want, rel=1e-12), key
    for g, w in zip(got["movements"], movements, strict=True):
        for key, want in w.items():
            assert g[key] == pytest.approx(want, rel=1e-11, abs=1e-15), key


def test_a_nan_sample_is_not_hidden_by_block_wise_maxima():
    plan = _plan()
    t = np.arange(0, 6.0, DT)
    x, v, _ = plan.evaluate(t)
    f = np.ones_like(t)
    f[4200] = np.nan  # in the second movement's window
    m = _metrics(x, v, plan, t, f)
    assert math.isnan(m["summary"]["peak_human_force_n"])
    assert math.isnan(m["movements"][1]["peak_human_force_n"])
    assert m["movements"][0]["peak_human_force_n"] == 1.0
