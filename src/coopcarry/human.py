"""Simulated human arm: muscle-like force laws for the leader and follower roles (pure Python).

The MuJoCo shell applies the returned force to the ``hand`` body through the ``muscle`` actuator;
the hand's own mass supplies the inertial term.  Sign: forces along world +x (towards the human).

Leader (Experiment 2), an equilibrium-point arm (Flash 1987)::

    u      = k_h x_eq + c_h v_eq + f_ff             (the planned command: equilibrium shift
                                                     and feedforward)
    n      = A^-1(u) + sd(f) xi                     (the neural command: the plan sent through
                                                     the inverse of the known activation lag,
                                                     optional, plus motor noise)
    a      = activation(n)                          (tau_a a' = n - a)
    f      = clip(a - k_h x - c_h v, -f_max, f_max)  (intrinsic impedance, at once)

Motor noise is signal-dependent (Harris & Wolpert 1998): its standard deviation is
``sqrt(floor^2 + (cv f)^2)`` at the previous tick's muscle force ``f``
(:func:`motor_noise_sd`), for the leader and the follower alike.

Only the neural command goes through the activation dynamics; the spring-damper on the hand's
own position and velocity stands for intrinsic muscle impedance, which acts at once (no
activation lag and no reaction delay: filtering it through the 30-50 ms activation lag, as an
earlier version did, turned a stiff arm's spring into negative damping, and 18 of 20 random
subjects carrying the object alone did not come to rest; a 0.1-0.2 s delay inside this loop
would be a delayed reflex). At rest and settled, ``f = k_h (x_eq - x) + c_h (v_eq - v) + f_ff``.
The subject's ``reaction_delay_s`` is used by the follower, which has to feel a movement first.

with ``x_eq`` the human's planned minimum-jerk movement.  ``f_ff`` is an internal model of the
load the human expects to move: none, a constant mass + damping, or the robot's own law
(a perfectly adapted partner, :class:`PartnerModel`, clocked from when the human feels the
partner respond), so the paper's hypothesis can be tested rather than assumed.

Follower (Experiment 1), a passive arm with known, time-varying impedance::

    f = -(c(t) v + k(t) (x - x_start)) + noise

with ``x_start`` the position the arm rested at before the movement, the schedule clock started
``reaction_delay_s`` after the felt onset (hand speed above a threshold) and the schedule's
final (low) values at rest.  Together with the hand mass ``m``
the arm's force on the handle is
``-(m a + c(t) v + k(t)(x - x_start))``: eq. 9 with ``f`` the force acting on the arm.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from .filters import first_order_alpha, lowpass_alpha
from .impedance import ScheduleLaw, uses_rest_state
from .subjects import Subject


def motor_noise_sd(floor_n: float, cv: float, force_n: float) -> float:
    """Standard deviation of the motor noise [N] at muscle force ``force_n`` [N]: a constant floor
    and a part proportional to the force (signal-dependent noise, Harris & Wolpert 1998),
    ``sqrt(floor^2 + (cv |f|)^2)``.  The compiled loop repeats this expression exactly."""
    s = cv * force_n
    return math.sqrt(floor_n * floor_n + s * s)


def felt_response(
    f_hand_n: float,
    v_object_mps: float,
    *,
    force_threshold_n: float,
    velocity_threshold_mps: float,
    use_force: bool,
    use_velocity: bool,
    need_both: bool,
) -> bool:
    """Whether a human feels its partner respond: the partner's onset rule (thresholds and
    mode, as :class:`coopcarry.controller.OnsetRule`) on the force at the human's hand and the
    object's speed, as the human senses them."""
    f_hit = abs(f_hand_n) > force_threshold_n
    v_hit = abs(v_object_mps) > velocity_threshold_mps
    if need_both:
        return f_hit and v_hit
    return (use_force and f_hit) or (use_velocity and v_hit)


