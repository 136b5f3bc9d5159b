"""Optimal feedback control of a leader's arm in one dimension (pure numpy).

The structure of Todorov & Jordan (2002): a controller that minimises effort and the error at the
target, acting on a state *estimate* from delayed, noisy senses through a Kalman filter over a
delay-augmented state, with the arm's intrinsic impedance in parallel.

**The internal model** (the controller's belief: its hand, the compliant grip it knows, and the
load with the partner it expects; time ``t`` within the segment, the command ``n`` held over
each control step of ``dt``)::

    m_h x_h'' = a - k_h x_h - c_h x_h' + F_g        (the hand: muscle and intrinsic impedance)
    F_g       = k_g (x_o - x_h) + c_g (x_o' - x_h')  (the grip's force on the hand)
    M_o x_o'' = -F_g + f_p(t)                        (the load: object, handle, partner's mass)
    f_p(t)    = -c_p(t) x_o' - k_p(t) (x_o - x_start) (partner model: none, a schedule, the law)
    tau_a a'  = n - a                                (activation)
    n         = n_(k-1) + w_k over step k            (the control: the command's change, from
                                                      the start of the step: z' = A (z + e_n w))

as ``z = [x_h, v_h, x_o, v_o, a, n, 1]`` (the constant carries the affine terms) with exact
zero-order-hold discretisation.  ``k_h x_h`` with ``x_h`` absolute is the same intrinsic spring
as the equilibrium-point arm's (:class:`coopcarry.human.LeaderArm`): the arm's physics is one
law.  The grip is in the model because a rigid one makes the controller excite the hand-grip
resonance (measured: a subject with 100 N/m and 5 N s/m carrying the object alone oscillated
at 0.35 m/s at rest with a rigid-body model).

**The cost** of a segment (a movement of planned duration ``D`` to target ``x_T`` and the hold
after it) is the change of the net muscle force ``f = a - k_h x_h - c_h v_h`` (the minimum
torque-change criterion, Uno, Kawato & Suzuki 1989, which gives near-minimum-jerk hand paths),
a small cost on the control, and after ``D`` the error of the load at the target::

    J = sum_k  q_f (df/dt)_k^2 dt + r w_k^2
             + [k >= D/dt] (w_p (x_o - x_T)^2 + w_v (v_o^2 + v_h^2)) dt

solved backwards (finite-horizon LQR) for gains ``w_k = -L_k z_k``.  With a **cost of time**
(:class:`TimeCost`, Shadmehr et al. 2010) the duration ``D`` is not given: the controller picks
the one that minimises the optimal ``J`` plus the discounted reward, :func:`choose_duration`.

**The estimator** sees ``y_k = [x_h, v_h, f_hand, x_o, v_o]`` of ``d`` steps ago plus sensor
noise (proprioception, the force at the hand, vision of the object), and the efference copy of
its own command; the state ``[z_k, z_(k-1), ..., z_(k-d)]`` is estimated by a time-varying
Kalman filter (state augmentation, as Todorov & Jordan's delayed feedback).  The controller acts
on the current-state block of that estimate (certainty equivalence: the signal-dependent noise
acts in the simulation, not in the design, whose motor noise is additive).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy.linalg import expm

#: State layout of ``z``.
XH, VH, XO, VO, A, N, ONE = range(7)
NZ = 7
#: Observation layout: hand position, hand velocity, force at the hand, object position and
#: velocity.
NY = 5

#: ``(c [N s/m], k [N/m])`` of the partner the controller expects, at segment time ``t`` [s].
PartnerLaw = Callable[[float], tuple[float, float]]


def no_partner(t_s: float) -> tuple[float, float]:
    """The partner model ``none``: no impedance beyond the mass."""
    return 0.0, 0.0


@dataclass(frozen=True)
class ArmModel:
    """The controller's model of its arm, grip and load.

    Attributes:
        hand_mass_kg: The hand's mass ``m_h`` [kg].
        load_mass_kg: The mass it expects beyond the grip ``M_o`` [kg].
        stiffness_npm / damping_nspm: Intrinsic impedance ``k_h``, ``c_h``.
        grip_stiffness_npm / grip_damping_nspm: Its grip ``k_g``, ``c_g``.
        activation_tau_s: Activation time constant ``tau_a`` [s].
    """

    hand_mass_kg: float
    load_mass_kg: float
    stiffness_npm: float
    damping_nspm: float
    grip_stiffness_npm: float
    grip_damping_nspm: float
    activation_tau_s: float


@dataclass(frozen=True)
class Weights:
    """Cost weights (see the module docstring); [I] choices: with them a free hand's velocity
    profile matches minimum jerk (tested)."""

    force_rate: float = 1.0  # q_f [1/(N/s)^2]
    command: float = 1e-3  # r [1/N^2]
    position: float = 1e9  # w_p [1/m^2]
    velocity: float = 1e7  # w_v [1/(m/s)^2]


def continuous(model: ArmModel, c_p: float, k_p: float, x_start_m: float) -> np.ndarray:
    """The continuous-time matrix ``F`` of ``z' = F z`` (``n`` and ``1`` constant over a step)."""
    mh, mo = model.hand_mass_kg, model.load_mass_kg
    k, c, tau = model.stiffness_npm, model.damping_nspm, model.activation_tau_s
    kg, cg = model.grip_stiffness_npm, model.grip_damping_nspm
    f = np.zeros((NZ, NZ))
    f[XH, VH] = 1.0
    f[XO, VO] = 1.0
    # hand: (a - k x_h - c v_h + kg (x_o - x_h) + cg (v_o - v_h)) / m_h
    f[VH, A] = 1.0 / mh
    f[VH, XH] = -(k + kg) / mh
    f[VH, VH] = -(c + cg) / mh
    f[VH, XO] = kg / mh
    f[VH, VO] = cg / mh
    # load: (-kg (x_o - x_h) - cg (v_o - v_h) - c_p v_o - k_p (x_o - x_start)) / M_o
    f[VO, XO] = -(kg + k_p) / mo
    f[VO, VO] = -(cg + c_p) / mo
    f[VO, XH] = kg / mo
    f[VO, VH] = cg / mo
    f[VO, ONE] = k_p * x_start_m / mo
    f[A, A] = -1.0 / tau
    f[A, N] = 1.0 / tau
    return f


