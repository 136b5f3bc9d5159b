"""The simulated humans in the loop: what they sense, and whom their internal model clocks."""

import gc

import numpy as np
import pytest

import coopcarry
from coopcarry.admittance import Admittance
from coopcarry.assembly import assemble
from coopcarry.controller import FollowerController
from coopcarry.simulation import Simulation


def _events(overrides: dict, seed: int) -> tuple[np.ndarray, np.ndarray]:
    loaded = coopcarry.load_scenario("exp2_proposed", overrides=overrides, seed=seed)
    parts = assemble(loaded)
    result = Simulation(parts).run()
    assert result.fault is None
    ev = parts.role.events()
    onsets = np.array([t for t, kind, _ in ev if kind == "onset"])
    clocks = np.array([t for t, kind, _ in ev if kind == "human model clock started"])
    return onsets, clocks


@pytest.mark.parametrize(
    ("law", "model"),
    [("proposed", "robot_law"), ("arbitrary", "robot_law"), ("intention_damping", "robot_law"),
     ("arbitrary", "human_like")],
)  # fmt: skip
def test_internal_model_clock_matches_the_partner_it_models(law, model):
    """The leader's model of the robot's law starts its clock when the human feels the robot
    respond, within 10 ms of the robot's own onset, for every movement and two random
    subjects; told the planned start instead, it is tens of milliseconds early (the defect)."""
    for seed in (1, 2):
        over = {"human.subject": "random", "human.feedforward.model": model,
                "robot.impedance.law": law}  # fmt: skip
        onsets, clocks = _events(over, seed)
        assert onsets.size == clocks.size == 4
        # The two sense different forces (the palm's on the hand; the F/T reading with its
        # noise and 1 ms delay): a few ticks apart, measured up to 6 ms.
        assert np.abs(clocks - onsets).max() <= 0.010, (seed, clocks - onsets)
        onsets_p, clocks_p = _events({**over, "human.feedforward.clock": "planned_start"}, seed)
        assert np.all(onsets_p - clocks_p >= 0.02), (seed, onsets_p - clocks_p)


def test_the_leader_holds_no_reference_to_the_robot_controller():
    """What a human can know: nothing reachable from the leader arm is the robot's controller,
    its admittance or the MuJoCo data; it gets its hand state, the force at the hand and the
    object's velocity per tick, nothing else."""
    loaded = coopcarry.load_scenario(
        "exp2_proposed", overrides={"human.feedforward.model": "robot_law"}
    )
    parts = assemble(loaded)
    arm = parts.role.arm
    import mujoco

    seen: set[int] = set()
    todo = [arm]
    forbidden = (FollowerController, Admittance, mujoco.MjData, mujoco.MjModel)
    while todo:
        obj = todo.pop()
        if id(obj) in seen or isinstance(obj, (type, int, float, str, bytes)):
            continue
        seen.add(id(obj))
        assert not isinstance(obj, forbidden), type(obj).__name__
        todo.extend(gc.get_referents(obj))
    assert len(seen) > 10  # the walk went through the arm's parts (its plan, its partner model)


def _active_follower(perturbed: bool):
    from coopcarry.api import resolve_scenario_path
    from coopcarry.scenario import load
    from coopcarry.simulation import simulate

    over = {} if perturbed else {"plan.perturbation.kind": "none"}
    res = simulate(load(resolve_scenario_path("exp1_active_follower"), overrides=over))
    assert res.fault is None
    return res


