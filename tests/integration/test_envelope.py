"""The safety envelope and the energy tank on the project's own laws: they never bind there, so
the paper's results are the paper's; and where they do bind (a wall, a protective stop), they
act in a real run as documented."""

import numpy as np
import pytest

import coopcarry
from coopcarry import channels as ch
from coopcarry.assembly import assemble
from coopcarry.simulation import Simulation

#: The envelope as good as off: walls and limits out of reach, no tank.
OFF = {
    "safety.soft_limits_m": [-1e9, 1e9],
    "safety.max_velocity_mps": 1e9,
    "safety.max_handle_force_n": 1e9,
    "safety.tank.enabled": False,
}

CASES = {
    "exp2_proposed": ("exp2_proposed", {}),
    "exp2_arbitrary": ("exp2_arbitrary", {}),
    "exp2_constant": ("exp2_constant", {}),
    "exp2_ofc": ("exp2_ofc", {}),
    "velocity_switched": ("exp2_proposed", {"robot.impedance.law": "velocity_switched"}),
    "damping_decay": ("exp2_proposed", {"robot.impedance.law": "damping_decay"}),
    "intention_damping": ("exp2_proposed", {"robot.impedance.law": "intention_damping"}),
}


def _run(name, overrides):
    parts = assemble(coopcarry.load_scenario(name, overrides=overrides))
    return parts, Simulation(parts, kernel="python").run(keep_record=True)


@pytest.mark.parametrize(("name", "overrides"), CASES.values(), ids=list(CASES))
def test_the_envelope_and_tank_never_bind_on_the_bundled_laws(name, overrides):
    parts, guarded = _run(name, overrides)
    _, free = _run(name, {**overrides, **OFF})
    assert guarded.fault is None and free.fault is None
    others = [c for c in range(ch.NCHAN) if c != ch.TANK_E]
    assert np.array_equal(guarded.record[:, others], free.record[:, others], equal_nan=True)
    assert guarded.events == free.events
    tank = parts.role.controller.tank
    assert tank is not None and tank.capped == 0
    energy = guarded.record[:, ch.TANK_E]
    # Logged every tick, within [0, capacity]; the damping's dissipation fills it up.
    assert np.isfinite(energy).all() and energy.min() >= 0.5 and energy.max() == 1.0
    assert np.isnan(free.record[:, ch.TANK_E]).all()


def test_a_rising_stiffness_is_capped_by_the_tank_in_a_run():
    """A table law that stiffens as the movement goes on (0 -> 800 N/m), a nearly empty tank:
    the stiffness in force stays below what the law asks for once the tank is spent."""
    law = {
        "robot.impedance.proposed.shape": "table",
        "robot.impedance.proposed.time_s": [0.0, 0.3, 0.8],
        "robot.impedance.proposed.damping_nspm": [60.0, 30.0, 16.0],
        "robot.impedance.proposed.stiffness_npm": [0.0, 200.0, 800.0],
    }
    tank = {"safety.tank.initial_energy_j": 0.001, "safety.tank.capacity_j": 0.002}
    parts, r = _run("exp2_proposed", {**law, **tank})
    assert parts.role.controller.tank.capped > 100
    # The first movement: the stiffness in force against the law's own schedule at the same
    # time since onset. The tank only ever lowers it, and lowers it for a good part of it.
    onset, end = (e[0] for e in r.events[:2])
    assert "onset" in r.events[0][2] and "rest" in r.events[1][2]
    t = r.record[:, ch.T]
    first = (t >= onset) & (t < end)
    scheduled = np.interp(t[first] - onset, [0.0, 0.3, 0.8], [0.0, 200.0, 800.0])
    k = r.record[first, ch.IMP_K]
    assert (k <= scheduled + 1e-9).all() and (k < scheduled - 1.0).sum() > 100
    assert r.record[:, ch.TANK_E].max() <= 0.002


def test_a_soft_wall_stops_the_carriage_where_the_plan_goes_beyond_it():
    _, r = _run("exp2_proposed", {"safety.soft_limits_m": [-0.1, 0.1]})
    assert r.fault is None
    x = r.record[:, ch.OBJ_X]
    # The plan goes to +-0.15 m; the set-point stops at the walls, the carriage within 3 mm.
    assert r.record[:, ch.CMD_X].max() == 0.1 and r.record[:, ch.CMD_X].min() == -0.1
    assert 0.1 - 0.003 < x.max() <= 0.1 + 0.003 and -0.1 - 0.003 <= x.min() < -0.1 + 0.003


def test_the_protective_stop_is_what_ends_a_diverging_admittance():
    """A virtual mass far below the compensated handle mass: the admittance diverges. The soft
    walls and the velocity limit hold its set-point, but not the forces: the handle force limit
    stops the run within 0.1 s; lifted, the run goes on, the set-point chattering between the
    walls and the force beyond the limit."""
    over = {"robot.impedance.virtual_mass_kg": 0.05}
    _, stopped = _run("exp2_proposed", over)
    _, held = _run("exp2_proposed", {**over, "safety.max_handle_force_n": 1e9})
    assert "protective stop" in str(stopped.fault) and stopped.fault.sim_time_s < 0.1
    assert np.abs(stopped.record[:, ch.F_HUMAN]).max() <= 140.0
    cmd = held.record[:, ch.CMD_X]
    assert held.fault is None and cmd.max() <= 0.37 and cmd.min() >= -0.37
    assert np.abs(held.record[:, ch.CMD_V]).max() <= 1.0
    assert np.abs(held.record[:, ch.F_HUMAN]).max() > 140.0