def discretize(f: np.ndarray, dt_s: float) -> np.ndarray:
    """Exact zero-order-hold transition over ``dt_s``."""
    return np.asarray(expm(f * dt_s))


def force_rate_row(model: ArmModel, f: np.ndarray) -> np.ndarray:
    """Row ``g`` with ``d/dt (a - k_h x_h - c_h v_h) = g z``."""
    e = np.eye(NZ)
    return f[A] - model.stiffness_npm * e[VH] - model.damping_nspm * f[VH]


def observation_rows(model: ArmModel) -> np.ndarray:
    """``(NY, NZ)``: what the human senses of ``z``; the force it applies to the handle is
    ``-F_g = -(k_g (x_o - x_h) + c_g (v_o - v_h))``."""
    e = np.eye(NZ)
    kg, cg = model.grip_stiffness_npm, model.grip_damping_nspm
    felt = -(kg * (e[XO] - e[XH]) + cg * (e[VO] - e[VH]))
    return np.stack([e[XH], e[VH], felt, e[XO], e[VO]])


@dataclass
class Segment:
    """The plan of one segment: transitions, gains and the rows the estimator observes.

    Attributes:
        a: ``(n, NZ, NZ)`` transitions per step.
        gains: ``(n, NZ)`` LQR gains ``L_k`` (``w_k = -L_k z_k``).
        cost: ``(NZ, NZ)`` cost-to-go at the first step: the segment's optimal cost from state
            ``z`` is ``z^T cost z`` (the constant in ``z`` carries the target).
    """

    a: np.ndarray
    gains: np.ndarray
    cost: np.ndarray


