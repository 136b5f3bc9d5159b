"""Metrics (contract v2) against analytic values on synthetic trajectories."""

import math

import numpy as np
import pytest

from coopcarry.metrics import (
    METRICS_SCHEMA,
    METRICS_VERSION,
    MetricsAccumulator,
    compute_metrics,
    fit_start,
    metrics_document,
    movement_windows,
    rms,
)
from coopcarry.smoothness import sparc
from coopcarry.trajectory import MovementPlan, minimum_jerk

DT = 1e-3


def _plan():
    return MovementPlan.from_segments(
        start_s=1.0, start_m=0.0, targets_m=[0.15, 0.0], durations_s=[1.0, 0.8], holds_s=[1.5, 1.0]
    )


def _metrics(x, v, plan, t, fh=None, fr=None, **kw):
    xr, vr, _ = plan.evaluate(t)
    zero = np.zeros_like(t)
    return compute_metrics(
        time_s=t, object_x_m=x, object_v_mps=v, ref_x_m=xr, ref_v_mps=vr,
        human_force_n=zero if fh is None else fh, robot_force_n=zero if fr is None else fr,
        plan=plan, **kw,
    )  # fmt: skip


def test_windows_run_from_mid_hold_to_the_end_of_the_hold():
    plan = _plan()  # movements at 1.0-2.0 (hold 1.5) and 3.5-4.3 (hold 1.0)
    assert movement_windows(plan) == [(0.5, 3.5), (3.5 - 0.75, 5.3)]
    assert plan.window_end_s == pytest.approx(5.3)


def test_perfect_tracking_gives_zero_error_and_the_fit_recovers_the_plan():
    plan = _plan()
    t = np.arange(0, 6.0, DT)
    x, v, _ = plan.evaluate(t)
    m = _metrics(x, v, plan, t)
    s = m["summary"]
    assert s["velocity_rmse_vs_plan_mps"] == 0.0 and s["position_rmse_vs_plan_m"] == 0.0
    assert s["duration_ratio_vs_plan_mean"] == pytest.approx(1.0, abs=1e-6)
    for mv, got in zip(plan.movements, m["movements"], strict=True):
        assert got["fit"]["onset_s"] == pytest.approx(mv.start_time_s, abs=1e-6)
        assert got["fit"]["duration_s"] == pytest.approx(mv.duration_s, abs=1e-6)
        assert got["fit"]["amplitude_m"] == pytest.approx(mv.amplitude_m, abs=1e-9)
        assert got["velocity_error_fitted"] < 1e-5
        assert got["velocity_error_vs_plan"] == 0.0
        assert got["overshoot_m"] == pytest.approx(0.0, abs=1e-12)
        assert got["peak_speed_mps"] == pytest.approx(abs(mv.peak_velocity_mps), rel=1e-5)


def test_scaled_velocity_has_the_analytic_error_over_the_plan_window():
    # v = 1.1 v_ref: the error is 0.1 v_ref. A minimum-jerk movement has int v^2 dt = (10/7) A^2/D,
    # so over a window of length W the RMS is 0.1 sqrt(sum_j (10/7) A_j^2 / D_j / W).
    plan = _plan()
    t = np.arange(0, 8.0, DT)
    x, v, _ = plan.evaluate(t)
    m = _metrics(x, 1.1 * v, plan, t)
    w_plan = plan.window_end_s - 1.0
    energy = sum(10 / 7 * mv.amplitude_m**2 / mv.duration_s for mv in plan.movements)
    want = 0.1 * math.sqrt(energy / w_plan)
    assert m["summary"]["velocity_rmse_vs_plan_mps"] == pytest.approx(want, rel=2e-3)
    for (lo, hi), mv, got in zip(
        movement_windows(plan), plan.movements, m["movements"], strict=True
    ):
        a, d = abs(mv.amplitude_m), mv.duration_s
        per = 0.1 * math.sqrt(10 / 7 * a**2 / d / (hi - lo)) / (1.875 * a / d)
        assert got["velocity_error_vs_plan"] == pytest.approx(per, rel=2e-3)
        assert got["peak_speed_mps"] == pytest.approx(1.1 * 1.875 * a / d, rel=1e-5)


