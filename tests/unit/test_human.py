"""Simulated human force laws against their defining equations."""

import numpy as np
import pytest

from coopcarry.filters import first_order_alpha
from coopcarry.human import FollowerArm, LeaderArm
from coopcarry.subjects import BUNDLED, RANDOM_RANGES, make_subject, random_subject
from coopcarry.trajectory import MovementPlan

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
    forces = [arm.step(i, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0) for i in range(n)]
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
    f = [arm.step(i, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0) for i in range(n)]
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
        forces = np.array([arm.step(i, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0) for i in range(n)])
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
    assert arm.step(0, 0.0, x0, 0.0, 0.0, 0.0, 0.0) == 0.0  # settled at the start: no force
    # The hand pushed 1 cm and moving at 0.2 m/s: the full spring-damper force at once.
    f = arm.step(1, 0.0, x0 + 0.01, 0.2, 0.0, 0.0, 0.0)
    assert f == pytest.approx(-s.stiffness_npm * 0.01 - s.damping_nspm * 0.2, rel=1e-12)
    # Back at the equilibrium and at rest: no force left over (nothing was filtered).
    assert arm.step(2, 0.0, x0, 0.0, 0.0, 0.0, 0.0) == pytest.approx(0.0, abs=1e-12)
    # An equilibrium step of 1 cm with the hand held: the force rises with the activation lag.
    x_eq = np.concatenate([np.full(10, x0), np.full(n - 10, x0 + 0.01)])
    arm = LeaderArm(subject=s, x_eq_m=x_eq, v_eq_mps=np.zeros(n), f_ff_n=np.zeros(n),
                    noise_n=np.zeros(n), dt_s=DT, start_m=x0)  # fmt: skip
    forces = np.array([arm.step(i, 0.0, x0, 0.0, 0.0, 0.0, 0.0) for i in range(n)])
    alpha = first_order_alpha(time_constant_s=s.activation_tau_s, dt_s=DT)
    k_step = np.arange(1, n - 10 + 1)
    expected = s.stiffness_npm * 0.01 * (1 - (1 - alpha) ** k_step)
    np.testing.assert_allclose(forces[10:], expected, rtol=1e-9)
    assert np.all(forces[:10] == 0.0)


def _smooth_plan(n: int, amplitude_m: float = 0.15) -> tuple[np.ndarray, np.ndarray]:
    """A minimum-jerk movement over ticks 100..n-100 (position, velocity), written out here."""
    t = np.arange(n) * DT
    t0, d = 100 * DT, (n - 200) * DT
    s = np.clip((t - t0) / d, 0.0, 1.0)
    x = amplitude_m * (10 * s**3 - 15 * s**4 + 6 * s**5)
    v = amplitude_m / d * (30 * s**2 - 60 * s**3 + 30 * s**4)
    return x, v


def test_anticipated_command_makes_the_activation_follow_the_plan():
    """With the inverse of the known activation filter the activation equals the planned command
    u = k x_eq + c v_eq + f_ff on every tick; without it, it lags u by about tau_a."""
    s = BUNDLED["s2"].with_overrides({"max_force_n": 1e4})
    n = 1200
    x_eq, v_eq = _smooth_plan(n)
    u = s.stiffness_npm * x_eq + s.damping_nspm * v_eq
    acts = {}
    for anticipate in (True, False):
        arm = LeaderArm(subject=s, x_eq_m=x_eq, v_eq_mps=v_eq, f_ff_n=np.zeros(n),
                        noise_n=np.zeros(n), dt_s=DT, anticipate_activation=anticipate)  # fmt: skip
        a = []
        for i in range(n):
            arm.step(i, i * DT, 0.0, 0.0, 0.0, 0.0, 0.0)
            a.append(arm.activation_n)
        acts[anticipate] = np.array(a)
    np.testing.assert_allclose(acts[True], u, rtol=0, atol=1e-9 * np.abs(u).max())
    # Without: a first-order lag, a(t) ~ u(t - tau) on the smooth plan.
    lag = round(s.activation_tau_s / DT)
    mid = slice(300, 900)
    assert np.abs(acts[False][mid] - u[mid]).max() > 0.1 * np.abs(u).max() * lag / (n - 200)
    np.testing.assert_allclose(acts[False][mid], u[300 - lag : 900 - lag], atol=0.01 * u.max())


