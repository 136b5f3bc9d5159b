"""Injected faults (``[[faults]]``): each kind's detection, the controller's reaction, the logged
event, and how the run ends; the monitor never trips on healthy runs, and the motor never gets a
non-finite set-point."""

import json
import math

import numpy as np
import pytest

import coopcarry
from coopcarry import channels as ch
from coopcarry import faults as F
from coopcarry.assembly import assemble
from coopcarry.controller import ControllerState
from coopcarry.kernel import supported
from coopcarry.simulation import Simulation, simulate

from ..conftest import run_cli

DT = 0.001
T0 = 1.4  # the fault starts in the middle of the movement (1.0 to 2.0 s), at its fastest
SHORT = {
    "duration_s": 3.5,
    "plan.movements": [{"to_m": 0.12, "duration_s": 1.0, "hold_s": 1.5}],
}
HOLD = float(ControllerState.HOLD)


def _run(*faults, **over):
    loaded = coopcarry.load_scenario(
        "exp2_proposed", overrides={**SHORT, **over, "faults": list(faults)}
    )
    return Simulation(assemble(loaded)).run(keep_record=True)


@pytest.fixture(scope="module")
def healthy():
    """The same run without faults, its monitor on (it changes nothing: tested below)."""
    return _run(**{"safety.fault_monitor": True})


def _rows(result, t0, t1):
    t = result.record[:, ch.T]
    return (t >= t0 - 1e-9) & (t < t1 - 1e-9)


def _detections(result):
    return F.detections(result.events)


def _assert_held(result, t_detect, t_clear):
    """The controller held from its detection to ``RECOVER_TICKS`` after the fault cleared: the
    set-point frozen, zero velocity, in the HOLD state, and it resumed at rest."""
    rec = result.record
    held = _rows(result, t_detect, t_clear)
    assert held.sum() == round((t_clear - t_detect) / DT)
    assert (rec[held, ch.CTRL_STATE] == HOLD).all()
    assert (rec[held, ch.CMD_V] == 0.0).all()
    assert np.unique(rec[held, ch.CMD_X]).size == 1
    after = _rows(result, t_clear, t_clear + DT)
    # Resumed at rest, where the human's push may start a movement again on the same tick.
    assert rec[after, ch.CTRL_STATE][0] in (ControllerState.REST, ControllerState.MOVE)
    events = {e[2].split(" at x = ")[0]: e[0] for e in result.events}
    assert events["hold"] == pytest.approx(t_detect)
    assert events["resume"] == pytest.approx(t_clear)
    assert any(e.startswith("fault cleared (") and e.endswith("resume at rest") for e in events)


@pytest.mark.parametrize(
    ("kind", "what"),
    [
        ("sensor_nan", "sensor reading not finite"),
        ("sensor_dropout", "sensor packet counter stalled (dropout)"),
        ("grip_loss", "grip switch open (grip lost)"),
    ],
)
def test_a_lost_reading_or_grip_holds_position_until_it_is_back(kind, what):
    r = _run({"kind": kind, "start_s": T0, "duration_s": 0.2})
    assert r.fault is None
    # Detected on the first tick that gets the bad packet (the reading of T0 arrives at T0 + dt;
    # the grip switch opens at T0 itself).
    t_detect = T0 if kind == "grip_loss" else T0 + DT
    assert _detections(r) == [
        {"time_s": pytest.approx(t_detect), "detected": what, "reaction": "hold position"}
    ]
    _assert_held(r, t_detect, T0 + 0.2 + DT * (F.RECOVER_TICKS - (kind == "grip_loss")))
    assert np.isfinite(r.record[:, [ch.CMD_X, ch.CMD_V]]).all()  # the motor never gets a NaN


def test_the_grip_is_really_released_while_lost(healthy):
    r = _run({"kind": "grip_loss", "start_s": T0, "duration_s": 0.2})
    lost = _rows(r, T0 + 0.02, T0 + 0.2)
    # The true force of the hand on the handle vanishes; the healthy run's does not.
    assert np.abs(r.record[lost, ch.F_HUMAN_TRUE]).max() < 0.05
    assert np.abs(healthy.record[lost, ch.F_HUMAN_TRUE]).min() > 0.5