def test_an_active_follower_looks_time_varying_unless_perturbed():
    """The active follower's own impedance is constant (the subject's 28 N s/m, 450 N/m; the
    logged truth).  A fixed-origin regression of its force on the hand's motion in 60 ms
    windows after the felt onset (the lab's model, written out here with numpy) gives an
    apparent stiffness that falls by more than 40 % within 0.5 s although the arm's does not;
    with the robot's 3-12 Hz perturbation, the same regression in that band (faster than its
    voluntary tracking) recovers the true constants within 10 %."""
    from scipy.signal import butter, sosfiltfilt

    from coopcarry import channels as ch

    for perturbed in (False, True):
        res = _active_follower(perturbed)
        r = res.record
        t, x, v, f = r[:, ch.T], r[:, ch.HAND_X], r[:, ch.HAND_V], r[:, ch.MUSCLE_F]
        c_true, k_true = res.subject.damping_nspm, res.subject.stiffness_npm
        assert np.all(r[:, ch.TRUTH_C] == c_true) and np.all(r[:, ch.TRUTH_K] == k_true)
        t0 = next(e[0] for e in res.events if "felt onset" in e[2])
        x0 = x[np.searchsorted(t, t0)]

        def window(a, t0=t0, t=t, x=x, v=v, f=f, x0=x0):
            w = (t >= t0 + a) & (t < t0 + a + 0.06)
            a_mat = np.column_stack([-v[w], -(x[w] - x0)])
            return np.linalg.lstsq(a_mat, f[w], rcond=None)[0]

        sos = butter(4, [3.0, 12.0], btype="bandpass", fs=1.0 / (t[1] - t[0]), output="sos")
        w = (t >= t0) & (t < t0 + 1.0)
        xb, vb, fb = (sosfiltfilt(sos, s) for s in (x, v, f))
        c_b, k_b = np.linalg.lstsq(np.column_stack([-vb[w], -xb[w]]), fb[w], rcond=None)[0]
        if not perturbed:
            k_early, k_late = window(0.1)[1], window(0.5)[1]
            assert k_late < 0.6 * k_early, (k_early, k_late)
        else:
            assert c_b == pytest.approx(c_true, rel=0.10)
            assert k_b == pytest.approx(k_true, rel=0.10)


def test_two_humans_carry_the_object_and_the_motor_renders_the_partners_hand():
    """The human-human reference: the object and the partner's hand move as one body under the
    leader's force and the partner's muscle force (Newton, on the measured velocity: the
    servo really follows the rendering), the motor force is the partner hand's force on the
    object, and the partner feels each movement after the leader starts it."""
    from scipy.signal import butter, filtfilt

    from coopcarry import channels as ch
    from coopcarry.roles import HumanPair

    parts = assemble(coopcarry.load_scenario("exp2_human_pair"))
    role = parts.role
    assert isinstance(role, HumanPair) and parts.info.law == "none (human partner)"
    forces: list[float] = []
    tick = role.tick

    def logged(*args):
        out = tick(*args)
        forces.append(role.partner_force_n)
        return out

    role.tick = logged
    res = Simulation(parts).run(keep_record=True)
    assert res.fault is None
    rec = res.record
    f_p = np.array(forces)
    a = rec[:, ch.OBJ_A]  # the acceleration and the motor force the integrator applied
    f_motor = rec[:, ch.MOTOR_F]
    b, a_ = butter(2, 10.0 / 500.0)
    lp = lambda x: filtfilt(b, a_, x)  # noqa: E731
    rms = lambda x: float(np.sqrt(np.mean(lp(x) ** 2)))  # noqa: E731
    m_f = role.impedance_mass_kg
    mass = m_f + 2.0  # partner's hand + object
    assert rms(mass * a - rec[:, ch.F_HUMAN] - f_p) < 0.01 * rms(mass * a)
    # the motor's force on the object and handle: the partner hand's force, the handle's
    # inertia, and what the F/T estimate the rendering acted on missed of the true force at the
    # handle (noise, its 1 ms delay, the compensation's commanded acceleration)
    missed = rec[:, ch.F_HUMAN] - rec[:, ch.F_HUMAN_TRUE]
    m_handle = parts.scene.handle_mass_kg
    assert rms(f_motor - (f_p - m_f * a + m_handle * a + missed)) < 0.01 * rms(f_motor)
    felt = [t for t, kind, _ in role.events() if kind == "partner: human felt onset"]
    starts = [mv.start_time_s for mv in parts.plan.movements]
    assert len(felt) == 4
    assert all(0.0 < f - s < 0.3 for f, s in zip(felt, starts, strict=True)), (felt, starts)
    m = coopcarry.run("exp2_human_pair").metrics
    assert m["scenario"]["law"] == "none (human partner)"
    assert all(abs(mv["fit"]["amplitude_m"]) > 0.12 for mv in m["movements"])