def test_motor_noise_is_signal_dependent_with_a_floor():
    """The command's noise is xi_i sqrt(floor^2 + (cv f_(i-1))^2): the previous tick's force,
    not this tick's (a time-index slip fails), the floor at zero force, and its spread grows
    with the force (Harris & Wolpert 1998)."""
    from coopcarry.human import motor_noise_sd

    assert motor_noise_sd(0.15, 0.02, 0.0) == 0.15
    assert motor_noise_sd(0.0, 0.02, -50.0) == pytest.approx(1.0)
    assert motor_noise_sd(0.3, 0.04, 10.0) == pytest.approx(0.5)
    s = BUNDLED["s2"].with_overrides({"max_force_n": 1e4, "motor_noise_n": 0.2,
                                      "motor_noise_cv": 0.03})  # fmt: skip
    n = 4000
    xi = np.random.default_rng(3).standard_normal(n)
    for x_eq in (0.0, 0.2):  # held hand: force about 0 N, then about k * 0.2 = 90 N
        arm = LeaderArm(subject=s, x_eq_m=np.full(n, x_eq), v_eq_mps=np.zeros(n),
                        f_ff_n=np.zeros(n), noise_n=xi, dt_s=DT, start_m=x_eq)  # fmt: skip
        prev, dev = [], []
        for i in range(n):
            f_before = arm.force_n
            arm.step(i, i * DT, 0.0, 0.0, 0.0, 0.0, 0.0)
            prev.append(f_before)
            dev.append(arm.command_n - arm.planned_n)
        expected = xi * np.sqrt(0.2**2 + (0.03 * np.array(prev)) ** 2)
        np.testing.assert_allclose(dev, expected, rtol=1e-9, atol=1e-12)  # u + noise - u rounds
        f = s.stiffness_npm * x_eq
        assert np.std(dev) == pytest.approx(np.hypot(0.2, 0.03 * f), rel=0.05)


def test_follower_noise_is_signal_dependent():
    from coopcarry.human import motor_noise_sd

    s = BUNDLED["s1"].with_overrides({"motor_noise_n": 0.1, "motor_noise_cv": 0.05})
    xi = np.random.default_rng(5).standard_normal(50)
    arm = FollowerArm(subject=s, noise_n=xi, dt_s=DT, onset_velocity_mps=0.005, end_hold_s=0.2,
                      rest_origin_tau_s=0.0, start_m=0.0)  # fmt: skip
    f_prev = 0.0
    for i in range(50):
        x = 0.01  # held 1 cm from where the arm rests: -k_inf x plus the noise
        f = arm.step(i, i * DT, x, 0.0)
        expected = -s.follower_k_inf_npm * (x - arm.x_start_m) + xi[i] * motor_noise_sd(
            0.1, 0.05, f_prev
        )
        assert f == pytest.approx(expected, rel=1e-12, abs=1e-15)
        f_prev = f


def _partner_arm(clock: str, law, *, n: int = 1000):
    from coopcarry.human import PartnerModel

    s = BUNDLED["s2"].with_overrides({"max_force_n": 1e4})
    pm = PartnerModel(law=law, movements=((0.2, 0.8, 0.05),), clock=clock,
                      force_threshold_n=1.0, velocity_threshold_mps=0.01)  # fmt: skip
    x_eq = np.full(n, 0.1)
    v_eq = np.full(n, 0.2)
    return LeaderArm(subject=s, x_eq_m=x_eq, v_eq_mps=v_eq, f_ff_n=np.zeros(n),
                     noise_n=np.zeros(n), dt_s=DT, partner=pm), s  # fmt: skip