def test_the_summary_does_not_depend_on_the_record_length():
    plan = _plan()
    docs = []
    for duration in (6.0, 60.0):
        t = np.arange(0, duration, DT)
        x, v, _ = plan.evaluate(t)
        docs.append(_metrics(x, 0.9 * v, plan, t, fh=np.full_like(t, 1.0))["summary"])
    short, long = docs
    assert {k: v for k, v in short.items() if k != "samples"} == {
        k: v for k, v in long.items() if k != "samples"
    }
    assert long["samples"] == 60_000


def test_a_late_slow_movement_is_fitted_not_the_plan():
    plan = _plan()
    t = np.arange(0, 6.0, DT)
    # The object does a 0.12 m movement in 1.3 s starting 0.2 s late, then returns on plan.
    x1, v1, _ = minimum_jerk(t, start_m=0.0, end_m=0.12, duration_s=1.3, t0_s=1.2)
    x, v, _ = plan.evaluate(t)
    first = t < plan.movements[1].start_time_s
    x, v = np.where(first, x1, x), np.where(first, v1, v)
    got = _metrics(x, v, plan, t)["movements"][0]
    assert got["fit"]["onset_s"] == pytest.approx(1.2, abs=1e-5)
    assert got["fit"]["duration_s"] == pytest.approx(1.3, abs=1e-5)
    assert got["fit"]["amplitude_m"] == pytest.approx(0.12, abs=1e-7)
    assert got["velocity_error_fitted"] < 1e-4  # it *is* minimum jerk, just not the plan's
    assert got["velocity_error_vs_plan"] > 0.1


def test_a_rebound_after_the_movement_neither_lengthens_it_nor_spoils_its_shape():
    # A 0.19 m / 0.8 s minimum-jerk movement followed by a damped 2.5 Hz rebound of 8 mm: a
    # speed-threshold end rule would take the rebound for part of the movement.
    plan = MovementPlan.from_segments(
        start_s=1.0, start_m=0.0, targets_m=[0.19], durations_s=[0.8], holds_s=[2.0]
    )
    t = np.arange(0, 4.0, DT)
    x, v, _ = plan.evaluate(t)
    after = np.clip(t - 1.8, 0.0, None)
    bump = 0.008 * np.exp(-after / 0.25) * np.sin(2 * np.pi * 2.5 * after)
    dbump = (
        0.008
        * np.exp(-after / 0.25)
        * (
            2 * np.pi * 2.5 * np.cos(2 * np.pi * 2.5 * after)
            - np.sin(2 * np.pi * 2.5 * after) / 0.25
        )
    )
    x, v = x + bump, v + np.where(t > 1.8, dbump, 0.0)
    got = _metrics(x, v, plan, t)["movements"][0]
    assert got["fit"]["duration_s"] == pytest.approx(0.8, rel=0.05)
    assert got["fit"]["onset_s"] == pytest.approx(1.0, abs=0.02)
    assert got["velocity_error_fitted"] < 0.1
    assert got["overshoot_m"] == pytest.approx(float(np.max(bump)), rel=0.02)


def test_the_fit_survives_position_noise():
    plan = _plan()
    t = np.arange(0, 6.0, DT)
    x, v, _ = plan.evaluate(t)
    rng = np.random.default_rng(4)
    got = _metrics(x + 5e-4 * rng.standard_normal(t.size), v, plan, t)["movements"]
    for mv, g in zip(plan.movements, got, strict=True):
        assert g["fit"]["onset_s"] == pytest.approx(mv.start_time_s, abs=5e-3)
        assert g["fit"]["duration_s"] == pytest.approx(mv.duration_s, abs=1e-2)


def test_work_peak_force_and_load_share():
    plan = _plan()
    t = np.arange(0, 6.0, DT)
    x, v, a = plan.evaluate(t)
    mass = 7.0
    fh = np.full_like(t, 2.0)  # a constant 2 N along +x: work = 2 N * displacement
    got = _metrics(x, v, plan, t, fh=fh)["movements"]
    assert got[0]["human_work_j"] == pytest.approx(2.0 * 0.15, rel=1e-3)
    assert got[1]["human_work_j"] == pytest.approx(-2.0 * 0.15, rel=1e-3)
    assert got[0]["peak_human_force_n"] == 2.0
    # The human supplies all of the inertial force, the robot nothing: share 1, no internal force.
    m = _metrics(x, v, plan, t, fh=mass * a, fr=np.zeros_like(t))
    assert m["summary"]["load_share_human"] == pytest.approx(1.0, abs=1e-12)
    assert m["summary"]["internal_force_rms_n"] == 0.0
    # The robot supplies a third along the motion: the human's share is 2/3.
    m = _metrics(x, v, plan, t, fh=mass * a * 2 / 3, fr=mass * a / 3)
    assert m["summary"]["load_share_human"] == pytest.approx(2 / 3, abs=1e-12)
    # The robot brakes with a force of half the human's: they push against each other.
    m = _metrics(x, v, plan, t, fh=2 * mass * a, fr=-mass * a)
    assert m["summary"]["internal_force_rms_n"] == pytest.approx(
        float(np.sqrt(np.mean((mass * a[(t >= 1.0) & (t < 5.3)]) ** 2))), rel=1e-9
    )
    assert m["summary"]["load_share_human"] == pytest.approx(1.0, abs=1e-12)