@dataclass(frozen=True)
class PartnerModel:
    """The leader's internal model of its partner's impedance law (``feedforward = robot_law``).

    Per planned movement, the modelled law adds ``c(t') v_eq + k(t') (x_eq - x_start)`` to the
    neural command, ``t'`` counted from when the leader *feels* the partner start to respond:
    the first tick after the movement's planned start at which the force at its own hand
    exceeds the partner's force threshold, or the object's speed (seen and felt through the
    handle) the partner's velocity threshold: the partner's onset rule, learned as a property of
    the partner, evaluated on the human's senses.  The human holds no reference to the robot
    controller's state or clock.
    With ``clock = "planned_start"`` the clock starts at the planned start instead (the old
    behaviour, kept to measure what the clock changes).  A law without a rest state (constant)
    responds at once: its clock is irrelevant and its window opens at the planned start.

    Attributes:
        law: The modelled law (the robot's own law: a perfectly adapted partner).
        movements: ``(start_s, end_s, start_m)`` of each planned movement.
        clock: ``felt_response`` or ``planned_start``.
        use_force / use_velocity / need_both: Which of the partner's thresholds count.
        force_threshold_n / velocity_threshold_mps: The partner's onset thresholds.
    """

    law: Any
    movements: tuple[tuple[float, float, float], ...]
    clock: str = "felt_response"
    use_force: bool = True
    use_velocity: bool = True
    need_both: bool = False
    force_threshold_n: float = 1.0
    velocity_threshold_mps: float = 0.01

    @property
    def responds_at_once(self) -> bool:
        """The modelled law has no rest state: the clock starts at each planned start."""
        return not uses_rest_state(self.law)

    def felt_response(self, f_hand_n: float, v_object_mps: float) -> bool:
        """Whether the human feels the partner respond (:func:`felt_response`)."""
        return felt_response(
            f_hand_n, v_object_mps, force_threshold_n=self.force_threshold_n,
            velocity_threshold_mps=self.velocity_threshold_mps, use_force=self.use_force,
            use_velocity=self.use_velocity, need_both=self.need_both,
        )  # fmt: skip


class FeedbackErrorLearner:
    """Feedback-error learning of an internal model of the load over repeated trials.

    The arm's intrinsic feedback force about its plan, ``f_fb = k_h (x_eq - x) + c_h (v_eq -
    v)``, is the teaching signal (Kawato, Furukawa & Suzuki 1987): what the spring-damper had to
    correct is what the internal model lacked.  The model is linear in its parameters, a mass
    and a damping on the plan, ``f_ff(t) = theta . phi(t)`` with ``phi = [a_plan, v_plan]``, so
    the human learns the dynamics of what it carries rather than a force-time profile (Conditt,
    Gandolfo & Mussa-Ivaldi 1997).  After each trial ``j``::

        theta_(j+1) = retention theta_j + rate argmin_theta sum_t (f_fb,j(t) - theta . phi(t))^2

    the least-squares projection of the trial's feedback force on the model, with a slow
    forgetting (``retention < 1``) as in Franklin et al.'s (2008) trial-by-trial model.  A
    force-time profile learned tick by tick is unstable here: above the resonance of the arm's
    stiffness with the load (about 1 Hz for a 300 N/m arm and 8 kg) the feedback force lags the
    command by more than 90 degrees, and such a profile grew an oscillation from trial to trial
    (measured: the object at rest oscillated at 75 mm/s after 8 trials with a 4 kg load added).
    Learning happens between trials: trial ``j`` uses ``theta_j`` throughout.

    Args:
        basis: ``phi`` over one trial, shape ``(period_ticks, 2)``: the plan's acceleration
            [m/s^2] and velocity [m/s] per tick (every trial repeats the same plan).
        rate: Part of the projected correction learned per trial (0, 1].
        retention: Part of the model kept from one trial to the next [0, 1].

    Attributes:
        trial: Index of the current trial (0-based).
        theta: The model of the current trial: ``[mass_kg, damping_nspm]``.
        history: ``theta`` of every trial so far, trial 0 first.
    """

    def __init__(self, *, basis: np.ndarray, rate: float, retention: float) -> None:
        phi = np.asarray(basis, dtype=float)
        if phi.ndim != 2 or phi.shape[1] != 2 or phi.shape[0] < 1:
            raise ValueError("basis must have shape (period_ticks, 2)")
        self.phi = phi
        self.period = phi.shape[0]
        self.rate, self.retention = float(rate), float(retention)
        self.theta = np.zeros(2)
        self.history: list[np.ndarray] = [self.theta.copy()]
        self._ff = (phi @ self.theta).tolist()
        self._fb = [0.0] * self.period
        self._tick = 0
        self.trial = 0

    def update(self, feedback_n: np.ndarray) -> None:
        """End a trial whose feedback force per tick was ``feedback_n`` [N]."""
        fb = np.asarray(feedback_n, dtype=float)
        step, *_ = np.linalg.lstsq(self.phi, fb, rcond=None)
        self.theta = self.retention * self.theta + self.rate * step
        self.history.append(self.theta.copy())
        self._ff = (self.phi @ self.theta).tolist()
        self.trial += 1

    def step(self, feedback_n: float) -> float:
        """The learned feedforward of this tick [N], recording this tick's feedback force."""
        p = self._tick
        if p == self.period:  # the previous tick ended a trial
            self.update(np.array(self._fb))
            p = 0
        self._fb[p] = feedback_n
        self._tick = p + 1
        return self._ff[p]


