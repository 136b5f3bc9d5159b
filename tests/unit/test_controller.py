"""The Fig. 15 state machine: rest -> onset -> schedule -> end -> rest."""

import math

import numpy as np
import pytest

from coopcarry.admittance import Admittance
from coopcarry.controller import FollowerController, OnsetRule
from coopcarry.impedance import ConstantLaw, ScheduleLaw
from coopcarry.safety import UNLIMITED

from ..spies import SpyAdmittance

DT = 1e-3


def _rule(**kw):
    base = dict(
        mode="force",
        force_threshold_n=1.0,
        velocity_threshold_mps=0.01,
        end_velocity_mps=0.005,
        end_force_n=0.5,
        end_hold_s=0.1,
        min_duration_s=0.2,
    )
    return OnsetRule(**{**base, **kw})


def _controller(mode="force", law=None):
    law = law or ScheduleLaw(c0_nspm=100.0, c_inf_nspm=16.0, k0_npm=50.0, k_inf_npm=0.0, tau_s=0.09)
    adm = Admittance(mass_kg=1.0, dt_s=DT)
    rule = _rule(mode=mode)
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


class _RecordingLaw:
    """A law whose values depend on every argument, recording each call ``(t, x, v, f)``."""

    def __init__(self, c_nspm: float = 50.0) -> None:
        self.c = c_nspm
        self.calls: list[tuple[float, float, float, float]] = []

    def damping_stiffness(self, t_s, x_m, v_mps, f_n):
        self.calls.append((t_s, x_m, v_mps, f_n))
        return self.c + 10.0 * t_s + 100.0 * abs(v_mps) + 0.1 * abs(f_n), 5.0 + 1000.0 * abs(x_m)


def _follower(law, rule, mass_kg=0.0, dt_s=DT):
    """A follower resting at c = 100 N s/m (``mass_kg = 0``: v = f / c within the period)."""
    adm = Admittance(mass_kg=mass_kg, dt_s=dt_s)
    return FollowerController(law=law, rest=ConstantLaw(100.0, 0.0), admittance=adm, rule=rule)


def test_the_laws_see_the_stage_times_and_the_periods_start_state():
    """Each period calls the law at the law clock's t, t + h/2 and t + h with the position,
    velocity and force of the period's start; at rest the rest law's clock stays at 0."""
    move, rest = _RecordingLaw(50.0), _RecordingLaw(100.0)
    adm = Admittance(mass_kg=1.0, dt_s=DT)
    ctl = FollowerController(law=move, rest=rest, admittance=adm, rule=_rule())
    assert rest.calls == [(0.0, 0.0, 0.0, 0.0)] and not move.calls  # the initial values
    assert (ctl.damping_nspm, ctl.stiffness_npm) == (100.0, 5.0)
    assert ctl.law is move and ctl.rest is rest and ctl.envelope is UNLIMITED
    assert ctl.onset_time_s == 0.0 and ctl.state == ctl.REST
    for i in range(40):  # rest, drifting under 0.8 N
        t = 0.5 + i * DT
        x, v = adm.x_m, adm.v_mps
        ctl.step(t, 0.8)
        assert rest.calls[-3:] == [(0.0, x, v, 0.8), (0.5 * DT, x, v, 0.8), (DT, x, v, 0.8)]
    assert adm.v_mps > 0.0 and not move.calls
    v = adm.v_mps
    ctl.step(0.54, 3.0)  # onset: x is rebased to 0 and the movement law's clock starts at 0
    assert ctl.onset_time_s == 0.54 and ctl.state == ctl.MOVE
    assert move.calls == [(0.0, 0.0, v, 3.0), (0.5 * DT, 0.0, v, 3.0), (DT, 0.0, v, 3.0)]
    for i in range(1, 40):
        t = 0.54 + i * DT
        tl = t - 0.54
        x, v = adm.x_m, adm.v_mps
        ctl.step(t, 3.0)
        assert move.calls[-3:] == [
            (tl, x, v, 3.0),
            (tl + 0.5 * DT, x, v, 3.0),
            (tl + DT, x, v, 3.0),
        ]