@pytest.mark.parametrize("block", [1, 777, 1000, 3000])  # 3000: exactly two blocks
def test_blocks_do_not_change_a_bit(block):
    rng = np.random.default_rng(3)
    plan = _plan()
    t = np.arange(0, 6.0, DT)
    xr, vr, _ = plan.evaluate(t)
    x, v, _ = MovementPlan.from_segments(
        start_s=1.08, start_m=0.0, targets_m=[0.16, -0.01], durations_s=[1.2, 0.9],
        holds_s=[1.3, 1.0],
    ).evaluate(t)  # fmt: skip
    v = v + 0.002 * rng.standard_normal(t.size)
    fh = 5.0 * np.sin(2 * np.pi * 0.4 * t) + 0.1 * rng.standard_normal(t.size)
    fr = -3.0 * np.sin(2 * np.pi * 0.4 * t + 0.3)
    whole = _metrics(x, v, plan, t, fh=fh, fr=fr)
    acc = MetricsAccumulator(plan)
    for a in range(0, t.size, block):
        s = slice(a, a + block)
        acc.add(time_s=t[s], object_x_m=x[s], object_v_mps=v[s], ref_x_m=xr[s], ref_v_mps=vr[s],
                human_force_n=fh[s], robot_force_n=fr[s])  # fmt: skip
        if a <= 3500 < a + block:  # a look mid-run (the first movement measured, the second not)
            early = acc.result()
            early["movements"][0]["fit"]["onset_s"] = -1.0  # what a caller does with its copy
    assert acc.result() == whole


def test_a_nan_sample_is_not_hidden():
    plan = _plan()
    t = np.arange(0, 6.0, DT)
    x, v, _ = plan.evaluate(t)
    f = np.ones_like(t)
    f[4200] = np.nan  # in the second movement's window only
    m = _metrics(x, v, plan, t, fh=f)
    assert math.isnan(m["summary"]["peak_human_force_n"])
    assert math.isnan(m["movements"][1]["peak_human_force_n"])
    assert m["movements"][0]["peak_human_force_n"] == 1.0


def test_a_movement_that_does_not_happen_has_no_fit_and_a_nan_mean():
    plan = _plan()
    t = np.arange(0, 6.0, DT)
    x, v, _ = plan.evaluate(t)
    second = t >= 3.0
    x, v = np.where(second, 0.15, x), np.where(second, 0.0, v)  # stays at 0.15 m
    m = _metrics(x, v, plan, t)
    assert "velocity_error_fitted" in m["movements"][0]
    assert m["movements"][1]["peak_speed_mps"] == 0.0 and "fit" not in m["movements"][1]
    assert math.isnan(m["summary"]["velocity_error_fitted_mean"])


def test_rest_velocity_is_the_rms_over_the_end_of_each_hold():
    plan = _plan()  # holds 1.5 s after 2.0 s and 1.0 s after 4.3 s
    t = np.arange(0, 6.0, DT)
    x, v, _ = plan.evaluate(t)
    assert _metrics(x, v, plan, t)["summary"]["rest_velocity_rms_max_mps"] == 0.0
    # A sustained 4 Hz oscillation of 10 mm/s amplitude from 1.5 s on: the last quarter of
    # either hold sees RMS 10 / sqrt(2) mm/s (whole periods: 0.375 s and 0.25 s at 4 Hz).
    wob = np.where(t >= 1.5, 0.01 * np.sin(2 * np.pi * 4.0 * t), 0.0)
    m = _metrics(x, v + wob, plan, t)
    for got in m["movements"]:
        assert got["rest_velocity_rms_mps"] == pytest.approx(0.01 / math.sqrt(2), rel=1e-2)
    assert m["summary"]["rest_velocity_rms_max_mps"] == pytest.approx(0.01 / math.sqrt(2), rel=1e-2)