class LeaderArm:
    """Equilibrium-point arm following equilibrium samples given per block of ticks.

    Args:
        subject: Subject parameters.
        x_eq_m: Equilibrium position per control tick [m], shape ``(nstep,)``.
        v_eq_mps: Equilibrium velocity per tick [m/s], shape ``(nstep,)``.
        f_ff_n: Feedforward force per tick [N] (the plan-clocked part), shape ``(nstep,)``.
        noise_n: Unit-variance motor noise samples per tick, shape ``(nstep,)``: scaled by
            :func:`motor_noise_sd` at the previous tick's force.
        dt_s: Control period [s].
        start_m: Position the arm rests at when the run starts [m]: the activation starts
            settled on the command that holds it there.
        partner: The internal model of the partner's law (``None``: no such model).
        anticipate_activation: Send the planned command ``u`` through the inverse of the
            (known) activation filter, ``n_i = u_(i-1) + (u_i - u_(i-1)) / alpha``, so the
            activation follows the plan without the 30-50 ms lag; the noise is not inverted.
        learner: Feedback-error learning over repeated trials (``None``: no learning): its
            feedforward is added to ``u`` and it is taught the intrinsic feedback force
            ``k_h (x_eq - x) + c_h (v_eq - v)`` of every tick.

    The inputs may also be given block by block with :meth:`set_inputs` (tick indices of
    :meth:`step` then count from the block's first tick).

    Attributes:
        activation_n: The activation state ``a`` [N] (the filtered neural command).
        command_n: The neural command ``n`` of the last tick [N].
        planned_n: The planned command ``u`` of the last tick [N] (before the inverse and noise).
        force_n: The force on the hand of the last tick [N].
        events: ``(time_s, kind, position_m)``: the internal model's clock starts, and the load
            model learned after each trial.
    """

    def __init__(
        self,
        *,
        subject: Subject,
        dt_s: float,
        x_eq_m: np.ndarray | None = None,
        v_eq_mps: np.ndarray | None = None,
        f_ff_n: np.ndarray | None = None,
        noise_n: np.ndarray | None = None,
        start_m: float = 0.0,
        partner: PartnerModel | None = None,
        anticipate_activation: bool = False,
        learner: FeedbackErrorLearner | None = None,
    ) -> None:
        self.learner = learner
        self.k = subject.stiffness_npm
        self.c = subject.damping_nspm
        self.f_max = subject.max_force_n
        self.noise_floor_n = subject.motor_noise_n
        self.noise_cv = subject.motor_noise_cv
        self.alpha = first_order_alpha(time_constant_s=subject.activation_tau_s, dt_s=dt_s)
        self.anticipate = anticipate_activation
        self.partner = partner
        self.force_n = 0.0
        self.activation_n = self.k * start_m
        self.command_n = self.activation_n
        self.planned_n = self.activation_n
        #: Index of the planned movement the internal model is in, and its clock's start [s]
        #: (NaN: not started).
        self.movement = 0
        self.clock_start_s = math.nan
        self.events: list[tuple[float, str, float]] = []
        empty = np.zeros(0)
        self.set_inputs(
            empty if x_eq_m is None else x_eq_m,
            empty if v_eq_mps is None else v_eq_mps,
            empty if f_ff_n is None else f_ff_n,
            empty if noise_n is None else noise_n,
        )

    def set_inputs(
        self, x_eq_m: np.ndarray, v_eq_mps: np.ndarray, f_ff_n: np.ndarray, noise_n: np.ndarray
    ) -> None:
        """Equilibrium, feedforward and noise of the next block of ticks (equal shapes)."""
        self.x_eq = x_eq_m.tolist()  # lists: per-tick indexing of floats is faster than numpy
        self.v_eq = v_eq_mps.tolist()
        self.f_ff = f_ff_n.tolist()
        self.noise = noise_n.tolist()

    def _partner_force(
        self, t_s: float, x_m: float, v_obj: float, f_hand_n: float, x_eq: float, v_eq: float
    ) -> float:
        """The internal model's force of this tick [N] (0 outside a clocked movement)."""
        pm = self.partner
        assert pm is not None
        mv = pm.movements
        while self.movement < len(mv) and t_s >= mv[self.movement][1]:
            self.movement += 1
            self.clock_start_s = math.nan
        if self.movement >= len(mv):
            return 0.0
        start_s, _, start_m = mv[self.movement]
        if t_s < start_s:
            return 0.0
        if self.clock_start_s != self.clock_start_s:  # NaN: wait for the partner's response
            if pm.responds_at_once or pm.clock == "planned_start":
                self.clock_start_s = start_s
            elif pm.felt_response(f_hand_n, v_obj):
                self.clock_start_s = t_s
            else:
                return 0.0
            self.events.append((t_s, "human model clock started", x_m))
        dx = x_eq - start_m
        c, k = pm.law.damping_stiffness(t_s - self.clock_start_s, dx, v_eq, f_hand_n)
        return float(c * v_eq + k * dx)

    def step(
        self,
        i: int,
        t_s: float,
        x_m: float,
        v_mps: float,
        f_hand_n: float,
        x_object_m: float,
        v_object_mps: float,
    ) -> float:
        """Force on the hand [N] for tick ``i`` at time ``t_s`` [s], given the hand position [m]
        and velocity [m/s], the force the human feels at the hand ``f_hand_n`` [N] and the
        object's position [m] and velocity [m/s] (what the human senses; the object's speed is
        used by the internal model's clock only)."""
        k, c = self.k, self.c
        x_eq, v_eq = self.x_eq[i], self.v_eq[i]
        u = k * x_eq + c * v_eq + self.f_ff[i]
        if self.partner is not None:
            u += self._partner_force(t_s, x_m, v_object_mps, f_hand_n, x_eq, v_eq)
        lr = self.learner
        if lr is not None:
            trial = lr.trial
            u += lr.step(k * (x_eq - x_m) + c * (v_eq - v_mps))
            if lr.trial != trial:
                m_l, c_l = lr.theta
                self.events.append(
                    (t_s, f"human learned load model mass {m_l:.3f} kg damping {c_l:.2f} N s/m",
                     x_m)
                )  # fmt: skip
        n = self.planned_n + (u - self.planned_n) / self.alpha if self.anticipate else u
        self.planned_n = u
        n += self.noise[i] * motor_noise_sd(self.noise_floor_n, self.noise_cv, self.force_n)
        a = self.activation_n + self.alpha * (n - self.activation_n)
        self.command_n, self.activation_n = n, a
        f = a - k * x_m - c * v_mps
        f_max = self.f_max
        self.force_n = f_max if f > f_max else (-f_max if f < -f_max else f)
        return self.force_n


