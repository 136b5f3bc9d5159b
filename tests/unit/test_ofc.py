"""The optimal-feedback-control core against independent truths: an ODE solver, a direct
quadratic programme, and the statistics of a simulated linear system."""

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from coopcarry.ofc import (
    NZ,
    ONE,
    VH,
    VO,
    XH,
    XO,
    A,
    ArmModel,
    DelayedKalman,
    N,
    Noise,
    continuous,
    discretize,
    observation_rows,
    plan_segment,
)

MODEL = ArmModel(
    hand_mass_kg=1.6,
    load_mass_kg=2.3,
    stiffness_npm=450.0,
    damping_nspm=28.0,
    grip_stiffness_npm=3000.0,
    grip_damping_nspm=30.0,
    activation_tau_s=0.04,
)


def test_the_transition_integrates_the_arm_grip_and_load():
    """The zero-order-hold transition equals an ODE solver's integration of the written-out
    equations (hand, grip, load with a partner, activation) over one control step."""
    c_p, k_p, x_s = 40.0, 30.0, 0.02
    mh, mo, k, c, kg, cg, tau = 1.6, 2.3, 450.0, 28.0, 3000.0, 30.0, 0.04

    def rhs(_t, y):
        xh, vh, xo, vo, a, n = y
        fg = kg * (xo - xh) + cg * (vo - vh)
        return [vh, (a - k * xh - c * vh + fg) / mh, vo,
                (-fg - c_p * vo - k_p * (xo - x_s)) / mo, (n - a) / tau, 0.0]  # fmt: skip

    z0 = np.array([0.01, 0.1, 0.012, 0.05, 3.0, 8.0, 1.0])
    sol = solve_ivp(rhs, (0.0, 0.01), z0[:6], rtol=1e-11, atol=1e-13)
    a = discretize(continuous(MODEL, c_p, k_p, x_s), 0.01)
    np.testing.assert_allclose((a @ z0)[:6], sol.y[:, -1], rtol=1e-7, atol=1e-10)
    assert (a @ z0)[ONE] == 1.0


def test_the_felt_force_is_the_grip_force_on_the_handle():
    h = observation_rows(MODEL)
    z = np.zeros(NZ)
    z[XH], z[XO], z[VH], z[VO], z[ONE] = 0.10, 0.099, 0.2, 0.1, 1.0
    # The hand is 1 mm ahead and faster: it pulls the handle with k_g dx + c_g dv.
    assert h[2] @ z == pytest.approx(3000.0 * 0.001 + 30.0 * 0.1)
    assert list(h[[0, 1, 3, 4]] @ z) == [0.10, 0.2, 0.099, 0.1]


def test_the_gains_minimise_the_cost_of_the_segment():
    """The Riccati recursion's closed loop gives the same controls as minimising the segment's
    quadratic cost directly over the whole control sequence (a linear least-squares problem)."""
    from coopcarry.ofc import Weights, force_rate_row

    steps, move, target, dt = 30, 20, 0.05, 0.01
    w = Weights()
    seg = plan_segment(MODEL, dt_s=dt, steps=steps, move_steps=move, target_m=target,
                       x_start_m=0.0, weights=w)  # fmt: skip
    z0 = np.zeros(NZ)
    z0[ONE] = 1.0
    # Closed loop.
    z, u_closed = z0.copy(), []
    for k in range(steps):
        u = -seg.gains[k] @ z
        u_closed.append(u)
        z[N] += u  # the command changes at the start of the step
        z = seg.a[k] @ z
    # Direct: z_k = Phi_k z0 + sum_(j<k) A^(k-j) e_n u_j; the cost as a sum of squares.
    f = continuous(MODEL, 0.0, 0.0, 0.0)
    ad = discretize(f, dt)
    g = force_rate_row(MODEL, f)
    b = np.zeros(NZ)
    b[N] = 1.0
    phi = [np.eye(NZ)]
    for _ in range(steps):
        phi.append(ad @ phi[-1])
    rows, rhs = [], []

    def add(weight, row_of_state, k, offset=0.0):
        coef = np.zeros(steps)
        for j in range(k):
            coef[j] = row_of_state @ np.linalg.matrix_power(ad, k - j) @ b
        rows.append(np.sqrt(weight) * coef)
        rhs.append(-np.sqrt(weight) * (row_of_state @ phi[k] @ z0 - offset))

    e = np.eye(NZ)
    for k in range(steps):
        add(w.force_rate * dt, g, k)
        if k >= move:
            add(w.position * dt, e[XO], k, target)
            add(w.velocity * dt, e[VO], k)
            add(w.velocity * dt, e[VH], k)
        r = np.zeros(steps)
        r[k] = np.sqrt(w.command)
        rows.append(r)
        rhs.append(0.0)
    for weight, row, off in ((10 * w.position, e[XO], target), (10 * w.velocity, e[VO], 0.0),
                             (10 * w.velocity, e[VH], 0.0)):  # fmt: skip
        add(weight, row, steps, off)
    u_direct = np.linalg.lstsq(np.array(rows), np.array(rhs), rcond=None)[0]
    np.testing.assert_allclose(u_closed, u_direct, rtol=1e-5, atol=1e-6 * np.abs(u_direct).max())
    # The cost-to-go the recursion reports is the minimum of that sum of squares.
    residual = np.array(rows) @ u_direct - np.array(rhs)
    assert z0 @ seg.cost @ z0 == pytest.approx(float(residual @ residual), rel=1e-6)