def test_each_trial_of_a_repeated_plan_is_summarised_as_that_trial_alone():
    """``trials[k]`` of a plan repeated three times, 6 s apart, equals the summary of the same
    samples with a plan of that trial alone (built independently, from its own start), and the
    trial with an error (the second, slowed down) is the one that reports it."""
    one = MovementPlan.from_segments(
        start_s=1.0, start_m=0.0, targets_m=[0.15, 0.0], durations_s=[1.0, 0.8], holds_s=[1.5, 1.6]
    )  # the last hold's middle is before the next trial's 0.5 s lead: windows must not use it
    plan = one.repeated(3, 6.0)
    assert plan.trials == 3 and len(plan.movements) == 6
    assert plan.movements[2].start_time_s == pytest.approx(7.0)
    t = np.arange(0, 18.0, DT)
    x, v, _ = plan.evaluate(t)
    slow = (t >= 6.0) & (t < 12.0)
    x = np.where(slow, 0.9 * x, x)
    v = np.where(slow, 0.9 * v, v)
    m = _metrics(x, v, plan, t)
    assert [tr["trial"] for tr in m["trials"]] == [0, 1, 2]
    assert [tr["first_movement"] for tr in m["trials"]] == [0, 2, 4]
    for k, tr in enumerate(m["trials"]):
        alone = MovementPlan.from_segments(
            start_s=1.0 + 6.0 * k, start_m=0.0, targets_m=[0.15, 0.0], durations_s=[1.0, 0.8],
            holds_s=[1.5, 1.6],
        )  # fmt: skip
        ref = _metrics(x, v, alone, t)["summary"]
        for key, val in ref.items():
            if key == "samples":
                continue
            assert tr[key] == pytest.approx(val, nan_ok=True), (k, key)
    errs = [tr["velocity_rmse_vs_plan_mps"] for tr in m["trials"]]
    assert errs[0] == pytest.approx(0.0, abs=1e-12) and errs[2] == pytest.approx(0.0, abs=1e-12)
    assert errs[1] > 0.01
    assert "trials" not in _metrics(*one.evaluate(t)[:2], one, t)


def test_the_fitted_error_is_the_velocity_error_over_the_fit_divided_by_its_peak_speed():
    """Position exactly minimum jerk (so the fit is the plan) and the velocity channel off by a
    known constant during the movements: velocity_error_fitted = delta / (1.875 A / D) for each
    movement, the paper's normalised shape error, here with two different amplitudes."""
    plan = _plan()
    t = np.arange(0, 6.0, DT)
    x, v, _ = plan.evaluate(t)
    delta = 0.01
    moving = np.zeros_like(t, dtype=bool)
    for mv in plan.movements:
        moving |= (t >= mv.start_time_s - 0.01) & (t <= mv.end_time_s + 0.01)
    m = _metrics(x, np.where(moving, v + delta, v), plan, t)
    errors = []
    for mv, got in zip(plan.movements, m["movements"], strict=True):
        peak = 1.875 * abs(mv.amplitude_m) / mv.duration_s
        fit = got["fit"]
        assert 1.875 * abs(fit["amplitude_m"]) / fit["duration_s"] == pytest.approx(peak, rel=1e-6)
        assert got["velocity_error_fitted"] == pytest.approx(delta / peak, rel=1e-3)
        errors.append(got["velocity_error_fitted"])
    assert m["summary"]["velocity_error_fitted_mean"] == pytest.approx(np.mean(errors), rel=1e-12)
    assert errors[0] != pytest.approx(errors[1], rel=0.1)  # 0.15 m in 1 s vs 0.15 m in 0.8 s


