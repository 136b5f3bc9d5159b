"""The safety envelope and the energy tank (coopcarry.safety) against hand arithmetic and the
admittance's own energy: a pumped stiffness gains energy without the tank and none with it."""

import dataclasses
import math
import re

import numpy as np
import pytest

from coopcarry.admittance import Admittance
from coopcarry.controller import ControllerState, FollowerController, OnsetRule
from coopcarry.impedance import ConstantLaw
from coopcarry.safety import UNLIMITED, EnergyTank, SafetyEnvelope, rate_limit

from ..spies import SpyAdmittance

DT = 1e-3


class Pumped:
    """Parametric pumping: ``k(t) = k (1 + 0.5 sin(2 w t))`` at twice the natural frequency
    ``w = sqrt(k/m)``, no damping: the textbook way a varying stiffness injects energy."""

    uses_rest_state = True

    def __init__(self, k_npm: float, mass_kg: float) -> None:
        self.k, self.w = k_npm, math.sqrt(k_npm / mass_kg)

    def damping_stiffness(self, t_s, x_m, v_mps, f_n):
        return 0.0, self.k * (1.0 + 0.5 * math.sin(2.0 * self.w * t_s))


class Jump:
    """A law with a rest state whose movement values are c = 20 N s/m, k = 50 N/m at once."""

    uses_rest_state = True

    def damping_stiffness(self, t_s, x_m, v_mps, f_n):
        return 20.0, 50.0


def _controller(law, envelope, mass_kg=1.0, rest=(100.0, 0.0)):
    # End thresholds no oscillation meets: the movement lasts for the whole test.
    rule = OnsetRule(mode="force", end_velocity_mps=1e-12, end_force_n=1e-12)
    return FollowerController(
        law=law,
        rest=ConstantLaw(*rest),
        admittance=Admittance(mass_kg=mass_kg, dt_s=DT),
        rule=rule,
        envelope=envelope,
    )


def _pumped_energy(envelope, seconds=10.0):
    """Admittance energy ``m v^2/2 + k x^2/2`` and tank energy per tick after a 0.2 N s pulse."""
    m = 1.0
    ctl = _controller(Pumped(400.0, m), envelope, mass_kg=m)
    out = []
    for i in range(int(seconds / DT)):
        ctl.step(i * DT, 20.0 if i < 10 else 0.0)
        a = ctl.adm
        stored = 0.5 * m * a.v_mps**2 + 0.5 * ctl._k_end * a.x_m**2
        out.append((stored, ctl.tank.energy_j if ctl.tank is not None else 0.0))
    return np.array(out), ctl


def test_a_pumped_stiffness_gains_energy_without_the_tank_and_none_with_it():
    tank = dataclasses.replace(UNLIMITED, tank=True, tank_initial_j=0.5, tank_capacity_j=1.0)
    free, _ = _pumped_energy(UNLIMITED)
    guarded, ctl = _pumped_energy(tank)
    after_pulse = 20  # ticks: the force is zero from here on, no port power
    # Without the tank: parametric resonance, the energy grows by orders of magnitude.
    assert free[-1, 0] > 1e6 * free[after_pulse, 0]
    # With it: stored plus tank energy never exceeds what there was after the pulse (the
    # law has no damping, so nothing refills the tank), and the tank did cap the stiffness.
    total = guarded[after_pulse:].sum(axis=1)
    assert total.max() <= total[0] * (1 + 1e-12)
    assert guarded[after_pulse:, 0].max() < total[0] + 1e-12
    assert ctl.tank.capped > 0 and ctl.tank.energy_j == 0.0


def test_the_tank_pays_a_rise_and_caps_the_one_it_cannot():
    tank = EnergyTank(initial_j=1.0, capacity_j=2.0)
    # 100 -> 290 N/m at x = 0.1 m costs (190)(0.01)/2 = 0.95 J of the 1 J it holds.
    assert tank.pay(100.0, 150.0, 250.0, 290.0, 0.1, 0.1) == (150.0, 250.0, 290.0)
    assert tank.energy_j == pytest.approx(0.05) and tank.capped == 0
    tank = EnergyTank(initial_j=1.0, capacity_j=2.0)
    # 100 -> 400 would cost 1.5 J: capped at 100 + 1 J / (0.01/2) = 300 N/m, the tank emptied;
    # a stage already below the cap keeps its value.
    k0, k1, k2 = tank.pay(100.0, 200.0, 350.0, 400.0, 0.1, 0.05)
    assert (k0, k1, k2) == (200.0, pytest.approx(300.0), pytest.approx(300.0))
    assert tank.energy_j == 0.0 and tank.capped == 1
    # The larger extension prices the rise: the same rise with x moving 0.05 -> 0.1 is capped
    # the same way.
    tank = EnergyTank(initial_j=1.0, capacity_j=2.0)
    assert tank.pay(100.0, 400.0, 400.0, 400.0, 0.05, 0.1)[2] == pytest.approx(300.0)