def test_a_stuck_sensor_is_told_by_its_missing_noise():
    r = _run({"kind": "sensor_stuck", "start_s": T0, "duration_s": 0.2})
    # The reading of T0 already repeats the one before; it arrives at T0 + dt, and STUCK_TICKS
    # repeats after that one the controller holds.
    t_detect = T0 + DT * F.STUCK_TICKS
    det = _detections(r)
    assert [d["detected"] for d in det] == ["sensor reading stuck"]
    assert det[0]["time_s"] == pytest.approx(t_detect)
    _assert_held(r, t_detect, T0 + 0.2 + DT * F.RECOVER_TICKS)
    # Without sensor noise a resting sensor may repeat itself: the check is off.
    quiet = _run({"kind": "sensor_stuck", "start_s": T0, "duration_s": 0.2},
                 **{"sensor.force_noise_n": 0.0})  # fmt: skip
    assert _detections(quiet) == []


def test_a_spike_is_rejected_and_the_controller_never_sees_it(healthy):
    r = _run({"kind": "sensor_spike", "start_s": T0, "magnitude": 80.0})
    assert [d["reaction"] for d in _detections(r)] == ["reject the samples"]
    assert _detections(r)[0]["time_s"] == pytest.approx(T0 + DT)
    # The controller's force differs from the healthy run's by at most a tick's change of the
    # human force (the sample is replaced by the one before), nowhere by the spike's 80 N.
    diff = np.abs(r.record[:, ch.F_HUMAN] - healthy.record[:, ch.F_HUMAN])
    assert diff.max() < 0.5
    assert (r.record[:, ch.CTRL_STATE] != HOLD).all()


def _estimate_error(result, rows):
    """|controller's force - the true force of the hand on the handle| [N] over ``rows``."""
    rec = result.record
    return np.abs(rec[rows, ch.F_HUMAN] - rec[rows, ch.F_HUMAN_TRUE])


def test_a_long_jump_is_a_new_level_then_re_zeroed_as_a_bias(healthy):
    r = _run({"kind": "sensor_bias_step", "start_s": T0, "magnitude": 60.0})
    det = _detections(r)
    assert [d["reaction"] for d in det] == ["reject the samples", "re-zero the sensor"]
    assert any("accepted as a new level" in e[2] for e in r.events)
    late = _rows(r, T0 + 0.3, 3.5)
    # Within a few tenths of a newton of the truth again, as the healthy run's estimate is.
    assert _estimate_error(r, late).max() < _estimate_error(healthy, late).max() + 0.3


@pytest.mark.parametrize(("kind", "magnitude"), [("sensor_bias_step", 5.0), ("sensor_drift", 2.0)])
def test_an_offset_on_the_force_is_found_by_the_torque_and_re_zeroed(healthy, kind, magnitude):
    r = _run({"kind": kind, "start_s": T0, "magnitude": magnitude})
    det = _detections(r)
    assert [d["reaction"] for d in det] == ["re-zero the sensor"]
    # Found once the low-passed disagreement passes the tolerance: a 5 N step within
    # tau ln(5 / 4) ~ 11 ms, a 2 N/s drift after about (1 N + rate tau) / rate ~ 0.55 s.
    delay = det[0]["time_s"] - T0
    assert (0.005 < delay < 0.03) if kind == "sensor_bias_step" else (0.45 < delay < 0.65)
    late = _rows(r, det[0]["time_s"] + 0.3, 3.5)
    t = r.record[late, ch.T]
    offset = magnitude * (t - T0) if kind == "sensor_drift" else np.full(t.size, magnitude)
    # The controller's force is back within a fraction of a newton of the truth, as in the
    # healthy run, where the offset is `magnitude` newtons (or grows past 1.2 N for the drift).
    assert _estimate_error(r, late).max() < _estimate_error(healthy, late).max() + 0.2
    assert offset.min() >= 1.2