def test_a_non_constant_rest_law_is_evaluated_every_period():
    """Only exactly ConstantLaw takes the constant shortcut: a rest law that depends on the
    velocity changes its damping as the robot drifts."""
    rest = _RecordingLaw(100.0)
    adm = SpyAdmittance(mass_kg=1.0, dt_s=DT)
    ctl = FollowerController(law=_RecordingLaw(), rest=rest, admittance=adm, rule=_rule())
    for i in range(200):
        ctl.step(i * DT, 0.8)
    c0s = [s[0] for s in adm.stages]
    assert c0s[0] == 100.0 + 0.1 * 0.8 and c0s[-1] > 100.0 + 100.0 * 0.9 * abs(adm.v_mps)
    # And a constant movement law with a stiffness is held at its value in every stage.
    adm2 = SpyAdmittance(mass_kg=1.0, dt_s=DT)
    ctl2 = FollowerController(law=ConstantLaw(16.0, 40.0), rest=ConstantLaw(100.0, 0.0),
                              admittance=adm2, rule=_rule())  # fmt: skip
    ctl2.step(0.0, 3.0)
    ctl2.step(DT, 3.0)
    assert adm2.stages[-1] == (16.0, 40.0) * 3


@pytest.mark.parametrize(("end_hold_s", "ticks"), [(0.1, 100), (0.0, 1), (0.0035, 4)])
def test_the_movement_ends_on_the_quiet_tick_that_completes_the_end_hold(end_hold_s, ticks):
    """Quiet (|v| < 5 mm/s and |f| < 0.5 N) for end_hold_s / dt periods, at least one: the
    state turns REST on the tick that completes the count, not one earlier or later."""
    ctl = _follower(ConstantLaw(16.0, 0.0), _rule(end_hold_s=end_hold_s, min_duration_s=0.0))
    adm = ctl.adm
    first_quiet = None
    for i in range(400):
        f = 3.0 if i < 50 else 0.02  # 0.02 N / 16 N s/m = 1.25 mm/s: quiet
        quiet = abs(adm.v_mps) < 0.005 and abs(f) < 0.5
        if quiet and first_quiet is None and ctl.state == ctl.MOVE:
            first_quiet = i
        ctl.step(i * DT, f)
        if ctl.state == ctl.REST:
            break
    assert first_quiet == 51  # v was still 3/16 m/s at the start of tick 50
    assert i == first_quiet + ticks - 1


def test_the_movement_lasts_at_least_its_minimum_duration():
    """Quiet from 2 ms after onset: rest comes exactly min_duration_s after onset (a clock
    of 1/1024 s so the times are exact)."""
    dt = 1.0 / 1024
    rule = _rule(end_hold_s=0.0, min_duration_s=0.25)
    ctl = _follower(ConstantLaw(16.0, 0.0), rule, dt_s=dt)
    for i in range(2048):
        ctl.step(i * dt, 3.0 if i == 512 else 0.0)
    assert [(round(e[0] * 1024), e[1]) for e in ctl.events] == [(512, "onset"), (768, "rest")]


def test_forces_and_velocities_exactly_at_a_threshold_do_not_cross_it():
    """Strictly above the onset thresholds, strictly below the end thresholds. The first-order
    admittance makes v = f / c exact: 1 N / 100 N s/m is exactly the 1 cm/s threshold."""

    def run(mode, f, law=None, n=3):
        ctl = _follower(law or ConstantLaw(16.0, 0.0), _rule(mode=mode))
        for i in range(n):
            ctl.step(i * DT, f)
        return ctl

    assert run("force", 1.0).state == FollowerController.REST
    assert run("force", math.nextafter(1.0, 2.0)).state == FollowerController.MOVE
    c100 = ConstantLaw(100.0, 0.0)  # the constant law has no rest state: 100 N s/m throughout
    assert run("velocity", 1.0, law=c100).state == FollowerController.REST  # v = 0.01 exactly
    assert run("velocity", 1.0001, law=c100).state == FollowerController.MOVE
    # End: |f| = 0.5 N exactly is not quiet (c = 1000 N s/m keeps v at 0.5 mm/s).
    held = run("force", 3.0, law=ConstantLaw(1000.0, 0.0), n=1)
    for i in range(1, 600):
        held.step(i * DT, 0.5)
    assert held.state == FollowerController.MOVE
    # |v| = 5 mm/s exactly (0.25 N / 50 N s/m) is not quiet either.
    slow = run("force", 3.0, law=ConstantLaw(50.0, 0.0), n=1)
    for i in range(1, 600):
        slow.step(i * DT, 0.25)
    assert slow.adm.v_mps == 0.005 and slow.state == FollowerController.MOVE


