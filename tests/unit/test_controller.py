"""The Fig. 15 state machine: rest -> onset -> schedule -> end -> rest."""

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
