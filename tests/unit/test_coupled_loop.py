"""The linear loop (coopcarry.coupled_loop) against the controller's own step, an analytic
characteristic equation, and the timing of its reading, filter and delay line."""

import math

import numpy as np
import pytest

from coopcarry.admittance import Admittance
from coopcarry.coupled_loop import (
    MARGINAL_TOLERANCE,
    LinearPlant,
    LoopGains,
    Stability,
    admittance_step,
    closed_loop_matrix,
    stability,
)


@pytest.mark.parametrize(
    "mass, damping, stiffness",
    [(1.0, 16.0, 0.0), (0.3, 100.0, 50.0), (2.5, 3.0, 400.0), (0.0, 16.0, 0.0), (0.0, 80.0, 30.0)],
)
def test_the_admittance_step_is_the_controllers_runge_kutta_step(mass, damping, stiffness):
    """The matrices (a Taylor series for M > 0, a scalar RK4 factor for M = 0) against the
    admittance the loop steps, from random states and forces."""
    h = 1e-3
    phi, gam, a_row, a_force = admittance_step(mass, damping, stiffness, h)
    rng = np.random.default_rng(3)
    for _ in range(20):
        x, v, f = rng.normal(0.0, [0.1, 0.3, 20.0])
        adm = Admittance(mass_kg=mass, dt_s=h)
        adm.x_m, adm.v_mps = float(x), float(v)
        adm.integrate(float(f), damping, stiffness, damping, stiffness, damping, stiffness)
        new = phi @ [x, v] + gam * f
        assert new == pytest.approx([adm.x_m, adm.v_mps], rel=1e-12, abs=1e-15)
        if mass > 0.0:
            assert a_row @ new + a_force * f == pytest.approx(adm.a_mps2, rel=1e-12, abs=1e-12)


def test_a_first_order_admittance_needs_damping():
    with pytest.raises(ValueError, match="damping > 0"):
        admittance_step(0.0, 0.0, 10.0, 1e-3)


def _spring_plant(k_env: float, h: float, c_env: float = 0.0) -> LinearPlant:
    """A carriage that is where it was told a period ago, on a spring of ``k_env`` to ground,
    with a damper of ``c_env`` on the commanded velocity (the reading ``k_env x + c_env
    v_cmd``), and a hand that decays to rest on its own."""
    A = np.diag([0.0, 0.5, 0.5])
    B = np.zeros((3, 3))
    B[0, 0] = 1.0  # x' = x_cmd
    return LinearPlant(
        A=A, B=B, reading_state=np.array([k_env, 0.0, 0.0]),
        reading_input=np.array([0.0, c_env, 0.0]),
        motor_position_input=0, motor_velocity_input=1, muscle_input=2, hand_position_state=1,
        hand_velocity_state=2, dt_s=h,
    )  # fmt: skip


def _gains(**kw):
    base = dict(virtual_mass_kg=1.0, damping_nspm=2.0, stiffness_npm=3.0, lowpass_alpha=1.0,
                handle_mass_compensation_kg=0.0, delay_ticks=0, arm_stiffness_npm=0.0,
                arm_damping_nspm=0.0)  # fmt: skip
    base.update(kw)
    return LoopGains(**base)


@pytest.mark.parametrize("m_comp, c_env", [(0.0, 0.0), (0.5, 0.0), (0.0, 1.5)])
def test_an_admittance_on_a_spring_has_the_roots_of_its_continuous_equation(m_comp, c_env):
    """At a short period the loop's slow eigenvalues are exp(s h) for the roots s of
    (M - m_comp) s^2 + (C + c_env) s + (K + k_env) = 0: the force estimate pushes back on the
    spring (a sign error gives a real positive root), the handle compensation adds its mass
    back (with the wrong sign the roots move) and the velocity set-point reaches the damper."""
    h, k_env, M, C, K = 1e-5, 5.0, 1.0, 2.0, 3.0
    loop = closed_loop_matrix(_spring_plant(k_env, h, c_env),
                              _gains(handle_mass_compensation_kg=m_comp))  # fmt: skip
    eig = np.linalg.eigvals(loop)
    slow = eig[np.argsort(-np.abs(eig))[:2]]
    s = np.sort_complex(np.log(slow.astype(complex)) / h)
    want = np.sort_complex(np.roots([M - m_comp, C + c_env, K + k_env]))
    assert s == pytest.approx(want, rel=1e-3)
    assert stability(loop, h).verdict == "stable"


def test_a_first_order_admittance_on_a_spring_relaxes_at_its_rate():
    """M = 0: C v + (K + k_env) x = 0 decays at (K + k_env) / C."""
    h = 1e-5
    loop = closed_loop_matrix(_spring_plant(5.0, h), _gains(virtual_mass_kg=0.0))
    eig = np.linalg.eigvals(loop)
    slow = eig[np.argmax(np.abs(eig))]
    assert math.log(abs(slow)) / h == pytest.approx(-(3.0 + 5.0) / 2.0, rel=1e-3)


@pytest.mark.parametrize("delay", [0, 1, 2, 5])
def test_the_delay_line_puts_the_boundary_where_levin_and_may_put_it(delay):
    """A first-order admittance (M = 0, K = 0) on the spring plant is the difference-delay
    equation y_{n+1} = y_n - a y_{n-k}, a = h k_env / C, with k = delay + 1 (the plant's period
    and the reading's): stable exactly for 0 < a < 2 cos(k pi / (2k + 1)) (Levin & May 1976,
    Theor. Popul. Biol. 9:178). A delay line one period short or long moves the boundary."""
    h, c = 1e-3, 10.0
    k = delay + 1
    bound = 2.0 * math.cos(k * math.pi / (2 * k + 1))
    for factor, verdict in ((0.98, "stable"), (1.02, "unstable")):
        k_env = factor * bound * c / h
        loop = closed_loop_matrix(_spring_plant(k_env, h),
                                  _gains(virtual_mass_kg=0.0, damping_nspm=c, stiffness_npm=0.0,
                                         delay_ticks=delay))  # fmt: skip
        assert stability(loop, h).verdict == verdict, (factor, delay)


