"""The Fig. 15 state machine: rest -> onset -> schedule -> end -> rest."""

import math

import numpy as np
import pytest

from coopcarry.admittance import Admittance
from coopcarry.controller import FollowerController, OnsetRule
from coopcarry.impedance import ConstantLaw, ScheduleLaw

DT = 1e-3


def _controller(mode="force", law=None):
    law = law or ScheduleLaw(c0_nspm=100.0, c_inf_nspm=16.0, k0_npm=50.0, k_inf_npm=0.0, tau_s=0.09)
    adm = Admittance(mass_kg=1.0, dt_s=DT)
    rule = OnsetRule(
        mode=mode,
        force_threshold_n=1.0,
        velocity_threshold_mps=0.01,
        end_velocity_mps=0.005,
        end_force_n=0.5,
        end_hold_s=0.1,
        min_duration_s=0.2,
    )
    return FollowerController(law=law, rest=ConstantLaw(100.0, 0.0), admittance=adm, rule=rule)


def _force(t):
    """0 N until 0.5 s, 5 N from 0.5 to 1.0 s, then 0 N."""
    return 5.0 if 0.5 <= t < 1.0 else 0.0


def test_rest_move_rest_cycle():
    ctl = _controller()
    states, dampings = [], []
    for i in range(3000):
        t = i * DT
        ctl.step(t, _force(t))
        states.append(ctl.state)
        dampings.append(ctl.damping_nspm)
    # Rest (c = 100, k = 0) until the force crosses 1 N at t = 0.5 s.
    assert set(states[:500]) == {ctl.REST} and dampings[499] == 100.0
    assert states[500] == ctl.MOVE
    kinds = [e[1] for e in ctl.events]
    assert kinds == ["onset", "rest"]
    t_onset, t_rest = ctl.events[0][0], ctl.events[1][0]
    assert t_onset == pytest.approx(0.5)
    # The schedule's clock starts at onset: c(0) = 100 (continuous with rest), then
    # c = 16 + 84 e^{-t/0.09} with t the time since onset.
    assert dampings[500] == 100.0
    assert dampings[500 + 90] == pytest.approx(16.0 + 84.0 / np.e)
    assert dampings[500 + 400] == pytest.approx(16.0 + 84.0 * np.exp(-0.4 / 0.09))
    # After the force ends the object slows down; rest returns once |v| < 5 mm/s for 0.1 s.
    assert 1.0 < t_rest < 3.0
    assert dampings[-1] == 100.0 and states[-1] == ctl.REST


def test_x_is_measured_from_the_movement_start():
    ctl = _controller(law=ConstantLaw(16.0, 40.0))  # constant law with a spring
    ctl.adm.origin_m = 0.05  # robot rests at 5 cm
    for i in range(200):
        ctl.step(i * DT, 2.0)
    # Spring acts about the onset position 0.05 m, not about 0: x stays small and positive.
    assert ctl.adm.origin_m == pytest.approx(0.05)
    assert 0 < ctl.adm.x_m < 2.0 / 40.0


def test_constant_law_ignores_rest_state_but_still_detects():
    ctl = _controller(law=ConstantLaw(16.0, 0.0))
    ctl.step(0.0, 0.0)
    assert ctl.damping_nspm == 16.0 and ctl.state == ctl.REST
    ctl.step(DT, 3.0)
    assert ctl.state == ctl.MOVE and ctl.damping_nspm == 16.0


def test_velocity_mode_needs_motion():
    ctl = _controller(mode="velocity")
    # 0.8 N is below no threshold in velocity mode; the robot must reach 1 cm/s first.
    t_on = None
    for i in range(2000):
        ctl.step(i * DT, 1.5)
        if ctl.state == ctl.MOVE:
            t_on = i * DT
            break
    assert t_on is not None and t_on > 0.0
    # At rest c = 100 N s/m, so 1.5 N drives at most 1.5 cm/s: onset when v passes 1 cm/s.
    assert abs(ctl.adm.v_mps) == pytest.approx(0.01, abs=1e-3)


def test_both_mode_requires_force_and_velocity():
    ctl = _controller(mode="both")
    ctl.step(0.0, 5.0)  # force above threshold, velocity still ~0
    assert ctl.state == ctl.REST