def test_a_fall_refunds_at_the_smaller_extension_up_to_capacity():
    tank = EnergyTank(initial_j=0.5, capacity_j=2.0)
    # 300 -> 100 N/m while x goes 0.1 -> 0.05: refund (200)(0.05^2)/2 = 0.25 J, not 1 J.
    assert tank.pay(300.0, 200.0, 150.0, 100.0, 0.1, 0.05) == (200.0, 150.0, 100.0)
    assert tank.energy_j == pytest.approx(0.75)
    tank.pay(3000.0, 100.0, 100.0, 100.0, 0.1, 0.1)  # a refund of 14.5 J: full at 2 J
    assert tank.energy_j == 2.0
    tank = EnergyTank(initial_j=0.0, capacity_j=1.0)
    tank.fill(20.0, 0.5, DT)  # c v^2 dt = 20 * 0.25 * 0.001 = 5 mJ
    assert tank.energy_j == pytest.approx(0.005)
    tank.fill(1e6, 10.0, 1.0)
    assert tank.energy_j == 1.0


def test_the_set_point_speed_is_clipped_at_the_velocity_limit():
    env = dataclasses.replace(UNLIMITED, max_velocity_mps=0.3)
    ctl = _controller(ConstantLaw(5.0, 0.0), env)
    speeds = []
    for i in range(3000):  # 20 N against 5 N s/m would settle at 4 m/s
        _, v, a = ctl.step(i * DT, 20.0)
        speeds.append(v)
        if v == 0.3:
            assert a == 0.0
    assert max(speeds) == 0.3 and speeds[-1] == 0.3
    ctl = _controller(ConstantLaw(5.0, 0.0), env)
    assert min(ctl.step(i * DT, -20.0)[1] for i in range(3000)) == -0.3


def test_the_soft_walls_stop_the_set_point_and_let_it_leave_at_once():
    env = dataclasses.replace(UNLIMITED, soft_limits_m=(-0.05, 0.08))
    ctl = _controller(ConstantLaw(20.0, 0.0), env)
    xs = [ctl.step(i * DT, 10.0)[0] for i in range(2000)]  # 0.5 m/s towards +x for 2 s
    assert max(xs) == 0.08 and xs[-1] == 0.08
    assert ctl.adm.v_mps == 0.0  # the velocity into the wall is cancelled
    x_back, v_back, _ = ctl.step(2.0, -10.0)  # pulling back leaves the wall on the next tick
    assert v_back < 0.0 and x_back < 0.08
    xs = [ctl.step(2.0 + i * DT, -10.0)[0] for i in range(1, 3000)]
    assert min(xs) == -0.05


def _first_order(env):
    """A follower whose set-point velocity is the force (c = 1 N s/m, no mass, no stiffness,
    no onset), based at 5 cm: each case below sets the velocity exactly."""
    adm = Admittance(mass_kg=0.0, dt_s=DT, origin_m=0.05)
    rule = OnsetRule(mode="force", force_threshold_n=1e9)
    law = ConstantLaw(1.0, 0.0)
    return FollowerController(law=law, rest=law, admittance=adm, rule=rule, envelope=env)


def _from(ctl, position_m, force_n):
    ctl.adm.x_m, ctl.adm.v_mps, ctl.adm.a_mps2 = position_m - ctl.adm.origin_m, 0.0, 0.0
    return ctl.step(1.0, force_n)