def test_internal_model_clock_starts_when_the_partner_is_felt_to_respond():
    """The model of the partner's law adds c(t') v_eq + k(t') (x_eq - x_start) from the first
    tick after the planned start at which the felt force (or the object's speed) crosses the
    partner's threshold; a felt force before the planned start does not start it; the term ends
    at the planned end.  With clock = planned_start it starts at the planned start."""
    from coopcarry.impedance import ScheduleLaw

    law = ScheduleLaw(shape="exponential", c0_nspm=100.0, c_inf_nspm=16.0, k0_npm=50.0,
                      k_inf_npm=0.0, tau_s=0.09)  # fmt: skip
    for clock, t_start in (("felt_response", 0.337), ("planned_start", 0.2)):
        arm, s = _partner_arm(clock, law)
        extra = []
        for i in range(1000):
            t = i * DT
            f_hand = 2.0 if (0.05 <= t < 0.1 or t >= 0.337 - 1e-9) else 0.3  # felt at 0.337 s
            arm.step(i, t, 0.0, 0.0, f_hand, 0.0, 0.0)
            extra.append(arm.planned_n - (s.stiffness_npm * 0.1 + s.damping_nspm * 0.2))
        extra = np.array(extra)
        t = np.arange(1000) * DT
        started = round(t_start / DT)
        assert np.all(extra[:started] == 0.0)
        c, k = law.damping_stiffness(t[started:800] - t[started], 0.0, 0.0, 0.0)
        np.testing.assert_allclose(extra[started:800], c * 0.2 + k * (0.1 - 0.05), rtol=1e-12)
        assert np.all(extra[800:] == 0.0)
        assert [round(e[0], 6) for e in arm.events] == [round(t[started], 6)]


def test_internal_model_clock_on_the_object_speed():
    """The partner's velocity threshold is judged on the object's speed the human senses."""
    from coopcarry.impedance import ScheduleLaw

    law = ScheduleLaw(shape="exponential", c0_nspm=100.0, c_inf_nspm=16.0, k0_npm=0.0,
                      k_inf_npm=0.0, tau_s=0.09)  # fmt: skip
    arm, _ = _partner_arm("felt_response", law)
    for i in range(600):
        t = i * DT
        v_obj = 0.02 if t >= 0.45 - 1e-9 else 0.005
        arm.step(i, t, 0.0, 0.5, 0.0, 0.0, v_obj)  # the hand itself moving fast changes nothing
    assert [round(e[0], 6) for e in arm.events] == [0.45]


def test_active_follower_tracks_the_felt_hand_after_its_reaction_delay():
    """f = -(c (v - v_eq) + k (x - x_eq)) with x_eq, v_eq the hand's state low-passed (two
    first-order stages, computed here with scipy) and delayed by the reaction delay, to the
    tick; constant impedance = the subject's intrinsic c and k."""
    from scipy.signal import lfilter

    from coopcarry.filters import lowpass_alpha
    from coopcarry.human import ActiveFollowerArm

    s = BUNDLED["s2"].with_overrides({"max_force_n": 1e4})
    n = 1500
    t = np.arange(n) * DT
    x = 0.1 * np.sin(2 * np.pi * 0.8 * t) + 0.002 * np.sin(2 * np.pi * 9.0 * t)
    v = np.gradient(x, DT)
    arm = ActiveFollowerArm(subject=s, dt_s=DT, constant_impedance=True, tracking_lowpass_hz=2.0,
                            onset_velocity_mps=0.005, end_hold_s=0.2, rest_origin_tau_s=0.2,
                            start_m=0.0, noise_n=np.zeros(n))  # fmt: skip
    f = np.array([arm.step(i, t[i], x[i], v[i]) for i in range(n)])
    a = lowpass_alpha(cutoff_hz=2.0, dt_s=DT)

    def lp2(u):
        once = lfilter([a], [1.0, a - 1.0], u)
        return lfilter([a], [1.0, a - 1.0], once)

    d = round(s.reaction_delay_s / DT)
    x_eq = np.concatenate([np.zeros(d), lp2(x)[:-d]])
    v_eq = np.concatenate([np.zeros(d), lp2(v)[:-d]])
    expected = -(s.damping_nspm * (v - v_eq) + s.stiffness_npm * (x - x_eq))
    np.testing.assert_allclose(f, expected, rtol=1e-9, atol=1e-9)
    for wrong in (d - 1, d + 1):  # the arm's force is not that of one tick more or less delay
        x_w = np.concatenate([np.zeros(wrong), lp2(x)[:-wrong]])
        v_w = np.concatenate([np.zeros(wrong), lp2(v)[:-wrong]])
        f_w = -(s.damping_nspm * (v - v_w) + s.stiffness_npm * (x - x_w))
        assert np.abs(f - f_w).max() > 1e-3
    assert arm.x_start_m == pytest.approx(x_eq[-1])  # the logged origin is the equilibrium