def test_onset_rebases_to_where_the_robot_drifted_at_rest():
    """x is measured from the onset position, not from the last rest transition."""
    # A stiff law that uses the rest state (c = 100 N s/m, k = 0 between movements).
    stiff = ScheduleLaw(
        shape="linear", c0_nspm=16.0, c_inf_nspm=16.0, k0_npm=200.0, k_inf_npm=200.0
    )
    ctl = _controller(mode="force", law=stiff)
    # 0.5 N is below the 1 N onset threshold: at rest (c = 100 N s/m) the robot creeps at
    # 5 mm/s without an onset; after 2 s it is 1 cm from where the admittance was based.
    for i in range(2000):
        ctl.step(i * DT, 0.5)
    assert ctl.state == ctl.REST
    drifted = ctl.adm.position_m
    assert drifted == pytest.approx(0.01, rel=0.01) and ctl.adm.origin_m == 0.0
    ctl.step(2000 * DT, 3.0)  # onset
    assert ctl.state == ctl.MOVE
    assert ctl.events[-1][1] == "onset" and ctl.events[-1][2] == drifted
    # The step after the rebase integrated from x = 0: the spring force is k x of this step only.
    assert ctl.adm.origin_m == drifted
    assert 0.0 < ctl.adm.x_m < 3.0 * DT / 16.0  # at most one period at the force's speed


def test_both_mode_waits_for_the_velocity_and_never_fires_on_force_alone():
    # 1.5 N at rest (c = 100 N s/m) drives towards 1.5 cm/s: force is above its 1 N threshold
    # from the first tick, the velocity passes 1 cm/s later; "both" fires then, "force" at once.
    onsets = {}
    for mode in ("force", "both"):
        ctl = _controller(mode=mode)
        for i in range(3000):
            ctl.step(i * DT, 1.5)
            if ctl.state == ctl.MOVE:
                onsets[mode] = (i, abs(ctl.adm.v_mps))
                break
    assert onsets["force"][0] == 0
    i_both, v_both = onsets["both"]
    assert i_both > 10 and v_both > 0.01
    # 0.9 N: the velocity would pass 1 cm/s (terminal 9 mm/s: it never does) -- no onset.
    ctl = _controller(mode="both")
    for i in range(3000):
        ctl.step(i * DT, 0.9)
    assert ctl.state == ctl.REST and not ctl.events


def test_a_held_force_keeps_the_movement_on():
    """The end rule needs speed AND force below their thresholds: a held force keeps MOVE."""
    ctl = _controller(mode="force", law=ConstantLaw(16.0, 400.0))
    # 2 N against a 400 N/m spring: the robot settles 5 mm out, its speed -> 0, the force stays.
    for i in range(3000):
        ctl.step(i * DT, 2.0)
    assert abs(ctl.adm.v_mps) < 1e-4 and ctl.state == ctl.MOVE
    assert [e[1] for e in ctl.events] == ["onset"]
    # Below the 0.5 N end threshold the movement ends after the 0.1 s hold.
    for i in range(3000, 3500):
        ctl.step(i * DT, 0.3)
    assert ctl.state == ctl.REST and [e[1] for e in ctl.events] == ["onset", "rest"]


def test_the_logged_impedance_is_the_one_the_step_started_with():
    law = ScheduleLaw(c0_nspm=100.0, c_inf_nspm=16.0, k0_npm=50.0, k_inf_npm=0.0, tau_s=0.09)
    ctl = _controller(mode="force", law=law)
    ctl.step(0.0, 0.0)
    assert (ctl.damping_nspm, ctl.stiffness_npm) == (100.0, 0.0)  # rest
    ctl.step(DT, 5.0)  # onset at t = 1 ms: the law's clock starts at 0
    assert (ctl.damping_nspm, ctl.stiffness_npm) == law.damping_stiffness(0.0, 0.0, 0.0, 0.0)
    ctl.step(2 * DT, 5.0)
    assert ctl.damping_nspm == pytest.approx(16.0 + 84.0 * math.exp(-DT / 0.09), rel=1e-14)