def test_a_free_movement_in_the_model_is_near_minimum_jerk():
    """In its own model the controller moves the load along a bell-shaped profile: RMS error to
    minimum jerk of the planned amplitude and duration under 10 % of the peak, peak speed
    within 10 % of 1.875 A / D of the minimum jerk fitted to it (onset, duration and amplitude
    free), and at the target at the end."""
    from coopcarry.minjerk_fit import fit_minimum_jerk

    dt, d_s, amp = 0.01, 1.0, 0.15
    seg = plan_segment(MODEL, dt_s=dt, steps=150, move_steps=100, target_m=amp, x_start_m=0.0)
    z = np.zeros(NZ)
    z[ONE] = 1.0
    x, v = [], []
    for k in range(150):
        z[N] -= seg.gains[k] @ z
        z = seg.a[k] @ z
        x.append(z[XO])
        v.append(z[VO])
    x, v = np.array(x), np.array(v)
    t = (np.arange(150) + 1) * dt
    s = np.clip(t / d_s, 0, 1)
    v_mj = amp / d_s * (30 * s**2 - 60 * s**3 + 30 * s**4)
    assert np.sqrt(np.mean((v - v_mj) ** 2)) < 0.10 * v_mj.max()
    fit = fit_minimum_jerk(t, x, onset_guess_s=0.0, duration_guess_s=d_s)
    assert v.max() == pytest.approx(1.875 * abs(fit.amplitude_m) / fit.duration_s, rel=0.10)
    assert z[XO] == pytest.approx(amp, abs=1e-4)


def test_the_delayed_kalman_filter_is_consistent():
    """On a simulated linear system with the filter's own noise model, the error of the
    current-state estimate has zero mean and the covariance the filter claims (Monte Carlo)."""
    rng = np.random.default_rng(0)
    noise = Noise()
    h = observation_rows(MODEL)
    a = discretize(continuous(MODEL, 0.0, 0.0, 0.0), 0.01)
    d, runs, steps = 3, 300, 40
    z0 = np.zeros(NZ)
    z0[ONE] = 1.0
    errs, claimed = [], None
    for _ in range(runs):
        kf = DelayedKalman(z0, h, delay_steps=d, noise=noise)
        z = z0.copy()
        past = [z.copy()]
        for k in range(steps):
            w = 0.5 * np.sin(0.3 * k)
            if len(past) > d:
                y = h @ past[-1 - d] + noise.sensor_sd * rng.standard_normal(h.shape[0])
                kf.update(y)
            z[N] += w
            z = a @ z
            z[A] += noise.command_n * rng.standard_normal()
            z[VH] += noise.velocity_mps * rng.standard_normal()
            z[VO] += noise.velocity_mps * rng.standard_normal()
            kf.predict(a, w)
            past.append(z.copy())
        errs.append(z - kf.current)
        claimed = kf.p[:NZ, :NZ]
    e = np.array(errs)
    for i in (XH, VH, XO, VO, A):
        sd = np.sqrt(claimed[i, i])
        assert abs(e[:, i].mean()) < 4 * sd / np.sqrt(runs), i
        assert e[:, i].std() == pytest.approx(sd, rel=0.2), i