def test_active_follower_with_the_schedule_takes_the_passive_schedule():
    from coopcarry.human import ActiveFollowerArm

    s = BUNDLED["s1"]
    n = 2000
    kw = dict(dt_s=DT, onset_velocity_mps=0.005, end_hold_s=0.2, rest_origin_tau_s=0.2,
              start_m=0.0, noise_n=np.zeros(n))  # fmt: skip
    active = ActiveFollowerArm(subject=s, constant_impedance=False, tracking_lowpass_hz=2.0, **kw)
    passive = FollowerArm(subject=s, **kw)
    x = 0.0
    for i in range(n):
        t = i * DT
        v = 0.1 if 0.3 <= t < 1.0 else 0.0
        active.step(i, t, x, v)
        passive.step(i, t, x, v)
        assert (active.damping_nspm, active.stiffness_npm) == (
            passive.damping_nspm,
            passive.stiffness_npm,
        )
        x += v * DT
    assert active.events == passive.events and len(active.events) == 3


def test_feedback_error_learner_projects_the_feedback_on_its_load_model():
    """A feedback force that is exactly m a + c v of known m, c is learned as rate * (m, c) in
    one trial (the least-squares projection), forgotten by ``retention`` without feedback, and
    used from the first tick of the next trial on, not a tick earlier or later."""
    from coopcarry.human import FeedbackErrorLearner

    t = np.arange(0, 3.0, 1e-3)
    _, v, a = MovementPlan.from_segments(
        start_s=0.5, start_m=0.0, targets_m=[0.15], durations_s=[1.0], holds_s=[1.5]
    ).evaluate(t)
    m_true, c_true = 3.7, 11.0
    fb = m_true * a + c_true * v
    lr = FeedbackErrorLearner(basis=np.column_stack([a, v]), rate=0.5, retention=0.9)
    out = [lr.step(f) for f in fb]  # trial 0: nothing learned yet
    assert out == [0.0] * t.size
    assert lr.trial == 0
    first = lr.step(0.0)  # first tick of trial 1: the update happened just before it
    assert lr.trial == 1
    np.testing.assert_allclose(lr.theta, [0.5 * m_true, 0.5 * c_true], rtol=1e-9)
    assert first == pytest.approx(0.5 * (m_true * a[0] + c_true * v[0]), abs=1e-12)
    second = [lr.step(0.0) for _ in range(t.size - 1)]
    np.testing.assert_allclose(second, (0.5 * (m_true * a + c_true * v))[1:], atol=1e-9)
    lr.step(0.0)  # trial 2 after a trial with no feedback: only forgetting
    np.testing.assert_allclose(lr.theta, [0.45 * m_true, 0.45 * c_true], rtol=1e-9)
    assert len(lr.history) == 3


def test_learning_leader_adds_its_model_and_learns_from_its_feedback_force():
    """The arm adds the learner's feedforward to its command and teaches it the intrinsic
    feedback force k (x_eq - x) + c (v_eq - v) of each tick (a sign error fails here)."""
    from coopcarry.human import FeedbackErrorLearner

    s = BUNDLED["s2"]
    n = 4
    basis = np.array([[1.0, 0.0]] * n)  # constant "acceleration" 1: theta[0] is the force
    lr = FeedbackErrorLearner(basis=basis, rate=1.0, retention=1.0)
    arm = LeaderArm(subject=s, dt_s=1e-3, learner=lr)
    x_eq = np.full(2 * n, 0.01)
    arm.set_inputs(x_eq, np.zeros(2 * n), np.zeros(2 * n), np.zeros(2 * n))
    for i in range(n):
        arm.step(i, i * 1e-3, 0.0, 0.0, 0.0, 0.0, 0.0)  # held at 0: feedback k * 0.01
    planned_before = arm.planned_n
    arm.step(n, n * 1e-3, 0.0, 0.0, 0.0, 0.0, 0.0)
    assert lr.theta[0] == pytest.approx(s.stiffness_npm * 0.01)
    assert arm.planned_n - planned_before == pytest.approx(s.stiffness_npm * 0.01)
    assert any("learned load model" in e[1] for e in arm.events)