def plan_segment(
    model: ArmModel,
    *,
    dt_s: float,
    steps: int,
    move_steps: int,
    target_m: float,
    x_start_m: float,
    partner: PartnerLaw = no_partner,
    weights: Weights | None = None,
) -> Segment:
    """Finite-horizon LQR of one segment of ``steps`` control steps, the error at the target
    costed from step ``move_steps`` on (the planned duration)."""
    w = weights or Weights()
    a = np.empty((steps, NZ, NZ))
    g = np.empty((steps, NZ))
    last: tuple[float, float] | None = None
    for k in range(steps):
        c_p, k_p = partner(k * dt_s)
        if (c_p, k_p) != last:  # the same partner impedance: the same transition
            f = continuous(model, c_p, k_p, x_start_m)
            ak, gk = discretize(f, dt_s), force_rate_row(model, f)
            last = (c_p, k_p)
        a[k], g[k] = ak, gk
    e = np.eye(NZ)
    err = e[XO] - target_m * e[ONE]
    hold = w.position * np.outer(err, err) + w.velocity * (
        np.outer(e[VO], e[VO]) + np.outer(e[VH], e[VH])
    )
    p = 10.0 * hold  # terminal
    gains = np.empty((steps, NZ))
    for k in range(steps - 1, -1, -1):
        q = w.force_rate * np.outer(g[k], g[k]) * dt_s
        if k >= move_steps:
            q = q + hold * dt_s
        ak = a[k]
        bk = ak[:, N]  # the change w_k acts from the start of step k: z' = A (z + e_N w)
        pb = p @ bk
        lk = (pb @ ak) / (w.command + bk @ pb)
        gains[k] = lk
        p = q + ak.T @ p @ (ak - np.outer(bk, lk))
        p = 0.5 * (p + p.T)
    return Segment(a=a, gains=gains, cost=p)


@dataclass(frozen=True)
class TimeCost:
    """A cost of time, so that the controller chooses its movement's duration (Shadmehr, Orban
    de Xivry, Xu-Wilson & Shih 2010): the reward of reaching the target is discounted
    hyperbolically with the time it takes, ``J_T(D) = weight (1 - 1 / (1 + rate D))``, and the
    duration minimises ``J(D) + J_T(D)`` with ``J(D)`` the optimal cost of the movement
    (effort and accuracy) planned with duration ``D``.

    Attributes:
        weight: Value of the reward [cost units of :class:`Weights`].
        rate_per_s: Hyperbolic discount rate [1/s].
        shortest_s / longest_s: Durations considered [s] (the longest also leaves a tenth of
            the segment for the hold).
    """

    weight: float
    rate_per_s: float = 1.0
    shortest_s: float = 0.2
    longest_s: float = 4.0

    def __call__(self, duration_s: float) -> float:
        """``J_T`` of a movement of ``duration_s`` [s]."""
        return self.weight * (1.0 - 1.0 / (1.0 + self.rate_per_s * duration_s))


def choose_duration(
    model: ArmModel,
    z0: np.ndarray,
    *,
    dt_s: float,
    steps: int,
    target_m: float,
    x_start_m: float,
    time_cost: TimeCost,
    partner: Callable[[float], PartnerLaw] | None = None,
    weights: Weights | None = None,
) -> tuple[float, Segment]:
    """The duration [s] that minimises the movement's optimal cost plus the cost of time, from
    state ``z0``, and the segment planned with it: a golden-section search over whole control
    steps (the total is unimodal in ``D``: a falling optimal cost plus a rising, concave cost
    of time), ended by a scan of the neighbours of its best.

    Args:
        partner: ``duration -> PartnerLaw`` (the partner model's schedule depends on the
            movement's duration); ``None``: no partner.
    """
    lo = max(1, round(time_cost.shortest_s / dt_s))
    hi = max(lo, min(round(time_cost.longest_s / dt_s), int(0.9 * steps)))
    memo: dict[int, tuple[float, Segment]] = {}

    def total(n: int) -> float:
        if n not in memo:
            law = partner(n * dt_s) if partner is not None else no_partner
            seg = plan_segment(model, dt_s=dt_s, steps=steps, move_steps=n, target_m=target_m,
                               x_start_m=x_start_m, partner=law, weights=weights)  # fmt: skip
            memo[n] = (float(z0 @ seg.cost @ z0) + time_cost(n * dt_s), seg)
        return memo[n][0]

    inv_phi = (math.sqrt(5.0) - 1.0) / 2.0
    a, b = lo, hi
    while b - a > 3:
        c = round(b - inv_phi * (b - a))
        d = round(a + inv_phi * (b - a))
        if c == d:
            d = c + 1
        if total(c) <= total(d):
            b = d
        else:
            a = c
    best = min(range(max(lo, a - 1), min(hi, b + 1) + 1), key=total)
    return best * dt_s, memo[best][1]


