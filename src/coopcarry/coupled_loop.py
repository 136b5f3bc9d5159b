"""The coupled human-robot loop linearised at rest: one control period as a matrix (pure numpy).

A linear plant (the carry scene's ``mj_step`` linearised: :mod:`coopcarry.stability`) closed
by the follower controller's linear parts, in the order the 1 kHz loop runs them at tick ``j``:

1. the force reading the controller acts on, ``s_j``: the axial F/T reading of the previous
   tick's step, or ``delay`` ticks older (a shift register of the readings in between);
2. the optional first-order low-pass, ``l_j = l_{j-1} + alpha (s_j - l_{j-1})`` (``alpha = 1``:
   off), and the human-force estimate ``f_j = -l_j + m_comp a_{j-1}`` (``a``: the admittance's
   commanded acceleration of the previous tick);
3. the admittance ``M a + C v + K x = f`` advanced by one period with the classical fourth-order
   Runge-Kutta step at constant ``f`` (:class:`coopcarry.admittance.Admittance`; ``M = 0``: its
   first-order form ``C v + K x = f``), frozen at one ``(C, K)``: the set-points ``x, v`` and
   ``a = (f - C v - K x) / M``;
4. the leader arm's muscles about a fixed equilibrium, ``u_muscle = -k_arm x_hand - c_arm
   v_hand`` (its neural command is then constant);
5. the plant step ``z_{j+1} = A z_j + B u_j`` and the reading ``r_j = c z_j + d u_j`` it gives.

The loop is stable at ``(C, K)`` when the spectral radius of that matrix is below 1: every small
disturbance then decays.  Frozen-impedance analysis of a time-varying law is a guide, not a
proof: a law that switches or decays between stable impedances can still excite the loop.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

#: Spectral radius within this of 1: a mode that neither grows nor decays (marginal).
MARGINAL_TOLERANCE = 1e-7


@dataclass(frozen=True)
class LinearPlant:
    """One step of the scene about rest: ``z' = A z + B u``, axial reading ``r = c z + d u``.

    Attributes:
        A: State transition, ``(n, n)``; state ``z`` in MuJoCo's tangent space (positions,
            velocities, actuator states).
        B: Input matrix, ``(n, nu)``.
        reading_state: ``c``: the axial F/T reading's row over the state [N per unit], ``(n,)``.
        reading_input: ``d``: its row over the inputs, ``(nu,)``.
        motor_position_input / motor_velocity_input / muscle_input: Input indices of the motor's
            position and velocity set-points and of the muscle force.
        hand_position_state / hand_velocity_state: State indices of the hand's position and
            velocity.
        dt_s: Time of one step [s].
    """

    A: FloatArray
    B: FloatArray
    reading_state: FloatArray
    reading_input: FloatArray
    motor_position_input: int
    motor_velocity_input: int
    muscle_input: int
    hand_position_state: int
    hand_velocity_state: int
    dt_s: float


@dataclass(frozen=True)
class LoopGains:
    """The controller and arm around the plant, frozen at one impedance.

    Attributes:
        virtual_mass_kg: Admittance mass ``M`` [kg] (0: first-order admittance).
        damping_nspm: Admittance damping ``C`` [N s/m].
        stiffness_npm: Admittance stiffness ``K`` [N/m].
        lowpass_alpha: Smoothing factor of the force low-pass (1: off).
        handle_mass_compensation_kg: ``m_comp`` [kg].
        delay_ticks: Control periods each reading is held back beyond the loop's own one.
        arm_stiffness_npm: Leader arm's muscle stiffness about its equilibrium [N/m].
        arm_damping_nspm: Leader arm's muscle damping [N s/m].
    """

    virtual_mass_kg: float
    damping_nspm: float
    stiffness_npm: float
    lowpass_alpha: float
    handle_mass_compensation_kg: float
    delay_ticks: int
    arm_stiffness_npm: float
    arm_damping_nspm: float


def admittance_step(
    mass_kg: float, damping_nspm: float, stiffness_npm: float, dt_s: float
) -> tuple[FloatArray, FloatArray, FloatArray, float]:
    """One Runge-Kutta step of the admittance at constant force, as matrices.

    Returns:
        ``(Phi, gamma, a_row, a_force)``: the new ``(x, v) = Phi (x, v) + gamma f`` and the
        commanded acceleration ``a = a_row . (x, v)_new + a_force f`` [SI units]
        (:func:`_rk4_linear` on ``(x, v)``).  For ``M = 0`` the position follows ``x' = (f - K
        x) / C`` with the same step, and ``v`` and ``a`` are the new position's rate and the
        change of rate over the period.
    """
    m, c, k, h = float(mass_kg), float(damping_nspm), float(stiffness_npm), float(dt_s)
    if not m >= 0.0:
        raise ValueError(f"the virtual mass must be >= 0, got {m}")
    if m > 0.0:
        phi, gam = _rk4_linear(
            np.array([[0.0, 1.0], [-k / m, -c / m]]), np.array([0.0, 1.0 / m]), h
        )
        return phi, gam, np.array([-k / m, -c / m]), 1.0 / m
    if c <= 0.0:
        raise ValueError("a first-order admittance (virtual mass 0) needs damping > 0")
    # x' = (f - k x) / c, the same step on one state; then v_new = (f - k x_new) / c, and
    # a = (v_new - v) / h (the row of v enters through the state: closed_loop_matrix).
    phi1, gam1 = _rk4_linear(np.array([[-k / c]]), np.array([1.0 / c]), h)
    phi_x, gam_x = float(phi1[0, 0]), float(gam1[0])
    phi = np.array([[phi_x, 0.0], [-k / c * phi_x, 0.0]])
    gam = np.array([gam_x, (1.0 - k * gam_x) / c])
    return phi, gam, np.array([np.nan, np.nan]), math.nan


def _rk4_linear(a: FloatArray, b: FloatArray, h: float) -> tuple[FloatArray, FloatArray]:
    """One classical RK4 step of ``y' = a y + b f`` at constant ``f``: ``y_new = Phi y + gamma
    f`` with ``Phi = sum_k (ha)^k / k!`` (k <= 4) and ``gamma = h sum_k (ha)^k / (k+1)! b``
    (k <= 3), the fourth-order Taylor series the four stages reproduce for a linear system."""
    ha = h * a
    powers = [np.eye(a.shape[0])]
    for _ in range(4):
        powers.append(powers[-1] @ ha)
    phi: FloatArray = np.sum([p / math.factorial(i) for i, p in enumerate(powers)], axis=0)
    series = np.sum([p / math.factorial(i + 1) for i, p in enumerate(powers[:4])], axis=0)
    gam: FloatArray = h * series @ b
    return phi, gam


def closed_loop_matrix(plant: LinearPlant, gains: LoopGains) -> FloatArray:
    """The whole loop over one control period: ``X_{j+1} = L X_j``.

    ``X = (z, x_adm, v_adm, a_adm, low-pass output, reading acted on, delay line)``: the plant's
    state, the admittance's state and commanded acceleration, the filter's state, the reading
    the next tick acts on, and the ``delay_ticks`` readings waiting behind it (oldest first).
    """
    A, B = plant.A, plant.B
    n, nu = A.shape[0], B.shape[1]
    nd = int(gains.delay_ticks)
    if nd < 0:
        raise ValueError(f"delay_ticks must be >= 0, got {nd}")
    h = plant.dt_s
    m = gains.virtual_mass_kg
    phi, gam, a_row, a_force = admittance_step(m, gains.damping_nspm, gains.stiffness_npm, h)
    ix_x, ix_v, ix_a, ix_l, ix_s = n, n + 1, n + 2, n + 3, n + 4
    size = n + 5 + nd
    L = np.zeros((size, size))
    al = float(gains.lowpass_alpha)
    # Low-pass output this tick: l' = (1 - alpha) l + alpha s.
    low = np.zeros(size)
    low[ix_l], low[ix_s] = 1.0 - al, al
    # Force estimate f = -l' + m_comp a.
    force = -low
    force[ix_a] += gains.handle_mass_compensation_kg
    # Admittance: (x, v)' = Phi (x, v) + gamma f.
    xv = np.zeros((2, size))
    xv[:, ix_x], xv[:, ix_v] = phi[:, 0], phi[:, 1]
    xv += np.outer(gam, force)
    if m > 0.0:
        acc = a_row @ xv + a_force * force
    else:  # first order: a = (v' - v) / h
        acc = (xv[1] - np.eye(size)[ix_v]) / h
    # Inputs: the set-points and the muscle force.
    u = np.zeros((nu, size))
    u[plant.motor_position_input] = xv[0]
    u[plant.motor_velocity_input] = xv[1]
    u[plant.muscle_input, plant.hand_position_state] = -gains.arm_stiffness_npm
    u[plant.muscle_input, plant.hand_velocity_state] = -gains.arm_damping_nspm
    # Plant and reading.
    L[:n, :n] = A
    L[:n] += B @ u
    reading = plant.reading_input @ u
    reading[:n] += plant.reading_state
    L[ix_x], L[ix_v], L[ix_a], L[ix_l] = xv[0], xv[1], acc, low
    if nd == 0:
        L[ix_s] = reading
    else:  # the oldest waiting reading comes next; the new one joins the back of the line
        L[ix_s, n + 5] = 1.0
        for i in range(nd - 1):
            L[n + 5 + i, n + 6 + i] = 1.0
        L[n + 4 + nd] = reading
    return L


@dataclass(frozen=True)
class Stability:
    """The loop's slowest-decaying (or fastest-growing) mode.

    Attributes:
        spectral_radius: Largest eigenvalue magnitude of the loop matrix (< 1: stable).
        growth_per_s: Its rate ``ln(radius) / dt`` [1/s] (negative: decays).
        frequency_hz: Its oscillation frequency [Hz] (0 for a real eigenvalue).
    """

    spectral_radius: float
    growth_per_s: float
    frequency_hz: float

    @property
    def verdict(self) -> str:
        """``stable``, ``marginal`` (within :data:`MARGINAL_TOLERANCE` of 1) or ``unstable``."""
        if abs(self.spectral_radius - 1.0) <= MARGINAL_TOLERANCE:
            return "marginal"
        return "stable" if self.spectral_radius < 1.0 else "unstable"


def stability(loop: FloatArray, dt_s: float) -> Stability:
    """The dominant mode of a loop matrix over one period of ``dt_s`` [s]."""
    eig = np.linalg.eigvals(loop)
    i = int(np.argmax(np.abs(eig)))
    rad = float(abs(eig[i]))
    growth = math.log(rad) / dt_s if rad > 0.0 else -math.inf
    return Stability(rad, growth, abs(float(np.angle(eig[i]))) / (2.0 * math.pi * dt_s))