def test_feedback_error_learner_checks_its_basis_and_keeps_each_trials_model():
    from coopcarry.human import FeedbackErrorLearner

    for bad in (np.zeros(3), np.zeros((4, 3)), np.zeros((0, 2))):
        with pytest.raises(ValueError, match=r"^basis must have shape \(period_ticks, 2\)$"):
            FeedbackErrorLearner(basis=bad, rate=1.0, retention=1.0)
    one = FeedbackErrorLearner(basis=np.array([[1.0, 0.0]]), rate=1.0, retention=0.5)
    assert one.period == 1 and one.step(2.0) == 0.0  # a one-tick trial is a trial
    assert one.step(4.0) == pytest.approx(2.0) and one.trial == 1
    assert one.step(0.0) == pytest.approx(0.5 * 2.0 + 4.0) and one.trial == 2
    assert [h.tolist() for h in one.history] == [[0.0, 0.0], [2.0, 0.0], [5.0, 0.0]]


def _active(subject, **kw):
    from coopcarry.human import ActiveFollowerArm

    base = dict(subject=subject, dt_s=1e-3, constant_impedance=True, tracking_lowpass_hz=2.0,
                onset_velocity_mps=0.05, end_hold_s=0.1, rest_origin_tau_s=1.0, start_m=0.0,
                noise_n=np.zeros(10))  # fmt: skip
    return ActiveFollowerArm(**{**base, **kw})


def test_active_follower_force_is_its_impedance_about_the_tracked_hand_clipped_at_its_max():
    """No delay, no noise: after one tick the equilibrium is the hand state through two stages
    of the tracking low-pass (alpha^2 of it from rest), the force the intrinsic impedance
    about it, and a force beyond the subject's maximum is clipped to it, in either direction."""
    import dataclasses

    from coopcarry.filters import lowpass_alpha

    s = dataclasses.replace(BUNDLED["s2"], reaction_delay_s=0.0)
    a = lowpass_alpha(cutoff_hz=2.0, dt_s=1e-3)
    arm = _active(s)
    assert (arm.force_n, arm.clock_s, arm.v_eq_mps, arm.x_start_m) == (0.0, 0.0, 0.0, 0.0)
    assert (arm.damping_nspm, arm.stiffness_npm) == (s.damping_nspm, s.stiffness_npm)
    x, v = 0.01, 0.02
    f = arm.step(0, 0.0, x, v)
    x_eq, v_eq = a * a * x, a * a * v
    assert (arm.x_start_m, arm.v_eq_mps) == pytest.approx((x_eq, v_eq), rel=1e-12)
    assert f == pytest.approx(-(s.damping_nspm * (v - v_eq) + s.stiffness_npm * (x - x_eq)),
                              rel=1e-12)  # fmt: skip
    assert abs(f) < s.max_force_n
    assert _active(s).step(0, 0.0, 10.0, 10.0) == -s.max_force_n
    assert _active(s).step(0, 0.0, -10.0, -10.0) == s.max_force_n
    # With the reaction delay the equilibrium is the tracked state d / dt ticks earlier: at rest
    # at the start until then.
    late = _active(dataclasses.replace(s, reaction_delay_s=0.003))
    for i in range(3):
        late.step(i, i * 1e-3, x, v)
        assert (late.x_start_m, late.v_eq_mps) == (0.0, 0.0)
    late.step(3, 3e-3, x, v)
    assert late.x_start_m == pytest.approx(x_eq, rel=1e-12)


# --- the passive follower's states, tick by tick ---------------------------------------------


def _follower(**kw):  # type: ignore[no-untyped-def]
    s = kw.pop("subject", BUNDLED["s1"])
    base = dict(subject=s, noise_n=np.zeros(3000), dt_s=DT, onset_velocity_mps=0.005,
                end_hold_s=0.2, rest_origin_tau_s=0.2, start_m=0.0)  # fmt: skip
    return FollowerArm(**{**base, **kw}), s


def test_a_new_follower_rests_at_the_schedule_s_final_values() -> None:
    arm, s = _follower(start_m=0.03)
    assert arm.state == FollowerArm.REST and arm.clock_s == 0.0 and arm.force_n == 0.0
    assert (arm.damping_nspm, arm.stiffness_npm) == (s.follower_c_inf_nspm, s.follower_k_inf_npm)
    assert arm.x_start_m == 0.03 and arm.mass_kg == s.hand_mass_kg and arm.dt_s == DT
    assert arm.end_ticks == 200 and arm.events == []