class FollowerArm:
    """Passive arm with a time-varying impedance restarted at each felt movement onset.

    States: ``REST`` (impedance at the schedule's final values, the stiffness origin relaxing
    towards the hand with time constant ``rest_origin_tau_s`` so a new movement starts without a
    force step), ``DELAY`` (movement felt: the origin freezes where the arm rested, i.e. at the
    movement's start position; impedance still at rest values for ``reaction_delay_s``),
    ``MOVE`` (schedule clock running from 0).  The
    movement ends when the hand speed stays below half the onset speed for ``end_hold_s``
    (hysteresis, so the end of one movement is not felt as the start of the next).

    Args:
        subject: Subject parameters (``follower_*``, ``reaction_delay_s``, ``hand_mass_kg``).
        noise_n: Unit-variance motor noise samples per tick, shape ``(nstep,)``, scaled by
            :func:`motor_noise_sd` at the previous tick's force.
        dt_s: Control period [s].
        onset_velocity_mps: Hand speed above which a movement is felt [m/s].
        end_hold_s: Time below half that speed after which the arm is back at rest [s].
        rest_origin_tau_s: Time constant of the stiffness origin following the hand at rest [s].
        start_m: Initial hand position [m].
        felt_lowpass_hz: Cut-off of the critically damped second-order low-pass through which the
            follower feels the hand speed (0 = off).  With a perturbation on the leader's
            trajectory this keeps small fast vibrations from being felt as movements.
    """

    REST, DELAY, MOVE = 0, 1, 2

    def __init__(
        self,
        *,
        subject: Subject,
        dt_s: float,
        onset_velocity_mps: float,
        end_hold_s: float,
        rest_origin_tau_s: float,
        start_m: float,
        felt_lowpass_hz: float = 0.0,
        noise_n: np.ndarray | None = None,
    ) -> None:
        self.schedule = ScheduleLaw(
            shape="exponential",
            c0_nspm=subject.follower_c0_nspm,
            c_inf_nspm=subject.follower_c_inf_nspm,
            k0_npm=subject.follower_k0_npm,
            k_inf_npm=subject.follower_k_inf_npm,
            tau_s=subject.follower_tau_s,
        )
        self.mass_kg = subject.hand_mass_kg
        self.noise: list[float] = [] if noise_n is None else noise_n.tolist()
        self.noise_floor_n = subject.motor_noise_n
        self.noise_cv = subject.motor_noise_cv
        self.dt_s = dt_s
        self.delay_s = subject.reaction_delay_s
        self.v_on = onset_velocity_mps
        self.end_ticks = max(1, round(end_hold_s / dt_s))
        self.origin_alpha = first_order_alpha(time_constant_s=rest_origin_tau_s, dt_s=dt_s)
        self.felt_alpha = lowpass_alpha(cutoff_hz=felt_lowpass_hz, dt_s=dt_s)
        self._v1 = self._v2 = 0.0
        self.f_max = subject.max_force_n
        self.rest_c = subject.follower_c_inf_nspm
        self.rest_k = subject.follower_k_inf_npm
        self.state = self.REST
        self.x_start_m = start_m
        self.t_mark_s = 0.0
        self._quiet = 0
        self.damping_nspm = self.rest_c
        self.stiffness_npm = self.rest_k
        self.clock_s = 0.0
        self.force_n = 0.0
        #: ``(time_s, kind, position_m)``: movement felt, schedule clock started, back at rest.
        self.events: list[tuple[float, str, float]] = []

    def set_inputs(self, noise_n: np.ndarray) -> None:
        """Unit-variance motor noise samples of the next block of ticks."""
        self.noise = noise_n.tolist()

    def step(self, i: int, t_s: float, x_m: float, v_mps: float) -> float:
        """Muscle force on the hand [N] at tick ``i``, time ``t_s`` and hand state (x, v)."""
        fa = self.felt_alpha  # two cascaded first-order stages = critically damped 2nd order
        self._v1 += fa * (v_mps - self._v1)
        self._v2 += fa * (self._v1 - self._v2)
        speed = abs(self._v2)
        state = self.state
        if state == self.REST:
            if speed > self.v_on:
                state = self.DELAY
                self.t_mark_s = t_s
                self.events.append((t_s, "human felt onset", x_m))
            else:
                self.x_start_m += self.origin_alpha * (x_m - self.x_start_m)
        if state == self.DELAY and t_s - self.t_mark_s >= self.delay_s - 1e-12:
            state = self.MOVE
            self.t_mark_s = t_s
            self.events.append((t_s, "human schedule clock started", x_m))
        if state == self.MOVE:
            self._quiet = self._quiet + 1 if speed < 0.5 * self.v_on else 0
            if self._quiet >= self.end_ticks:
                state = self.REST
                self._quiet = 0
                self.events.append((t_s, "human back at rest", x_m))
        self.state = state
        if state == self.MOVE:
            self.clock_s = t_s - self.t_mark_s
            c, k = self.schedule.damping_stiffness(self.clock_s, x_m, v_mps, 0.0)
        else:
            self.clock_s = 0.0
            c, k = self.rest_c, self.rest_k
        self.damping_nspm, self.stiffness_npm = c, k
        sd = motor_noise_sd(self.noise_floor_n, self.noise_cv, self.force_n)
        f = -(c * v_mps + k * (x_m - self.x_start_m)) + self.noise[i] * sd
        f_max = self.f_max
        self.force_n = f_max if f > f_max else (-f_max if f < -f_max else f)
        return self.force_n