def test_a_shove_beyond_the_rating_is_a_protective_stop():
    r = _run({"kind": "human_shove", "start_s": T0, "duration_s": 0.1, "magnitude": 400.0})
    assert r.fault is not None and "protective stop" in str(r.fault)
    assert "safety.max_handle_force_n = 140 N" in str(r.fault)
    rec = r.record
    # Every tick recorded had its force estimate within the limit; the run ended on the tick
    # whose estimate was beyond it, within the shove.
    assert np.abs(rec[:, ch.F_HUMAN]).max() <= 140.0
    assert T0 < r.fault.sim_time_s < T0 + 0.1
    assert rec[-1, ch.T] == pytest.approx(r.fault.sim_time_s - DT)
    assert ("ERROR" in {e[1] for e in r.events}) and np.isfinite(rec[:, ch.CMD_X]).all()


def test_a_shove_within_the_rating_is_yielded_to(healthy):
    r = _run({"kind": "human_shove", "start_s": T0, "duration_s": 0.1, "magnitude": 40.0})
    assert r.fault is None and _detections(r) == []
    pushed = _rows(r, T0, T0 + 0.1)
    # The shove adds to the muscle force (exactly, on its first tick, before the arm reacts)
    # and the admittance gives way: the object goes faster.
    mf = r.record[pushed, ch.MUSCLE_F] - healthy.record[pushed, ch.MUSCLE_F]
    assert mf[0] == 40.0
    assert r.record[pushed, ch.OBJ_V][-1] > healthy.record[pushed, ch.OBJ_V][-1] + 0.05


def test_the_monitor_changes_nothing_on_healthy_runs_of_every_bundled_scenario():
    for name in ("exp2_proposed", "exp2_arbitrary", "exp2_constant", "exp2_ofc"):
        plain = simulate(coopcarry.load_scenario(name))
        loaded = coopcarry.load_scenario(name, overrides={"safety.fault_monitor": True})
        parts = assemble(loaded)
        assert parts.fault_monitor and not supported(parts)  # the monitor runs in Python
        watched = Simulation(parts).run(keep_record=True)
        assert np.array_equal(plain.record, watched.record, equal_nan=True), name
        assert F.detections(watched.events) == [], name


def test_a_degraded_run_exits_0_with_its_faults_and_inspect_agrees(tmp_path):
    out = tmp_path / "d"
    faults = (
        'faults=[{kind="sensor_bias_step", start_s=1.4, magnitude=5.0}, '
        '{kind="grip_loss", start_s=2.2, duration_s=0.1}]'
    )
    res = run_cli("run", "exp2_proposed", "--out", str(out), "--set", faults,
                  "--set", "duration_s=3.5",
                  "--set", "plan.movements=[{to_m=0.12, duration_s=1.0, hold_s=1.5}]")  # fmt: skip
    assert res.returncode == 0, res.stderr
    assert res.stderr.count("coopcarry: degraded: fault at ") == 2
    doc = json.loads((out / "metrics.json").read_text())
    assert doc["status"] == "degraded"
    assert [f["reaction"] for f in doc["faults"]] == ["re-zero the sensor", "hold position"]
    shown = run_cli("inspect", str(out / "run.rrd"), "--json")
    assert shown.returncode == 0, shown.stderr
    assert json.loads(shown.stdout) == doc