def test_the_follower_s_movement_ends_after_end_hold_below_half_the_onset_speed() -> None:
    """Felt at a speed above 5 mm/s (not at exactly 5), clock after the reaction delay, back at
    rest after 200 ticks below 2.5 mm/s (exactly 2.5 is not below); the clock restarts at 0."""
    arm, s = _follower()

    def speed(t: float) -> float:
        if t < 0.2:
            return 0.005  # exactly the onset speed: not felt
        if t < 0.3:
            return 0.0
        if t < 1.0:
            return 0.1
        if t < 1.2:
            return 0.0025  # exactly half: not quiet
        return 0.001

    x, states, clocks = 0.0, [], []
    for i in range(1800):
        t = i * DT
        v = speed(t)
        arm.step(i, t, x, v)
        states.append(arm.state)
        clocks.append(arm.clock_s)
        x += v * DT
    kinds = [(round(e[0], 6), e[1]) for e in arm.events]
    delay = round(0.3 + round(s.reaction_delay_s / DT) * DT, 6)
    assert kinds == [
        (0.3, "human felt onset"),
        (delay, "human schedule clock started"),
        (round(1.2 + 199 * DT, 6), "human back at rest"),  # the 200th quiet tick
    ]
    i_end = round((1.2 + 199 * DT) / DT)
    assert states[i_end - 1] == FollowerArm.MOVE and states[i_end] == FollowerArm.REST
    assert clocks[i_end - 1] == pytest.approx(1.2 + 198 * DT - delay) and clocks[i_end] == 0.0
    # Back at rest: the rest impedance again.
    assert (arm.damping_nspm, arm.stiffness_npm) == (s.follower_c_inf_nspm, s.follower_k_inf_npm)


def test_without_end_hold_the_first_quiet_tick_ends_the_movement() -> None:
    arm, _ = _follower(
        end_hold_s=0.0, subject=BUNDLED["s1"].with_overrides({"reaction_delay_s": 0.0})
    )
    assert arm.end_ticks == 1
    arm.step(0, 0.0, 0.0, 0.1)  # felt, clock started at once
    assert arm.state == FollowerArm.MOVE
    arm.step(1, DT, 0.0, 0.1)
    assert arm.state == FollowerArm.MOVE
    arm.step(2, 2 * DT, 0.0, 0.0)  # one quiet tick
    assert arm.state == FollowerArm.REST and arm.events[-1][1] == "human back at rest"


def test_the_follower_s_origin_relaxes_towards_the_hand_only_at_rest() -> None:
    arm, s = _follower()
    alpha = first_order_alpha(time_constant_s=0.2, dt_s=DT)
    for i in range(50):
        f = arm.step(i, i * DT, 0.01, 0.0)  # held 1 cm away, at rest
    expected = 0.01 * (1.0 - (1.0 - alpha) ** 50)
    assert arm.x_start_m == pytest.approx(expected, rel=1e-12)
    assert f == pytest.approx(-s.follower_k_inf_npm * (0.01 - expected), rel=1e-12)
    arm.step(50, 50 * DT, 0.01, 0.2)  # a movement is felt: the origin freezes
    frozen = arm.x_start_m
    for i in range(51, 80):
        arm.step(i, i * DT, 0.01 + 0.2 * (i - 50) * DT, 0.2)
    assert arm.x_start_m == frozen


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_the_follower_s_force_is_clipped_at_the_subject_s_maximum_both_ways(sign: float) -> None:
    arm, s = _follower()
    f = arm.step(0, 0.0, 0.0, -sign * 1e4)  # damping times a huge speed
    assert f == sign * s.max_force_n