def test_each_movement_entry_has_the_contracts_keys_and_plan_values():
    plan = _plan()
    t = np.arange(0, 6.0, DT)
    x, v, _ = plan.evaluate(t)
    m = _metrics(x, v, plan, t)
    for j, (mv, (lo, hi), got) in enumerate(
        zip(plan.movements, movement_windows(plan), m["movements"], strict=True)
    ):
        assert got["index"] == j and got["planned_start_s"] == mv.start_time_s
        assert got["planned_amplitude_m"] == mv.amplitude_m and got["window_s"] == [lo, hi]
        for key in (
            "sparc",
            "internal_force_rms_n",
            "internal_force_peak_n",
            "load_share_human",
            "human_work_j",
            "peak_human_force_n",
            "overshoot_m",
            "peak_speed_mps",
        ):
            assert key in got, key  # fmt: skip
        assert set(got["fit"]) == {"onset_s", "duration_s", "amplitude_m", "start_m",
                                   "residual_rms_m", "converged"}  # fmt: skip
        assert got["planned_duration_s"] == mv.duration_s
        assert got["planned_peak_velocity_mps"] == mv.peak_velocity_mps
        assert got["fit"]["converged"] is True
        assert got["fit"]["start_m"] == pytest.approx(mv.start_m, abs=1e-9)
        assert got["fit"]["residual_rms_m"] < 1e-9


def test_the_metrics_document_wraps_the_body_with_its_identity_and_no_nan():
    body = {"summary": {"a": math.nan, "b": 1.5}, "movements": [{"c": [math.inf, 2.0]}]}
    versions = {"coopcarry": "1.0", "mujoco": "4.0.1"}
    doc = metrics_document(name="exp2", scenario_sha256="ab" * 32, seed=7, leader="ofc",
                           law="proposed", subject="s3", versions=versions, body=body)  # fmt: skip
    assert doc == {
        "schema": METRICS_SCHEMA,
        "metrics_version": METRICS_VERSION,
        "status": "complete",
        "scenario": {
            "name": "exp2",
            "sha256": "ab" * 32,
            "seed": 7,
            "leader": "ofc",
            "law": "proposed",
            "subject": "s3",
        },
        "versions": versions,
        "faults": [],
        "summary": {"a": None, "b": 1.5},
        "movements": [{"c": [None, 2.0]}],
    }
    assert (METRICS_SCHEMA, METRICS_VERSION) == ("coopcarry.metrics/2", 2)
    assert doc["versions"] is not versions  # a copy: the caller's dict may change later
    assert math.isnan(body["summary"]["a"])  # the body itself is left alone
    fault = {"kind": "spike", "t_s": 1.25, "value": math.nan}
    degraded = metrics_document(name="exp2", scenario_sha256="", seed=0, leader="", law="",
                                subject="", versions={}, body={}, faults=[fault])  # fmt: skip
    assert degraded["status"] == "degraded"
    assert degraded["faults"] == [{"kind": "spike", "t_s": 1.25, "value": None}]


def test_rms_of_nothing_is_nan_and_of_something_its_definition():
    assert math.isnan(rms(np.zeros(0)))
    assert rms(np.array([3.0, -4.0])) == pytest.approx(math.sqrt(12.5), rel=1e-15)


def test_a_repeated_trial_with_a_short_lead_is_looked_at_from_half_its_lead():
    """Trials 4 s apart whose movement starts 0.4 s into the trial: each trial's first window
    opens 0.2 s before its movement (half the lead, under the 0.5 s cap), in every trial."""
    one = MovementPlan.from_segments(
        start_s=0.4, start_m=0.0, targets_m=[0.1, 0.0], durations_s=[1.0, 1.0], holds_s=[0.6, 1.0]
    )
    windows = movement_windows(one.repeated(2, 4.0))
    assert windows[0][0] == pytest.approx(0.2) and windows[2][0] == pytest.approx(4.2)
    assert windows[1][0] == pytest.approx(2.0 - 0.3) and windows[3][0] == pytest.approx(5.7)


def test_the_summary_reports_speed_duration_work_force_and_its_window():
    """v = 1.1 v_plan with the position on plan, a 2 N force along the motion: the peak-speed
    ratio is 1.1, the duration ratio 1, the work 2 N x 1.1 x the 0.3 m travelled, and the plan
    window runs from the first sample at the plan's start to the last hold's end."""
    plan = _plan()
    t = np.arange(0, 6.0, DT)
    x, v, _ = plan.evaluate(t)
    s = _metrics(x, 1.1 * v, plan, t, fh=2.0 * np.sign(v))["summary"]
    assert s["peak_speed_ratio_vs_plan_mean"] == pytest.approx(1.1, rel=1e-5)
    assert s["duration_ratio_vs_plan_mean"] == pytest.approx(1.0, abs=1e-6)
    assert s["human_work_j"] == pytest.approx(2.0 * 1.1 * 0.3, rel=1e-3)
    assert s["peak_human_force_n"] == 2.0
    assert s["plan_window_s"] == [pytest.approx(1.0, abs=1e-12), pytest.approx(5.3)]


