"""Simulated human arm: muscle-like force laws for the leader and follower roles (pure Python).

The MuJoCo shell applies the returned force to the ``hand`` body through the ``muscle`` actuator;
the hand's own mass supplies the inertial term.  Sign: forces along world +x (towards the human).

Leader (Experiment 2), an equilibrium-point arm (Flash 1987)::

    n      = k_h x_eq + c_h v_eq + f_ff + noise     (the neural command: equilibrium shift,
                                                     feedforward and motor noise)
    a      = activation(n)                          (tau_a a' = n - a)
    f      = clip(a - k_h x - c_h v, -f_max, f_max)  (intrinsic impedance, at once)

Only the neural command goes through the activation dynamics; the spring-damper on the hand's
own position and velocity stands for intrinsic muscle impedance, which acts at once (no
activation lag and no reaction delay: filtering it through the 30-50 ms activation lag, as an
earlier version did, turned a stiff arm's spring into negative damping, and 18 of 20 random
subjects carrying the object alone did not come to rest; a 0.1-0.2 s delay inside this loop
would be a delayed reflex). At rest and settled, ``f = k_h (x_eq - x) + c_h (v_eq - v) + f_ff``.
The subject's ``reaction_delay_s`` is used by the follower, which has to feel a movement first.

with ``x_eq`` the human's planned minimum-jerk movement.  ``f_ff`` is an internal model of the
load the human expects to move: none, a constant mass + damping, or the robot's own law
(a perfectly adapted partner), so the paper's hypothesis can be tested rather than assumed.

Follower (Experiment 1), a passive arm with known, time-varying impedance::

    f = -(c(t) v + k(t) (x - x_start)) + noise

with ``x_start`` the position the arm rested at before the movement, the schedule clock started
``reaction_delay_s`` after the felt onset (hand speed above a threshold) and the schedule's
final (low) values at rest.  Together with the hand mass ``m``
the arm's force on the handle is
``-(m a + c(t) v + k(t)(x - x_start))``: eq. 9 with ``f`` the force acting on the arm.
"""

from __future__ import annotations

import numpy as np

from .filters import first_order_alpha, lowpass_alpha
from .impedance import ScheduleLaw
from .subjects import Subject


class LeaderArm:
    """Equilibrium-point arm following equilibrium samples given per block of ticks.

    Args:
        subject: Subject parameters.
        x_eq_m: Equilibrium position per control tick [m], shape ``(nstep,)``.
        v_eq_mps: Equilibrium velocity per tick [m/s], shape ``(nstep,)``.
        f_ff_n: Feedforward force per tick [N], shape ``(nstep,)``.
        noise_n: Motor noise per tick [N], shape ``(nstep,)`` (already scaled).
        dt_s: Control period [s].
        start_m: Position the arm rests at when the run starts [m]: the activation starts
            settled on the command that holds it there.

    The inputs may also be given block by block with :meth:`set_inputs` (tick indices of
    :meth:`step` then count from the block's first tick).

    Attributes:
        activation_n: The activation state ``a`` [N] (the filtered neural command).
        command_n: The neural command ``n`` of the last tick [N].
        force_n: The force on the hand of the last tick [N].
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
    ) -> None:
        self.k = subject.stiffness_npm
        self.c = subject.damping_nspm
        self.f_max = subject.max_force_n
        self.alpha = first_order_alpha(time_constant_s=subject.activation_tau_s, dt_s=dt_s)
        self.force_n = 0.0
        self.activation_n = self.k * start_m
        self.command_n = self.activation_n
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

    def step(self, i: int, x_m: float, v_mps: float) -> float:
        """Force on the hand [N] for tick ``i`` given hand position [m] and velocity [m/s]."""
        k, c = self.k, self.c
        n = k * self.x_eq[i] + c * self.v_eq[i] + self.f_ff[i] + self.noise[i]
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
        noise_n: Motor noise per tick [N], shape ``(nstep,)``.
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
        """Motor noise of the next block of ticks [N]."""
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
        f = -(c * v_mps + k * (x_m - self.x_start_m)) + self.noise[i]
        f_max = self.f_max
        self.force_n = f_max if f > f_max else (-f_max if f < -f_max else f)
        return self.force_n