def test_each_envelope_stage_on_exact_velocities():
    """Walls at -0.1 and 0.2 m, 2 m/s, braking at 100 m/s^2 (v^2 <= 200 d at distance d)."""
    env = dataclasses.replace(
        UNLIMITED, soft_limits_m=(-0.1, 0.2), max_velocity_mps=2.0, braking_mps2=100.0
    )
    ctl = _first_order(env)
    # The velocity limit, both ways; a velocity exactly at the limit is left as it is.
    assert _from(ctl, 0.05, 3.0)[1:] == (2.0, 0.0)
    assert _from(ctl, 0.05, -3.0)[1:] == (-2.0, 0.0)
    assert _from(ctl, 0.05, 2.0)[1:] == (2.0, 2.0 / DT)
    assert _from(ctl, 0.05, -2.0)[1:] == (-2.0, -2.0 / DT)
    # Braking towards either wall: the speed it can still stop from.
    p, v, a = _from(ctl, 0.19, 1.5)
    assert 0.19 < p < 0.2 and v == math.sqrt(200.0 * (0.2 - p)) and a == 0.0
    p, v, a = _from(ctl, -0.09, -1.5)
    assert -0.1 < p < -0.09 and v == -math.sqrt(200.0 * (p + 0.1)) and a == 0.0
    # Slower than that: untouched (0.5 m/s, 3.5 mm out, where 200 d = 0.7 > 0.25).
    assert _from(ctl, 0.196, 0.5)[1:] == (0.5, 0.5 / DT)
    assert _from(ctl, -0.096, -0.5)[1:] == (-0.5, -0.5 / DT)
    # Past a wall: stopped on it (x measured from the 5 cm base).
    p, v, a = _from(ctl, 0.1999, 1.0)
    assert (v, a) == (0.0, 0.0) and ctl.adm.x_m == 0.2 - 0.05 and p == pytest.approx(0.2)
    p, v, a = _from(ctl, -0.0999, -1.0)
    assert (v, a) == (0.0, 0.0) and ctl.adm.x_m == -0.1 - 0.05 and p == pytest.approx(-0.1)
    # Past a wall and moving back: put on the wall, the velocity kept.
    p, v, _ = _from(ctl, 0.25, -0.5)
    assert v == -0.5 and p == pytest.approx(0.2)
    p, v, _ = _from(ctl, -0.15, 0.5)
    assert v == 0.5 and p == pytest.approx(-0.1)


def test_the_rate_limit_bounds_every_change_of_the_logged_impedance():
    env = dataclasses.replace(
        UNLIMITED, max_damping_rate_nspmps=2000.0, max_stiffness_rate_npmps=10000.0
    )
    # The move law jumps to c = 20, k = 50 at onset from the rest state's 100, 0.
    ctl = _controller(Jump(), env)
    cs, ks = [], []
    for i in range(200):
        ctl.step(i * DT, 2.0)
        cs.append(ctl.damping_nspm)
        ks.append(ctl.stiffness_npm)
    assert np.abs(np.diff(cs)).max() <= 2000.0 * DT + 1e-12
    assert np.abs(np.diff(ks)).max() <= 10000.0 * DT + 1e-12
    # It only slows the change: c reaches 20 after 80 / 2000 = 40 ms, k 50 after 5 ms.
    assert cs[-1] == pytest.approx(20.0) and cs[20] > 20.0 + 30.0
    assert ks[-1] == pytest.approx(50.0) and ks[2] < 50.0
    assert rate_limit(5.0, 1.0, 0.0) == 5.0 and rate_limit(5.0, 1.0, 1.0) == 2.0


def test_the_impedance_bounds_clip_every_stage_of_every_state():
    """Rest (c = 100) and movement values (Jump: c = 20, k = 50) clipped to the bounds; the
    admittance integrates the clipped values (its velocity after a force step is the
    first-order response with the bound's damping, not the law's)."""
    env = dataclasses.replace(
        UNLIMITED, damping_range_nspm=(30.0, 80.0), stiffness_range_npm=(10.0, 40.0)
    )
    ctl = _controller(Jump(), env)
    ctl.step(0.0, 0.0)  # at rest: the rest law's c = 100, k = 0, both outside
    assert (ctl.damping_nspm, ctl.stiffness_npm) == (80.0, 10.0)
    spy = SpyAdmittance(mass_kg=1.0, dt_s=DT)
    ctl = _controller(Jump(), env)
    ctl.adm = spy
    for i in range(5):
        ctl.step(i * DT, 2.0)  # onset on the first tick: the movement's c = 20, k = 50
    assert (ctl.damping_nspm, ctl.stiffness_npm) == (30.0, 40.0)
    assert all(c == (30.0, 40.0, 30.0, 40.0, 30.0, 40.0) for c in spy.stages[1:])
    # Inside the bounds nothing changes: the law's own values.
    wide = dataclasses.replace(UNLIMITED, damping_range_nspm=(20.0, 100.0),
                               stiffness_range_npm=(0.0, 50.0))  # fmt: skip
    ctl = _controller(Jump(), wide)
    ctl.step(0.0, 2.0)
    assert (ctl.damping_nspm, ctl.stiffness_npm) == (20.0, 50.0)