def test_the_active_follower_s_noise_adds_to_its_force() -> None:
    from coopcarry.human import ActiveFollowerArm, motor_noise_sd

    s = BUNDLED["s1"].with_overrides({"motor_noise_n": 0.3, "motor_noise_cv": 0.0})
    xi = np.array([1.5, -2.0, 0.5])
    arm = ActiveFollowerArm(subject=s, dt_s=DT, constant_impedance=True, tracking_lowpass_hz=2.0,
                            onset_velocity_mps=0.005, end_hold_s=0.2, rest_origin_tau_s=0.2,
                            start_m=0.0, noise_n=xi)  # fmt: skip
    for i in range(3):
        assert arm.step(i, i * DT, 0.0, 0.0) == pytest.approx(xi[i] * motor_noise_sd(0.3, 0.0, 0.0))


def test_the_leader_s_planned_command_adds_the_feedforward() -> None:
    s = BUNDLED["s2"].with_overrides({"max_force_n": 1e4})
    n = 3
    arm = LeaderArm(subject=s, x_eq_m=np.full(n, 0.1), v_eq_mps=np.full(n, 0.2),
                    f_ff_n=np.array([5.0, -7.0, 0.0]), noise_n=np.zeros(n), dt_s=DT)  # fmt: skip
    for i, ff in enumerate((5.0, -7.0, 0.0)):
        arm.step(i, i * DT, 0.0, 0.0, 0.0, 0.0, 0.0)
        assert arm.planned_n == pytest.approx(s.stiffness_npm * 0.1 + s.damping_nspm * 0.2 + ff)
    # A new leader starts settled: force 0, its command holding start_m.
    fresh = LeaderArm(subject=s, dt_s=DT, start_m=0.05)
    assert fresh.force_n == 0.0
    assert fresh.command_n == fresh.activation_n == fresh.planned_n == s.stiffness_npm * 0.05


def test_the_felt_response_is_the_partner_s_onset_rule_on_the_human_s_senses() -> None:
    from coopcarry.human import PartnerModel, felt_response
    from coopcarry.impedance import ScheduleLaw

    kw = dict(force_threshold_n=2.0, velocity_threshold_mps=0.01)
    # Strictly above each threshold, either sign; exactly at it is not felt.
    for mode in ((True, False, False), (False, True, False)):
        use_f, use_v, both = mode
        rule = dict(kw, use_force=use_f, use_velocity=use_v, need_both=both)
        f, v = (3.0, 0.0) if use_f else (0.0, 0.02)
        assert felt_response(f, v, **rule) and felt_response(-f, -v, **rule)
        f, v = (2.0, 0.0) if use_f else (0.0, 0.01)
        assert not felt_response(f, v, **rule)
    both = dict(kw, use_force=True, use_velocity=True, need_both=True)
    assert felt_response(3.0, 0.02, **both)
    assert not felt_response(3.0, 0.0, **both) and not felt_response(0.0, 0.02, **both)
    either = dict(kw, use_force=True, use_velocity=True, need_both=False)
    assert felt_response(3.0, 0.0, **either) and felt_response(0.0, 0.02, **either)
    # The partner model passes its own mode on.
    law = ScheduleLaw(shape="exponential", c0_nspm=1.0, c_inf_nspm=1.0, k0_npm=0.0, k_inf_npm=0.0,
                      tau_s=1.0)  # fmt: skip
    pm = PartnerModel(law=law, movements=((0.0, 1.0, 0.0),), clock="felt_response",
                      force_threshold_n=2.0, velocity_threshold_mps=0.01, use_force=True,
                      use_velocity=True, need_both=True)  # fmt: skip
    assert not pm.felt_response(3.0, 0.0) and pm.felt_response(3.0, 0.02)