@dataclass(frozen=True)
class Noise:
    """Noise the estimator assumes [I] (standard deviations per control step).

    Attributes:
        command_n: Motor noise on the activation [N].
        velocity_mps: Unmodelled dynamics on both velocities (the load is not exactly the
            model).
        position_m / sensed_velocity_mps / force_n: Proprioceptive and force sensor noise.
        object_position_m / object_velocity_mps: Visual noise on the object.
    """

    command_n: float = 0.5
    velocity_mps: float = 0.002
    position_m: float = 0.0005
    sensed_velocity_mps: float = 0.005
    force_n: float = 0.3
    object_position_m: float = 0.001
    object_velocity_mps: float = 0.01

    @property
    def sensor_sd(self) -> np.ndarray:
        """Standard deviations of the ``NY`` senses."""
        return np.array([self.position_m, self.sensed_velocity_mps, self.force_n,
                         self.object_position_m, self.object_velocity_mps])  # fmt: skip


class DelayedKalman:
    """Kalman filter over ``[z_k, ..., z_(k-d)]`` with observations ``y = H z_(k-d)``.

    Args:
        z0: The known initial state (the arm at rest, settled).
        h: ``(NY, NZ)`` observation rows.
        delay_steps: ``d`` (0: the current state is observed).
        noise: Process and sensor noise.
    """

    def __init__(self, z0: np.ndarray, h: np.ndarray, *, delay_steps: int, noise: Noise) -> None:
        self.d = d = delay_steps
        nz = NZ * (d + 1)
        self.x = np.tile(z0, d + 1)
        self.p = np.eye(nz) * 1e-12
        q = np.zeros(NZ)
        q[A] = noise.command_n**2
        q[VH] = q[VO] = noise.velocity_mps**2
        self.q = np.zeros((nz, nz))
        self.q[:NZ, :NZ] = np.diag(q)
        self.r = np.diag(noise.sensor_sd**2)
        self.h = np.zeros((h.shape[0], nz))
        self.h[:, d * NZ :] = h
        self._big = np.zeros((nz, nz))
        for i in range(d):
            self._big[(i + 1) * NZ : (i + 2) * NZ, i * NZ : (i + 1) * NZ] = np.eye(NZ)

    @property
    def current(self) -> np.ndarray:
        """Estimate of the current state ``z_k``."""
        return self.x[:NZ]

    def update(self, y: np.ndarray) -> None:
        """Correct with ``y``, the senses of the state ``d`` steps ago."""
        hh, p = self.h, self.p
        s = hh @ p @ hh.T + self.r
        k = np.linalg.solve(s, hh @ p).T
        self.x = self.x + k @ (y - hh @ self.x)
        ikh = np.eye(self.x.size) - k @ hh
        self.p = ikh @ p @ ikh.T + k @ self.r @ k.T

    def predict(self, a: np.ndarray, w: float) -> None:
        """Advance one step with transition ``a`` and the known control ``w``."""
        big = self._big
        big[:NZ, :NZ] = a
        x = big @ self.x
        x[:NZ] += a[:, N] * w  # the command changed at the start of the step: A (z + e_N w)
        self.x = x
        self.p = big @ self.p @ big.T + self.q


__all__ = [
    "ArmModel",
    "DelayedKalman",
    "Noise",
    "Segment",
    "TimeCost",
    "Weights",
    "choose_duration",
    "continuous",
    "discretize",
    "force_rate_row",
    "no_partner",
    "observation_rows",
    "plan_segment",
]