def test_each_movement_reports_its_own_sparc_and_load_sharing():
    plan = _plan()
    t = np.arange(0, 6.0, DT)
    x, v, a = plan.evaluate(t)
    mass = 7.0
    fh, fr = (
        np.where(t < 3.0, 2 * mass * a, mass * a / 2),
        np.where(t < 3.0, -mass * a, mass * a / 2),
    )
    got = _metrics(x, v, plan, t, fh=fh, fr=fr)["movements"]
    # A 7 Hz tremor on the speed: its spectrum reaches the 10 Hz cut-off, so SPARC depends on
    # the sample rate it is given (a smooth profile's does not).
    shaky = v + 0.05 * np.sin(2 * np.pi * 7.0 * t)
    for (lo, hi), g in zip(
        movement_windows(plan), _metrics(x, shaky, plan, t)["movements"], strict=True
    ):
        w = (t >= lo) & (t < hi)
        assert g["sparc"] == pytest.approx(sparc(np.abs(shaky[w]), 1 / DT), rel=1e-9)
        assert g["sparc"] != pytest.approx(sparc(np.abs(shaky[w]), 2 / DT), rel=1e-3)
    # First: the robot brakes with half the human's force, so the internal force is m a (its
    # window, 0.5-3.5 s, ends in a hold); second: an even split, no internal force.
    w0 = (t >= 0.5) & (t < 3.5)
    assert got[0]["internal_force_rms_n"] == pytest.approx(rms(mass * a[w0]), rel=1e-12)
    assert got[0]["internal_force_peak_n"] == pytest.approx(np.max(np.abs(mass * a[w0])), rel=1e-12)
    assert got[0]["load_share_human"] == pytest.approx(1.0, abs=1e-12)
    assert got[1]["load_share_human"] == pytest.approx(0.5, abs=1e-12)
    assert got[1]["internal_force_rms_n"] == pytest.approx(0.0, abs=1e-12)


def test_overshoot_is_measured_from_the_rest_position_averaged_over_the_last_0_2_s():
    """A 5 mm excursion past the target, and a 2 mm, 10 Hz wobble over the window's last
    0.2 s (two whole periods, mean zero, ending at its crest): the overshoot is 5 mm, measured
    from the mean of the wobble, not from its last sample."""
    plan = _plan()
    t = np.arange(0, 6.0, DT)
    x, v, _ = plan.evaluate(t)
    bump = 0.005 * np.exp(-(((t - 2.3) / 0.05) ** 2))
    end = movement_windows(plan)[0][1]
    wobble = np.where(
        (t >= end - 0.2) & (t < end), 0.002 * np.cos(2 * np.pi * 10 * (t - end + DT)), 0
    )
    got = _metrics(x + bump + wobble, v, plan, t)["movements"][0]
    assert got["overshoot_m"] == pytest.approx(0.005, rel=1e-3)


@pytest.mark.parametrize("hold", [0.0, 0.05, 0.1, 0.3])
def test_perfect_tracking_has_no_overshoot_whatever_the_hold(hold):
    """The final rest position is averaged over the hold only (all of a hold shorter than
    0.2 s, the last sample without one): over the last 0.2 s of a shorter window it took the
    end of the movement and gave a perfect track 2.35 mm of overshoot at hold 0."""
    plan = MovementPlan.from_segments(start_s=1.0, start_m=0.0, targets_m=[0.15, 0.0],
                                      durations_s=[1.0, 1.0], holds_s=[hold, hold])  # fmt: skip
    t = np.arange(0, 4.0, DT)
    x, v, _ = plan.evaluate(t)
    for mv in _metrics(x, v, plan, t)["movements"]:
        assert mv["overshoot_m"] == pytest.approx(0.0, abs=1e-9)


def test_a_movement_of_no_amplitude_gets_only_its_plan():
    plan = MovementPlan.from_segments(
        start_s=1.0, start_m=0.0, targets_m=[0.1, 0.1], durations_s=[1.0, 1.0], holds_s=[1.0, 1.0]
    )
    t = np.arange(0, 6.0, DT)
    x, v, _ = plan.evaluate(t)
    got = _metrics(x, v, plan, t)["movements"][1]
    assert set(got) == {"index", "planned_start_s", "planned_duration_s", "planned_amplitude_m",
                        "planned_peak_velocity_mps", "window_s"}  # fmt: skip