def test_either_fires_on_the_force_alone_and_on_the_velocity_alone():
    force_only = _controller(mode="either")
    force_only.step(0.0, 5.0)  # velocity still 0
    assert force_only.state == force_only.MOVE
    ctl = _follower(ConstantLaw(16.0, 0.0), _rule(mode="either", force_threshold_n=1e9), 1.0)
    adm = ctl.adm
    for i in range(3000):
        ctl.step(i * DT, 1.5)
        if ctl.state == ctl.MOVE:
            break
    assert ctl.state == ctl.MOVE and abs(adm.v_mps) > 0.01


def test_an_unknown_onset_mode_is_named():
    with pytest.raises(
        ValueError, match=r"^unknown onset mode 'any'; valid: force, velocity, either, both$"
    ):
        OnsetRule(mode="any")


def test_the_quiet_count_starts_at_the_onset():
    """A one-tick push into heavy damping (3 N / 1000 N s/m = 3 mm/s): quiet from the first
    period after onset, so rest comes exactly end_hold_s / dt periods later."""
    ctl = _follower(ConstantLaw(1000.0, 0.0), _rule(min_duration_s=0.0))
    for i in range(300):
        ctl.step(i * DT, 3.0 if i == 0 else 0.0)
    assert [(round(e[0] / DT), e[1]) for e in ctl.events] == [(0, "onset"), (100, "rest")]


def test_the_velocity_switched_law_switches_once_per_movement():
    """Ikeura & Inooka's switch to high damping is one event of a movement: once the law gives
    it (decelerating below the switching speed) the controller holds it, even when the rule
    alone reads the next state as accelerating (the force back above c_low v: it chattered
    16/100 about 20 times a movement), and the next onset starts low again."""
    from coopcarry.comparison_laws import VelocitySwitchedLaw

    law = VelocitySwitchedLaw(low_damping_nspm=16.0, high_damping_nspm=100.0,
                              switch_speed_mps=0.05)  # fmt: skip
    ctl = _controller(law=law)

    def force(t):  # push, brake, a light push the rule alone reads as accelerating, let go
        return 3.0 if t < 0.3 else (-2.0 if t < 0.45 else (0.3 if t < 0.6 else 0.0))

    damping, speed = [], []
    for i in range(1500):
        t = i * DT
        ctl.step(t, force(t) if t < 1.0 else (3.0 if t < 1.2 else 0.0))
        damping.append(ctl.damping_nspm)
        speed.append(ctl.adm.v_mps)
    c, v = np.array(damping), np.array(speed)
    onsets = [e[0] for e in ctl.events if e[1] == "onset"]
    assert len(onsets) == 2 and onsets[0] == 0.0 and 1.0 <= onsets[1] < 1.01
    first = c[: round(onsets[1] / DT)]
    up = int(np.flatnonzero(first == 100.0)[0])
    assert np.all(first[1:up] == 16.0) and abs(v[up - 1]) < 0.05  # the switch, decelerating
    light = round(0.5 / DT)  # f = 0.3 N > 16 v here: the rule alone gives 16
    assert (
        0.3 - 16.0 * v[light - 1] > 0.0
        and law.damping_stiffness(0.5, 0.0, v[light - 1], 0.3)[0] == 16.0
    )
    rest = next(e[0] for e in ctl.events if e[1] == "rest")
    assert 0.5 < rest < onsets[1]
    assert np.all(first[up : round(rest / DT)] == 100.0)  # held to the end of the movement
    assert c[round(onsets[1] / DT) + 1] == 16.0  # the next movement starts low