def _probe_plant() -> LinearPlant:
    """One state that holds its value and is read as it is: a reading to follow."""
    return LinearPlant(
        A=np.array([[1.0]]), B=np.zeros((1, 3)), reading_state=np.array([1.0]),
        reading_input=np.zeros(3), motor_position_input=0, motor_velocity_input=1,
        muscle_input=2, hand_position_state=0, hand_velocity_state=0, dt_s=1e-3,
    )  # fmt: skip


@pytest.mark.parametrize("delay", [0, 1, 3])
def test_a_reading_reaches_the_controller_one_period_plus_the_delay_later(delay):
    """The loop acts on the previous step's reading, and ``delay`` periods later still."""
    loop = closed_loop_matrix(_probe_plant(), _gains(delay_ticks=delay))
    ix_s = 1 + 4
    x = np.zeros(loop.shape[0])
    x[0] = 1.0  # the plant's state, read at every step
    seen = []
    for _ in range(delay + 3):
        x = loop @ x
        seen.append(x[ix_s])
        x[0] = 0.0 if len(seen) == 1 else x[0]  # read once, at the first step
    first = next(i for i, v in enumerate(seen) if v != 0.0)
    assert first == delay
    assert seen[delay] == 1.0


def test_the_force_low_pass_is_first_order_on_the_reading():
    alpha = 0.2
    loop = closed_loop_matrix(_probe_plant(), _gains(lowpass_alpha=alpha))
    ix_l, ix_s = 1 + 3, 1 + 4
    row = np.zeros(loop.shape[0])
    row[ix_l], row[ix_s] = 1.0 - alpha, alpha
    assert np.array_equal(loop[ix_l], row)


def test_the_muscles_act_on_the_hand_through_the_plant_input():
    """u_muscle = -k_arm x_hand - c_arm v_hand enters the plant by its muscle column."""
    h = 1e-3
    A = np.eye(2)
    B = np.zeros((2, 3))
    B[1, 2] = h  # the muscle force accelerates the hand
    plant = LinearPlant(A=A, B=B, reading_state=np.zeros(2), reading_input=np.zeros(3),
                        motor_position_input=0, motor_velocity_input=1, muscle_input=2,
                        hand_position_state=0, hand_velocity_state=1, dt_s=h)  # fmt: skip
    loop = closed_loop_matrix(plant, _gains(arm_stiffness_npm=400.0, arm_damping_nspm=30.0))
    assert loop[1, 0] == pytest.approx(-400.0 * h) and loop[1, 1] == pytest.approx(1 - 30.0 * h)


def test_stability_reads_the_dominant_modes_growth_and_frequency():
    dt, r, theta = 1e-3, 1.01, 0.3
    rot = r * np.array([[math.cos(theta), -math.sin(theta)], [math.sin(theta), math.cos(theta)]])
    loop = np.block([[rot, np.zeros((2, 1))], [np.zeros((1, 2)), np.array([[0.5]])]])
    st = stability(loop, dt)
    assert st.spectral_radius == pytest.approx(r)
    assert st.growth_per_s == pytest.approx(math.log(r) / dt)
    assert st.frequency_hz == pytest.approx(theta / (2 * math.pi * dt))
    assert st.verdict == "unstable"
    assert Stability(0.99, -10.0, 0.0).verdict == "stable"
    assert Stability(1.0 + MARGINAL_TOLERANCE / 2, 0.0, 0.0).verdict == "marginal"


def test_bad_admittances_and_delays_are_refused_with_their_values():
    with pytest.raises(ValueError, match=r"the virtual mass must be >= 0, got -0.5"):
        admittance_step(-0.5, 16.0, 0.0, 1e-3)
    with pytest.raises(ValueError, match=r"^a first-order admittance \(virtual mass 0\) needs"):
        admittance_step(0.0, -1.0, 0.0, 1e-3)
    with pytest.raises(ValueError, match=r"delay_ticks must be >= 0, got -1"):
        closed_loop_matrix(_spring_plant(100.0, 1e-3), _gains(delay_ticks=-1))


def test_a_lightly_damped_first_order_admittance_integrates_the_force():
    # 0.5 N s/m and no stiffness: x' = f / c exactly, whatever the step.
    phi, gam, _, _ = admittance_step(0.0, 0.5, 0.0, 1e-3)
    assert gam == pytest.approx([1e-3 / 0.5, 1.0 / 0.5]) and phi[0, 0] == 1.0


@pytest.mark.parametrize("delay", [0, 3])
def test_the_loop_state_is_the_plant_five_controller_states_and_the_delay_line(delay):
    plant = _spring_plant(100.0, 1e-3)
    loop = closed_loop_matrix(plant, _gains(delay_ticks=delay))
    assert loop.shape == (3 + 5 + delay, 3 + 5 + delay)


def test_a_loop_that_dies_out_in_finite_time_has_no_growth_rate():
    st = stability(np.zeros((3, 3)), 1e-3)  # every mode at 0 (a pure delay line)
    assert st.spectral_radius == 0.0 and st.growth_per_s == -math.inf
    half = stability(np.diag([0.5, 0.25]), 1e-3)  # a decaying mode inside the unit circle
    assert half.growth_per_s == pytest.approx(math.log(0.5) / 1e-3)