@pytest.mark.parametrize("which", ["damping", "stiffness"])
def test_one_rate_limit_alone_limits_its_stages_by_half_and_whole_periods(which):
    """With only one of the two limits on, that impedance's stages move at most half the
    period's allowance by mid-period and the whole allowance by its end; the other is free."""
    rate = {"damping": 500.0, "stiffness": 800.0}[which]
    env = dataclasses.replace(
        UNLIMITED,
        max_damping_rate_nspmps=rate if which == "damping" else 0.0,
        max_stiffness_rate_npmps=rate if which == "stiffness" else 0.0,
    )
    adm = SpyAdmittance(mass_kg=1.0, dt_s=DT)
    rule = OnsetRule(mode="force", force_threshold_n=1.0)
    ctl = FollowerController(law=Jump(), rest=ConstantLaw(100.0, 0.0), admittance=adm,
                             rule=rule, envelope=env)  # fmt: skip
    ctl.step(0.0, 2.0)  # onset: the law jumps to (20, 50) from the rest state's (100, 0)
    c0, k0, c1, k1, c2, k2 = adm.stages[0]
    step = rate * DT
    if which == "damping":
        assert (c0, c1, c2) == (100.0 - step, 100.0 - 1.5 * step, 100.0 - 2.0 * step)
        assert (k0, k1, k2) == (50.0, 50.0, 50.0)
    else:
        assert (k0, k1, k2) == (step, 1.5 * step, 2.0 * step)
        assert (c0, c1, c2) == (20.0, 20.0, 20.0)


def test_a_hold_freezes_the_set_point_and_resumes_at_rest():
    ctl = _controller(ConstantLaw(20.0, 0.0), UNLIMITED)
    for i in range(100):
        ctl.step(i * DT, 5.0)
    x_hold = ctl.adm.position_m
    for i in range(100, 150):
        x, v, a = ctl.step(i * DT, 1e9, hold=True)  # the force is ignored
        assert (x, v, a) == (x_hold, 0.0, 0.0) and ctl.state == ControllerState.HOLD
        assert (ctl.adm.v_mps, ctl.adm.a_mps2) == (0.0, 0.0)  # the resume starts from rest
    x, _, _ = ctl.step(0.15, 0.0)
    assert ctl.state == ControllerState.REST and ctl.adm.origin_m == x_hold
    assert abs(x - x_hold) < 1e-12  # no force, no velocity: it stays
    assert [e[1] for e in ctl.events] == ["onset", "hold", "resume"]


@pytest.mark.parametrize(
    ("values", "rule"),
    [
        ({"soft_limits_m": (0.1, -0.1)}, "soft_limits_m must be (low, high) with low < high"),
        ({"soft_limits_m": (0.1, 0.1)}, "soft_limits_m must be (low, high) with low < high"),
        ({"max_velocity_mps": 0.0}, "max_velocity_mps and max_handle_force_n must be > 0"),
        ({"max_handle_force_n": 0.0}, "max_velocity_mps and max_handle_force_n must be > 0"),
        ({"max_damping_rate_nspmps": -1.0}, "the impedance rate limits must be >= 0 (0: off)"),
        ({"max_stiffness_rate_npmps": -1.0}, "the impedance rate limits must be >= 0 (0: off)"),
        ({"braking_mps2": 0.0}, "braking_mps2 must be > 0"),
        (
            {"tank_initial_j": 2.0, "tank_capacity_j": 1.0},
            "the tank needs 0 <= tank_initial_j <= tank_capacity_j",
        ),
        ({"tank_initial_j": -0.1}, "the tank needs 0 <= tank_initial_j <= tank_capacity_j"),
    ],
)
def test_the_envelope_rejects_what_cannot_be_a_limit(values, rule):
    with pytest.raises(ValueError, match="^" + re.escape(rule)):  # the whole message
        SafetyEnvelope(**values)


def test_the_envelope_takes_the_smallest_limits_that_are_limits():
    env = SafetyEnvelope(
        soft_limits_m=(0.0, 1e-9), max_velocity_mps=1e-9, max_handle_force_n=0.5,
        tank_initial_j=0.0, tank_capacity_j=0.0, braking_mps2=1e-9,
    )  # fmt: skip
    assert env.max_handle_force_n == 0.5 and not env.rate_limited


def test_a_rise_costing_exactly_the_tank_is_paid_not_capped():
    tank = EnergyTank(initial_j=1.0, capacity_j=1.0)
    # 0 -> 2 N/m at x = 1 m costs exactly (2)(1)/2 = 1 J (exact in binary).
    assert tank.pay(0.0, 2.0, 2.0, 2.0, 1.0, 1.0) == (2.0, 2.0, 2.0)
    assert tank.energy_j == 0.0 and tank.capped == 0


def test_the_envelope_rate_flag():
    assert not SafetyEnvelope().rate_limited
    assert SafetyEnvelope(max_damping_rate_nspmps=1.0).rate_limited
    assert SafetyEnvelope(max_stiffness_rate_npmps=1.0).rate_limited