class ActiveFollowerArm:
    """Experiment 1 follower whose equilibrium tracks the felt hand after a reaction delay.

    A voluntary tracker on top of intrinsic impedance (``human.follower.model = "active"``)::

        x_eq(t) = LP(x)(t - d),   v_eq(t) = LP(v)(t - d)
        f = -(c (v - v_eq) + k (x - x_eq)) + noise

    with ``d`` the subject's reaction delay and ``LP`` a critically damped second-order low-pass
    at ``tracking_lowpass_hz`` (voluntary tracking does not follow fast vibrations).  The
    impedance is constant (the subject's intrinsic ``damping_nspm``, ``stiffness_npm``) or the
    passive follower's time-varying schedule (restarted at each felt onset).  Identified with a
    fixed stiffness origin and without perturbation, such an arm shows an apparent impedance
    that changes after onset although its own does not: only perturbations faster than the
    tracking separate the two.

    The interface is :class:`FollowerArm`'s: ``x_start_m`` is the moving equilibrium (the
    logged origin), ``clock_s`` the schedule clock (0 with constant impedance).
    """

    def __init__(
        self,
        *,
        subject: Subject,
        dt_s: float,
        constant_impedance: bool,
        tracking_lowpass_hz: float,
        onset_velocity_mps: float,
        end_hold_s: float,
        rest_origin_tau_s: float,
        start_m: float,
        felt_lowpass_hz: float = 0.0,
        noise_n: np.ndarray | None = None,
    ) -> None:
        self.schedule_arm = FollowerArm(
            subject=subject,
            dt_s=dt_s,
            onset_velocity_mps=onset_velocity_mps,
            end_hold_s=end_hold_s,
            rest_origin_tau_s=rest_origin_tau_s,
            start_m=start_m,
            felt_lowpass_hz=felt_lowpass_hz,
            noise_n=noise_n,
        )
        self.constant = constant_impedance
        self.c_const, self.k_const = subject.damping_nspm, subject.stiffness_npm
        self.mass_kg = subject.hand_mass_kg
        self.f_max = subject.max_force_n
        self.noise_floor_n, self.noise_cv = subject.motor_noise_n, subject.motor_noise_cv
        self.track_alpha = lowpass_alpha(cutoff_hz=tracking_lowpass_hz, dt_s=dt_s)
        self.delay_ticks = max(0, round(subject.reaction_delay_s / dt_s))
        self._lp = [start_m, start_m, 0.0, 0.0]  # x stage 1, x stage 2, v stage 1, v stage 2
        self._line: list[tuple[float, float]] = [(start_m, 0.0)] * self.delay_ticks
        self._pos = 0
        self.x_start_m = start_m
        self.v_eq_mps = 0.0
        self.damping_nspm = self.c_const if constant_impedance else subject.follower_c_inf_nspm
        self.stiffness_npm = self.k_const if constant_impedance else subject.follower_k_inf_npm
        self.clock_s = 0.0
        self.force_n = 0.0
        self.noise: list[float] = [] if noise_n is None else noise_n.tolist()

    @property
    def events(self) -> list[tuple[float, str, float]]:
        """The felt onsets and schedule clock starts (of the schedule's state machine)."""
        return self.schedule_arm.events

    def set_inputs(self, noise_n: np.ndarray) -> None:
        """Unit-variance motor noise samples of the next block of ticks."""
        self.noise = noise_n.tolist()
        self.schedule_arm.set_inputs(noise_n)

    def step(self, i: int, t_s: float, x_m: float, v_mps: float) -> float:
        """Muscle force on the hand [N] at tick ``i``, time ``t_s`` and hand state (x, v)."""
        sa = self.schedule_arm
        sa.step(i, t_s, x_m, v_mps)  # its state machine and schedule (its force is unused)
        if self.constant:
            c, k = self.c_const, self.k_const
        else:
            c, k = sa.damping_nspm, sa.stiffness_npm
            self.clock_s = sa.clock_s
        lp, a = self._lp, self.track_alpha
        lp[0] += a * (x_m - lp[0])
        lp[1] += a * (lp[0] - lp[1])
        lp[2] += a * (v_mps - lp[2])
        lp[3] += a * (lp[2] - lp[3])
        if self.delay_ticks:
            (x_eq, v_eq), self._line[self._pos] = self._line[self._pos], (lp[1], lp[3])
            self._pos = self._pos + 1 if self._pos + 1 < self.delay_ticks else 0
        else:
            x_eq, v_eq = lp[1], lp[3]
        self.x_start_m, self.v_eq_mps = x_eq, v_eq
        self.damping_nspm, self.stiffness_npm = c, k
        sd = motor_noise_sd(self.noise_floor_n, self.noise_cv, self.force_n)
        f = -(c * (v_mps - v_eq) + k * (x_m - x_eq)) + self.noise[i] * sd
        f_max = self.f_max
        self.force_n = f_max if f > f_max else (-f_max if f < -f_max else f)
        return self.force_n