def test_a_stopped_run_exits_1_with_a_verifiable_log_and_no_metrics(tmp_path):
    out = tmp_path / "s"
    res = run_cli("run", "exp2_proposed", "--out", str(out), "--set", "duration_s=3.5",
                  "--set", "plan.movements=[{to_m=0.12, duration_s=1.0, hold_s=1.5}]",
                  "--set", 'faults=[{kind="human_shove", start_s=1.4, duration_s=0.1, '
                  'magnitude=400.0}]')  # fmt: skip
    assert res.returncode == 1
    assert "protective stop" in res.stderr and not (out / "metrics.json").exists()
    from coopcarry.rrd import read_run

    log = read_run(out / "run.rrd")
    t = log.signals["signals/object/position"][0]
    assert t[0] == 0.0 and math.isclose(t[-1], 1.4 + 0.03, abs_tol=0.03)
    assert np.all(np.diff(t) > 0) and t.size == round(t[-1] / DT) + 1  # every tick to the stop
    assert any(level == "ERROR" and "protective stop" in text for _, level, text in log.events)
    shown = run_cli("inspect", str(out), "--json")  # its document says it faulted, not complete
    doc = json.loads(shown.stdout)
    assert (
        shown.returncode == 1 and doc["status"] == "faulted" and "protective stop" in doc["fault"]
    )


@pytest.mark.parametrize(
    ("fault", "rule"),
    [
        ({"kind": "sensor_spike", "start_s": 1.0}, "must be non-zero for sensor_spike"),
        ({"kind": "sensor_nan", "start_s": 1.0, "magnitude": 2.0}, "is unused by sensor_nan"),
        ({"kind": "grip_loss", "start_s": 99.0}, "must be before the run's end"),
        ({"kind": "sensor_fire", "start_s": 1.0}, "must be one of sensor_nan"),
    ],
)
def test_a_bad_fault_entry_is_one_line_and_exit_2(tmp_path, fault, rule):
    body = "\n".join(f"{k} = {json.dumps(v)}" for k, v in fault.items())
    path = tmp_path / "bad.toml"
    path.write_text(f'name = "bad"\n[[faults]]\n{body}\n')
    res = run_cli("validate", str(path))
    assert res.returncode == 2 and res.stderr.count("\n") == 1
    assert "faults[0]" in res.stderr and rule in res.stderr and "Traceback" not in res.stderr


def test_faults_need_the_robot_following(tmp_path):
    path = tmp_path / "robot.toml"
    path.write_text(
        'name = "r"\n[plan]\nleader = "robot"\n[[faults]]\nkind = "sensor_nan"\nstart_s = 1.0\n'
    )
    res = run_cli("validate", str(path))
    assert res.returncode == 2 and "faults need the robot following the human" in res.stderr


def test_a_sweep_says_which_runs_were_degraded(tmp_path):
    out = tmp_path / "sw"
    grid = 'faults=[[], [{kind="sensor_spike", start_s=1.4, magnitude=80.0}]]'
    res = run_cli("sweep", "--grid", grid, "--out", str(out), "--logs", "none",
                  "--set", "duration_s=3.5",
                  "--set", "plan.movements=[{to_m=0.12, duration_s=1.0, hold_s=1.5}]")  # fmt: skip
    assert res.returncode == 0, res.stderr
    import csv

    rows = list(csv.DictReader((out / "summary.csv").read_text().splitlines()))
    assert [(r["status"], r["reason"]) for r in rows] == [
        ("complete", ""),
        ("complete", "degraded: 1 fault detected"),
    ]


@pytest.mark.parametrize("delay_s", [0.001, 0.004])
def test_the_monitor_with_a_sensor_delay_sees_no_fault_where_there_is_none(delay_s):
    """The packets queued in the sensor's delay line at the start had one counter, which the
    monitor read as a stalled sensor: a false dropout at 1 ms and a 0.1 s hold in every run
    with a delay and the monitor on. A dropout injected later is still detected."""
    clean = _run(**{"safety.fault_monitor": True, "sensor.delay_s": delay_s})
    assert clean.fault is None and _detections(clean) == []
    assert not (clean.record[:, ch.CTRL_STATE] == HOLD).any()
    lost = _run({"kind": "sensor_dropout", "start_s": T0, "duration_s": 0.2},
                **{"safety.fault_monitor": True, "sensor.delay_s": delay_s})  # fmt: skip
    found = _detections(lost)
    assert len(found) == 1 and T0 < found[0]["time_s"] < T0 + delay_s + 0.01