def test_a_slow_small_movement_is_still_fitted():
    """2 mm in 1 s (peak 3.75 mm/s): the 5 % threshold is relative to the movement's own peak."""
    plan = MovementPlan.from_segments(
        start_s=1.0, start_m=0.0, targets_m=[0.002], durations_s=[1.0], holds_s=[1.0]
    )
    t = np.arange(0, 4.0, DT)
    x, v, _ = plan.evaluate(t)
    got = _metrics(x, v, plan, t)["movements"][0]
    assert got["fit"]["duration_s"] == pytest.approx(1.0, abs=1e-6)
    assert got["fit"]["amplitude_m"] == pytest.approx(0.002, abs=1e-12)


def test_a_movement_without_a_hold_has_no_rest_measure_and_no_summary_maximum():
    plan = MovementPlan.from_segments(
        start_s=1.0, start_m=0.0, targets_m=[0.1, 0.0], durations_s=[1.0, 1.0], holds_s=[1.0, 0.0]
    )
    t = np.arange(0, 5.0, DT)
    x, v, _ = plan.evaluate(t)
    m = _metrics(x, v, plan, t)
    assert "rest_velocity_rms_mps" in m["movements"][0]
    assert "rest_velocity_rms_mps" not in m["movements"][1]
    assert math.isnan(m["summary"]["rest_velocity_rms_max_mps"])
    one = MovementPlan.from_segments(
        start_s=1.0, start_m=0.0, targets_m=[0.1], durations_s=[1.0], holds_s=[0.0]
    )
    assert math.isnan(_metrics(x, v, one, t)["summary"]["rest_velocity_rms_max_mps"])


def test_a_single_movement_summarises_as_itself():
    plan = MovementPlan.from_segments(
        start_s=1.0, start_m=0.0, targets_m=[0.1], durations_s=[1.0], holds_s=[1.0]
    )
    t = np.arange(0, 4.0, DT)
    x, v, _ = plan.evaluate(t)
    m = _metrics(x, 0.9 * v, plan, t)
    for key in ("velocity_error_fitted", "velocity_error_vs_plan", "sparc", "overshoot_m"):
        assert m["summary"][f"{key}_mean"] == m["movements"][0][key], key
    assert m["summary"]["rest_velocity_rms_max_mps"] == m["movements"][0]["rest_velocity_rms_mps"]


def test_two_trials_are_summarised_trial_by_trial():
    one = MovementPlan.from_segments(
        start_s=1.0, start_m=0.0, targets_m=[0.1, 0.0], durations_s=[1.0, 1.0], holds_s=[1.0, 1.0]
    )
    plan = one.repeated(2, 6.0)
    t = np.arange(0, 12.0, DT)
    x, v, _ = plan.evaluate(t)
    assert [tr["trial"] for tr in _metrics(x, v, plan, t)["trials"]] == [0, 1]


def test_a_plan_without_movements_and_records_outside_the_plan_give_nan_not_errors():
    t = np.arange(0, 2.0, DT)
    empty = _metrics(np.zeros_like(t), np.zeros_like(t), MovementPlan(()), t)
    assert empty["movements"] == [] and empty["summary"]["samples"] == t.size
    assert math.isnan(empty["summary"]["velocity_rmse_vs_plan_mps"])
    assert math.isnan(empty["summary"]["human_work_j"])
    assert math.isnan(empty["summary"]["peak_human_force_n"])
    plan = _plan()  # starts at 1.0 s, its first window at 0.5 s
    # No sample, one, then some in a window but none in the plan window (from 1.0 s).
    for before in (np.arange(0, 0.4, DT), np.array([0.45]), np.arange(0.5, 0.9, DT)):
        m = _metrics(np.zeros_like(before), np.zeros_like(before), plan, before)
        assert math.isnan(m["summary"]["plan_window_s"][0])
        assert m["summary"]["plan_window_s"][1] == pytest.approx(5.3)
        if before.size < 100:  # (the third has samples in the first window, before its start)
            assert all("fit" not in g and "sparc" not in g for g in m["movements"])
        assert math.isnan(m["summary"]["human_work_j"])


