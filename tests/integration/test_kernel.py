"""The compiled tick loop against the Python loop, its definition: the same records, bit for bit.

Every case runs once in Python (``kernel="python"``) and once compiled, from the same scenario and
seed, and compares the whole record (every signal of every tick), the events and the fault.
"""

import numpy as np
import pytest

import coopcarry
from coopcarry.assembly import assemble
from coopcarry.impedance import _REGISTRY, register_law
from coopcarry.kernel import (
    AUTO_MIN_TICKS,
    SingleKernel,
    kernel_for,
    supported,
)
from coopcarry.simulation import Simulation

CASES = {
    "exp2_proposed": {},
    "exp2_arbitrary": {},
    "exp2_constant": {},
    "exp1_follower": {},
    "exp1_follower_perturbed": {},
    "velocity-switched law, latched high clipped by the damping range": {
        "robot.impedance.law": "velocity_switched",
        "safety.damping_range_nspm": [20.0, 60.0],
    },
    "table schedule": {
        "robot.impedance.proposed.shape": "table",
        "robot.impedance.proposed.time_s": [0.0, 0.05, 0.3],
        "robot.impedance.proposed.damping_nspm": [100.0, 40.0, 16.0],
        "robot.impedance.proposed.stiffness_npm": [60.0, 10.0, 0.0],
    },
    "first-order admittance, unstable here (fault)": {"robot.impedance.virtual_mass_kg": 0.0},
    "low-pass, bias, no compensation": {
        "sensor.lowpass_hz": 20.0,
        "sensor.force_bias_n": 0.7,
        "sensor.handle_mass_compensation_kg": 0.0,
    },
    "both onset mode": {"robot.onset.mode": "both"},
    # The rest damping (100) and the proposed peaks (100, 50) clipped: both bounds bind.
    "impedance bounds binding": {
        "safety.damping_range_nspm": [20.0, 60.0],
        "safety.stiffness_range_npm": [5.0, 30.0],
    },
    "velocity onset mode": {"robot.onset.mode": "velocity"},
    "random subject, feedforward": {
        "human.subject": "random",
        "human.feedforward.model": "robot_law",
    },
    "two physics steps per tick": {"robot.control_period_s": 0.002},
    "velocity-switched damping": {"robot.impedance.law": "velocity_switched"},
    "sensor delay 5 ms": {"sensor.delay_s": 0.005},
    "sensor delay of one period, low-pass": {"sensor.delay_s": 0.001, "sensor.lowpass_hz": 30.0},
    "damping decay": {"robot.impedance.law": "damping_decay"},
    "intention damping, random subject, internal model": {
        "robot.impedance.law": "intention_damping",
        "robot.impedance.intention_damping.gain_spm": 12.0,
        "human.subject": "random",
        "human.feedforward.model": "robot_law",
    },
    "unstable admittance (fault)": {"robot.impedance.virtual_mass_kg": 0.05},
    "internal model clocked at the planned start, no anticipation": {
        "human.feedforward.model": "robot_law",
        "human.feedforward.clock": "planned_start",
        "human.feedforward.anticipate_activation": False,
    },
    "internal model of a constant law": {
        "robot.impedance.law": "constant",
        "human.feedforward.model": "robot_law",
    },
    "internal model, velocity onset, table schedule": {
        "robot.onset.mode": "velocity",
        "human.feedforward.model": "robot_law",
        "robot.impedance.proposed.shape": "table",
        "robot.impedance.proposed.time_s": [0.0, 0.05, 0.3],
        "robot.impedance.proposed.damping_nspm": [100.0, 40.0, 16.0],
        "robot.impedance.proposed.stiffness_npm": [60.0, 10.0, 0.0],
    },
    "internal model, both onset mode, signal-dependent noise": {
        "robot.onset.mode": "both",
        "human.feedforward.model": "robot_law",
        "human.arm.motor_noise_cv": 0.05,
    },
    # The safety envelope where it binds (coopcarry.safety): the same arithmetic compiled.
    "protective stop on the handle force (fault)": {"safety.max_handle_force_n": 3.0},
    "soft walls and velocity limit binding": {
        "safety.soft_limits_m": [-0.1, 0.1],
        "safety.max_velocity_mps": 0.15,
    },
    "rising stiffness capped by the energy tank": {
        "robot.impedance.proposed.shape": "table",
        "robot.impedance.proposed.time_s": [0.0, 0.3, 0.8],
        "robot.impedance.proposed.damping_nspm": [60.0, 30.0, 16.0],
        "robot.impedance.proposed.stiffness_npm": [0.0, 200.0, 800.0],
        "safety.tank.initial_energy_j": 0.001,
        "safety.tank.capacity_j": 0.002,
    },
}
ROBOT_CASES = {
    "robot leads, protective stop (fault)": {"safety.max_handle_force_n": 1.0},
    "robot leads, sensor delay 3 ms": {"sensor.delay_s": 0.003},
    "diverging palm (fault)": {"scene.grip_stiffness_npm": 4e5, "scene.grip_damping_nspm": 100.0},
}


