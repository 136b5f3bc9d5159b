"""Simulated human force laws against their defining equations."""

import numpy as np
import pytest

from coopcarry.filters import first_order_alpha
from coopcarry.human import FollowerArm, LeaderArm
from coopcarry.subjects import BUNDLED, RANDOM_RANGES, make_subject, random_subject

DT = 1e-3


def test_leader_activation_is_first_order_step_response():
    s = BUNDLED["s2"].with_overrides({"max_force_n": 1e3})
    n = 200
    arm = LeaderArm(
        subject=s,
        x_eq_m=np.full(n, 0.01),
        v_eq_mps=np.zeros(n),
        f_ff_n=np.zeros(n),
        noise_n=np.zeros(n),
        dt_s=DT,
    )
    forces = [arm.step(i, 0.0, 0.0) for i in range(n)]
    u = s.stiffness_npm * 0.01
    tau = s.activation_tau_s
    # Exact discrete first-order response: f_n = u (1 - (1 - alpha)^(n+1)).
    alpha = first_order_alpha(time_constant_s=tau, dt_s=DT)
    expected = u * (1 - (1 - alpha) ** np.arange(1, n + 1))
    assert np.allclose(forces, expected, rtol=1e-12)
    # ... which samples the continuous response u (1 - e^{-t/tau}).
    assert forces[round(tau / DT) - 1] == pytest.approx(u * (1 - np.exp(-1)), rel=1e-9)


def test_leader_saturates():
    s = BUNDLED["s1"]
    n = 500
    arm = LeaderArm(
        subject=s,
        x_eq_m=np.full(n, 1.0),
        v_eq_mps=np.zeros(n),
        f_ff_n=np.zeros(n),
        noise_n=np.zeros(n),
        dt_s=DT,
    )
    f = [arm.step(i, 0.0, 0.0) for i in range(n)]
    assert max(f) == s.max_force_n


def test_follower_schedule_starts_after_reaction_delay():
    s = BUNDLED["s1"]
    arm = FollowerArm(
        subject=s,
        noise_n=np.zeros(2000),
        dt_s=DT,
        onset_velocity_mps=0.005,
        end_hold_s=0.2,
        rest_origin_tau_s=0.2,
        start_m=0.0,
    )
    x = 0.0
    log = []
    for i in range(2000):
        t = i * DT
        v = 0.1 if 0.3 <= t < 1.0 else 0.0
        f = arm.step(i, t, x, v)
        log.append((t, arm.state, arm.damping_nspm, arm.stiffness_npm, arm.x_start_m, f, x, v))
        x += v * DT
    log = np.array(log)
    t, state, c, k, x0, f, xs, vs = log.T
    felt = np.flatnonzero(state == FollowerArm.DELAY)[0]
    start = np.flatnonzero(state == FollowerArm.MOVE)[0]
    assert t[felt] == pytest.approx(0.3)
    assert t[start] - t[felt] == pytest.approx(s.reaction_delay_s, abs=DT / 2)
    # At rest and during the delay: the schedule's final values; then c0 at the clock start.
    assert c[felt] == s.follower_c_inf_nspm and c[start] == s.follower_c0_nspm
    assert k[start + 100] == pytest.approx(
        s.follower_k_inf_npm
        + (s.follower_k0_npm - s.follower_k_inf_npm) * np.exp(-0.1 / s.follower_tau_s)
    )
    # The applied force is exactly -(c v + k (x - x_start)).
    assert np.allclose(f, -(c * vs + k * (xs - x0)), atol=1e-12)
    # Back at rest once still for end_hold_s.
    assert state[-1] == FollowerArm.REST


def test_random_subjects_are_seeded_and_in_range():
    a = random_subject(np.random.default_rng(7))
    b = random_subject(np.random.default_rng(7))
    c = random_subject(np.random.default_rng(8))
    assert a == b and a != c
    for key, (lo, hi) in RANDOM_RANGES.items():
        assert lo <= getattr(a, key) <= hi
    assert make_subject("s3", np.random.default_rng(0), {"hand_mass_kg": 1.0}).hand_mass_kg == 1.0


def test_leader_saturates_both_ways():
    """The muscle force is clipped at +max and at -max (a pull and a push)."""
    s = BUNDLED["s1"]
    for sign in (1.0, -1.0):
        n = 500
        arm = LeaderArm(
            subject=s,
            x_eq_m=np.full(n, sign * 1.0),  # 1 m from the hand: k x is far beyond max_force_n
            v_eq_mps=np.zeros(n),
            f_ff_n=np.zeros(n),
            noise_n=np.zeros(n),
            dt_s=DT,
        )
        forces = np.array([arm.step(i, 0.0, 0.0) for i in range(n)])
        assert forces[-1] == sign * s.max_force_n
        assert np.all(np.abs(forces) <= s.max_force_n)


def test_leader_intrinsic_impedance_acts_at_once_and_only_the_command_lags():
    """A hand displaced from a settled equilibrium meets -k dx - c v on that very tick (intrinsic
    muscle impedance has no activation lag); a shift of the equilibrium (a neural command)
    builds up through the activation's first-order lag."""
    s = BUNDLED["s2"].with_overrides({"max_force_n": 1e4})
    n = 300
    x0 = 0.05
    arm = LeaderArm(subject=s, x_eq_m=np.full(n, x0), v_eq_mps=np.zeros(n), f_ff_n=np.zeros(n),
                    noise_n=np.zeros(n), dt_s=DT, start_m=x0)  # fmt: skip
    assert arm.step(0, x0, 0.0) == 0.0  # settled at the start: no force
    # The hand pushed 1 cm and moving at 0.2 m/s: the full spring-damper force at once.
    f = arm.step(1, x0 + 0.01, 0.2)
    assert f == pytest.approx(-s.stiffness_npm * 0.01 - s.damping_nspm * 0.2, rel=1e-12)
    # Back at the equilibrium and at rest: no force left over (nothing was filtered).
    assert arm.step(2, x0, 0.0) == pytest.approx(0.0, abs=1e-12)
    # An equilibrium step of 1 cm with the hand held: the force rises with the activation lag.
    x_eq = np.concatenate([np.full(10, x0), np.full(n - 10, x0 + 0.01)])
    arm = LeaderArm(subject=s, x_eq_m=x_eq, v_eq_mps=np.zeros(n), f_ff_n=np.zeros(n),
                    noise_n=np.zeros(n), dt_s=DT, start_m=x0)  # fmt: skip
    forces = np.array([arm.step(i, x0, 0.0) for i in range(n)])
    alpha = first_order_alpha(time_constant_s=s.activation_tau_s, dt_s=DT)
    k_step = np.arange(1, n - 10 + 1)
    expected = s.stiffness_npm * 0.01 * (1 - (1 - alpha) ** k_step)
    np.testing.assert_allclose(forces[10:], expected, rtol=1e-9)
    assert np.all(forces[:10] == 0.0)