def test_one_and_two_samples_in_the_plan_window():
    """One sample: no sample period, so no work; two: the work over one period."""
    plan = _plan()
    one = _metrics(np.zeros(1), np.ones(1), plan, np.array([1.5]), fh=np.ones(1))["summary"]
    assert one["peak_human_force_n"] == 1.0 and math.isnan(one["human_work_j"])
    t2 = np.array([1.5, 1.502])
    two = _metrics(np.zeros(2), np.ones(2), plan, t2, fh=np.ones(2))["summary"]
    assert two["human_work_j"] == pytest.approx(2 * 0.002, rel=1e-9)


def test_single_precision_records_give_the_double_precision_result():
    """A lab's float32 log is promoted to float64 before anything is computed."""
    plan = _plan()
    t = np.arange(0, 6.0, DT).astype(np.float32)
    x, v, _ = plan.evaluate(t.astype(float))
    rng = np.random.default_rng(5)
    x32 = (x + 1e-4 * rng.standard_normal(t.size)).astype(np.float32)
    v32 = (0.95 * v).astype(np.float32)
    f32 = (3.0 * np.sin(t)).astype(np.float32)
    got = _metrics(x32, v32, plan, t, fh=f32, fr=f32)
    want = _metrics(x32.astype(float), v32.astype(float), plan, t.astype(float),
                    fh=f32.astype(float), fr=f32.astype(float))  # fmt: skip
    assert got == want


@pytest.mark.parametrize(("duration", "onset"), [(1.0, 1.0), (0.37, 0.2113)])
def test_the_fit_starts_at_a_minimum_jerk_movements_own_onset_and_duration(duration, onset):
    """The 5 %-of-peak crossings of a minimum-jerk speed, extrapolated to its ends: the true
    onset and duration to within the sampling (1 ms)."""
    t = np.arange(0.0, 3.0, DT)
    _, v, _ = minimum_jerk(t, start_m=0.0, end_m=0.1, duration_s=duration, t0_s=onset)
    on, dur = fit_start(t, v, DT)
    assert on == pytest.approx(onset, abs=1.2 * DT) and dur == pytest.approx(duration, abs=2.4 * DT)


def test_the_fit_starts_from_the_first_and_last_samples_above_5_percent_of_the_peak():
    t = 0.5 + 0.01 * np.arange(40)
    speed = np.zeros(40)
    speed[10:21] = 1.0
    speed[30], speed[31], speed[5] = 0.06, 0.04, -3.0  # above, below, and against the plan
    on, dur = fit_start(t, speed, 0.01)
    from coopcarry.metrics import TAU_AT_FRACTION as tau

    assert dur == pytest.approx((t[30] - t[10]) / (1 - 2 * tau), rel=1e-12)
    assert on == pytest.approx(t[10] - tau * dur, rel=1e-12)
    assert tau == pytest.approx(0.0594, abs=1e-4)  # 16 tau^2 (1 - tau)^2 = 0.05
    assert 16 * tau**2 * (1 - tau) ** 2 == pytest.approx(0.05, rel=1e-12)
    # One sample above the threshold: the shortest start, two sample periods.
    one = np.zeros(40)
    one[12] = 0.3
    assert fit_start(t, one, 0.01) == pytest.approx((t[12] - tau * 0.02, 0.02), rel=1e-12)
    assert fit_start(t, -np.abs(speed), 0.01) is None  # no motion in the planned direction
    assert fit_start(t, np.zeros(40), 0.01) is None


def test_a_window_of_eight_samples_is_measured_and_one_of_seven_is_not():
    """Sampled every 0.375 s from -0.25 s: the first window, [0.5, 3.5), holds 8 samples, the
    second, [2.75, 5.3), 7. With one sample in the last 0.2 s, the final rest position is
    that sample."""
    plan = _plan()
    t = -0.25 + 0.375 * np.arange(16)
    x, v, _ = plan.evaluate(t)
    x = x + np.where(t > 3.1, -0.01, 0.0)  # the window's last sample 1 cm short
    got = _metrics(x, v, plan, t)["movements"]
    assert "peak_speed_mps" in got[0] and "peak_speed_mps" not in got[1]
    w = (t >= 0.5) & (t < 3.5)
    assert w.sum() == 8
    assert got[0]["overshoot_m"] == pytest.approx(float(np.max(x[w] - x[w][-1])), rel=1e-12)
    assert got[0]["overshoot_m"] == pytest.approx(0.01, rel=1e-9)