def _pair(name: str, overrides: dict):
    scenario = name if name in CASES and not CASES[name] else None
    base = "exp1_follower" if name in ROBOT_CASES else (scenario or "exp2_proposed")
    loaded = coopcarry.load_scenario(base, overrides=overrides, seed=11)
    python = Simulation(assemble(loaded), kernel="python").run(keep_record=True)
    parts = assemble(loaded)
    assert supported(parts)
    cls = SingleKernel
    compiled = Simulation(parts, kernel=cls(parts)).run(keep_record=True)
    return python, compiled


@pytest.mark.parametrize(
    ("name", "overrides"), [*CASES.items(), *ROBOT_CASES.items()], ids=[*CASES, *ROBOT_CASES]
)
def test_the_compiled_loop_gives_the_python_record(name, overrides):
    python, compiled = _pair(name, overrides)
    assert python.record.shape == compiled.record.shape
    assert np.array_equal(python.record, compiled.record, equal_nan=True)
    assert python.events == compiled.events
    assert str(python.fault) == str(compiled.fault)
    if "fault" in name:
        assert python.fault is not None
    else:
        assert python.fault is None and python.nrows == python.record.shape[0]


def test_the_compiled_loop_is_used_only_where_it_pays_and_covers(monkeypatch):
    monkeypatch.setenv("COOPCARRY_KERNEL", "auto")
    short = assemble(coopcarry.load_scenario("exp2_proposed"))  # 14 001 ticks
    assert short.nstep < AUTO_MIN_TICKS and kernel_for(short) is None
    long = assemble(coopcarry.load_scenario("exp2_proposed", overrides={"duration_s": 200.0}))
    assert isinstance(kernel_for(long), SingleKernel)
    monkeypatch.setenv("COOPCARRY_KERNEL", "python")
    assert kernel_for(long) is None
    monkeypatch.setenv("COOPCARRY_KERNEL", "compiled")
    assert isinstance(kernel_for(short), SingleKernel)

    # A plug-in law is not covered: the Python loop runs it.
    from dataclasses import dataclass

    @dataclass(frozen=True)
    class Damped:
        damping_nspm: float = 20.0

        def damping_stiffness(self, t_s, x_m, v_mps, f_n):
            return self.damping_nspm, 0.0

    register_law("test_kernel_plugin", Damped, replace=True)
    try:
        parts = assemble(
            coopcarry.load_scenario(
                "exp2_proposed", overrides={"robot.impedance.law": "test_kernel_plugin"}
            )
        )
        assert not supported(parts) and kernel_for(parts) is None
    finally:
        _REGISTRY.pop("test_kernel_plugin", None)


def test_a_long_run_gives_the_same_metrics_either_way(tmp_path, monkeypatch):
    over = {"duration_s": 61.0}
    monkeypatch.setenv("COOPCARRY_KERNEL", "python")
    a = coopcarry.run("exp2_proposed", overrides=over, out=tmp_path / "py")
    monkeypatch.setenv("COOPCARRY_KERNEL", "compiled")
    b = coopcarry.run("exp2_proposed", overrides=over, out=tmp_path / "nb")
    assert a.ok and b.ok
    assert a.metrics == b.metrics


def test_a_leader_modelling_another_law_than_the_robots_runs_in_python():
    """The compiled loop models the leader's partner with the controller's own law; an arm
    whose internal model holds another law is left to the Python loop."""
    import dataclasses

    from coopcarry.impedance import ConstantLaw

    loaded = coopcarry.load_scenario(
        "exp2_proposed", overrides={"human.feedforward.model": "robot_law"}
    )
    parts = assemble(loaded)
    assert supported(parts)
    arm = parts.role.arm
    arm.partner = dataclasses.replace(arm.partner, law=ConstantLaw(16.0, 0.0))
    assert not supported(parts)


def test_the_active_follower_runs_in_python_and_sweeps(tmp_path, monkeypatch):
    """The robot leading an active follower (its own arm class, without the passive follower's
    schedule) is not covered by the compiled loop: asking raised AttributeError, which broke a
    sweep of the bundled exp1_active_follower with a traceback and lost its other points, and
    `coopcarry run` with COOPCARRY_KERNEL=compiled."""
    from coopcarry.sweep import Sweep

    from ..conftest import SCENARIOS

    active = assemble(coopcarry.load_scenario("exp1_active_follower"))
    passive = assemble(coopcarry.load_scenario("exp1_follower"))
    assert supported(passive) and not supported(active)
    monkeypatch.setenv("COOPCARRY_KERNEL", "compiled")
    assert kernel_for(active) is None
    results = Sweep(SCENARIOS / "exp1_active_follower.toml", [], [1, 2], tmp_path / "s",
                    logs=False).run()  # fmt: skip
    assert [r.status for r in results] == ["complete", "complete"]