def test_the_leader_teaches_its_learner_the_intrinsic_feedback_force_and_adds_its_feedforward():
    """The learner is taught k (x_eq - x) + c (v_eq - v) of every tick, and its feedforward of
    the next trial is added to the planned command; the trial change is an event."""
    from coopcarry.human import FeedbackErrorLearner

    s = BUNDLED["s2"].with_overrides({"max_force_n": 1e4})
    n = 4
    basis = np.column_stack([np.array([1.0, 0.0, 2.0, 0.0]), np.array([0.0, 1.0, 0.0, 3.0])])
    lr = FeedbackErrorLearner(basis=basis, rate=1.0, retention=1.0)
    x_eq, v_eq = np.array([0.1, 0.2, 0.3, 0.4]), np.array([1.0, 0.5, 0.0, -0.5])
    arm = LeaderArm(subject=s, x_eq_m=np.tile(x_eq, 2), v_eq_mps=np.tile(v_eq, 2),
                    f_ff_n=np.zeros(2 * n), noise_n=np.zeros(2 * n), dt_s=DT,
                    learner=lr)  # fmt: skip
    x, v = np.array([0.05, 0.1, 0.35, 0.3]), np.array([0.5, 0.5, 0.5, 0.5])
    fb = s.stiffness_npm * (x_eq - x) + s.damping_nspm * (v_eq - v)
    for i in range(n):  # trial 0: no feedforward yet
        arm.step(i, i * DT, x[i], v[i], 0.0, 0.0, 0.0)
        assert arm.planned_n == pytest.approx(s.stiffness_npm * x_eq[i] + s.damping_nspm * v_eq[i])
    assert lr.trial == 0 and arm.events == []
    theta = np.linalg.lstsq(basis, fb, rcond=None)[0]
    for i in range(n):  # trial 1: the model of trial 0's feedback, added
        arm.step(n + i, (n + i) * DT, x[i], v[i], 0.0, 0.0, 0.0)
        expected = s.stiffness_npm * x_eq[i] + s.damping_nspm * v_eq[i] + basis[i] @ theta
        assert arm.planned_n == pytest.approx(expected, rel=1e-9)
    np.testing.assert_allclose(lr.theta, theta, rtol=1e-9)
    (event,) = arm.events
    assert event[0] == pytest.approx(n * DT)
    assert event[1] == (
        f"human learned load model mass {theta[0]:.3f} kg damping {theta[1]:.2f} N s/m"
    )


def test_the_internal_model_moves_on_to_each_planned_movement():
    """Two planned movements: the model's clock restarts for the second; after both, nothing."""
    from coopcarry.human import PartnerModel
    from coopcarry.impedance import ScheduleLaw

    s = BUNDLED["s2"].with_overrides({"max_force_n": 1e4})
    law = ScheduleLaw(shape="exponential", c0_nspm=10.0, c_inf_nspm=10.0, k0_npm=100.0,
                      k_inf_npm=100.0, tau_s=1.0)  # fmt: skip
    pm = PartnerModel(law=law, movements=((0.0, 0.01, 0.0), (0.02, 0.03, 0.1)),
                      clock="planned_start", force_threshold_n=1.0,
                      velocity_threshold_mps=0.01)  # fmt: skip
    n = 40
    arm = LeaderArm(subject=s, x_eq_m=np.full(n, 0.15), v_eq_mps=np.full(n, 0.2),
                    f_ff_n=np.zeros(n), noise_n=np.zeros(n), dt_s=1e-3, partner=pm)  # fmt: skip
    base = s.stiffness_npm * 0.15 + s.damping_nspm * 0.2
    extra = []
    for i in range(n):
        arm.step(i, i * 1e-3, 0.0, 0.0, 0.0, 0.0, 0.0)
        extra.append(arm.planned_n - base)
    extra = np.array(extra)
    # First movement (0-10 ms, from 0): 10 * 0.2 + 100 * 0.15; a pause; the second (20-30 ms,
    # from 0.1): 10 * 0.2 + 100 * 0.05; then nothing.
    np.testing.assert_allclose(extra[:10], 17.0)
    np.testing.assert_allclose(extra[10:20], 0.0, atol=1e-9)
    np.testing.assert_allclose(extra[20:30], 7.0)
    np.testing.assert_allclose(extra[30:], 0.0, atol=1e-9)
    assert [round(e[0], 6) for e in arm.events] == [0.0, 0.02]


def test_the_follower_s_second_movement_ends_like_its_first() -> None:
    """The quiet count restarts at 0 after each movement: both end 200 ticks after going quiet."""
    arm, _ = _follower(subject=BUNDLED["s1"].with_overrides({"reaction_delay_s": 0.0}))
    x = 0.0
    for i in range(3000):
        t = i * DT
        v = 0.1 if (0.1 <= t < 0.5 or 1.0 <= t < 1.4) else 0.0
        arm.step(i, t, x, v)
        x += v * DT
    ends = [round(e[0], 6) for e in arm.events if e[1] == "human back at rest"]
    assert ends == [round(0.5 + 199 * DT, 6), round(1.4 + 199 * DT, 6)]