def test_the_arm_applies_its_command_when_its_model_says():
    """What the controller believes about its own activation (the model's prediction from its
    commands alone) is what the arm's 1 kHz activation filter does, at every control step: a
    command applied one step early or late would put them apart by the step's change."""
    from coopcarry.ofc_leader import OFCLeaderArm, PartnerBelief, SegmentPlan
    from coopcarry.subjects import BUNDLED

    s = BUNDLED["s2"].with_overrides({"motor_noise_n": 0.0, "motor_noise_cv": 0.0})
    arm = OFCLeaderArm(
        subject=s, dt_s=0.001,
        segments=[SegmentPlan(0.0, 0.2, 0.0, 0.0, 0.0), SegmentPlan(0.2, 1.6, 1.0, 0.0, 0.15)],
        partner=PartnerBelief("none", 2.3), grip_stiffness_npm=3000.0, grip_damping_nspm=30.0,
        control_period_s=0.01, delay_s=0.0, estimator=False,
        rng=np.random.default_rng(0), start_m=0.0,
    )  # fmt: skip
    arm.set_inputs(np.zeros(1600), np.zeros(1600), np.zeros(1600), np.zeros(1600))
    gaps = []
    for i in range(1600):
        arm.step(i, i * 1e-3, 0.0, 0.0, 0.0, 0.0, 0.0)
        if (i + 1) % 10 == 0:  # the end of a control step
            gaps.append(arm.activation_n - arm.predicted_state[A])
    assert np.abs(arm.activation_n) > 1.0  # the commands did change
    np.testing.assert_allclose(gaps, 0.0, atol=1e-9)


def test_the_chosen_duration_minimises_cost_plus_time_and_grows_with_amplitude():
    """With a cost of time the duration is the minimiser of the movement's optimal cost plus
    the discounted reward (checked against every whole step), it grows with the amplitude
    (Fitts-like; Shadmehr et al. 2010) and falls when the reward is worth more."""
    from coopcarry.ofc import TimeCost, choose_duration

    z0 = np.zeros(NZ)
    z0[ONE] = 1.0
    dt, steps = 0.02, 80
    tc = TimeCost(5000.0)

    def total(n, amp, cost=tc):
        seg = plan_segment(MODEL, dt_s=dt, steps=steps, move_steps=n, target_m=amp,
                           x_start_m=0.0)  # fmt: skip
        return z0 @ seg.cost @ z0 + cost(n * dt)

    d, seg = choose_duration(MODEL, z0, dt_s=dt, steps=steps, target_m=0.15, x_start_m=0.0,
                             time_cost=tc)  # fmt: skip
    brute = min(range(10, 73), key=lambda n: total(n, 0.15))
    assert d == pytest.approx(brute * dt)
    assert z0 @ seg.cost @ z0 + tc(d) == pytest.approx(total(brute, 0.15))
    chosen = [
        choose_duration(MODEL, z0, dt_s=dt, steps=steps, target_m=amp, x_start_m=0.0,
                        time_cost=tc)[0]
        for amp in (0.05, 0.1, 0.2)
    ]  # fmt: skip
    assert chosen[0] < chosen[1] < chosen[2]
    assert 0.5 < chosen[1] < 1.2  # about 1 s for 0.1-0.15 m at this weight
    dearer = choose_duration(MODEL, z0, dt_s=dt, steps=steps, target_m=0.1, x_start_m=0.0,
                             time_cost=TimeCost(20000.0))[0]  # fmt: skip
    assert dearer < chosen[1]
    assert tc(0.0) == 0.0 and tc(1.0) == pytest.approx(2500.0)  # w (1 - 1/(1 + 1 s * 1/s))
