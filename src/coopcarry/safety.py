"""The safety envelope of the follower controller and its energy-tank passivity guard (pure Python).

The envelope sits between the impedance law and the motor set-point (``[safety]`` in a scenario):

* **soft rail limits**: the set-point stops at a virtual wall before the rail's hard stops.
  Approaching a wall its speed towards it is held to ``sqrt(2 a d)`` at distance ``d``, with
  ``a`` the deceleration the motor can still give while the human pushes at the handle's limit
  (``(F_motor - max_handle_force_n) / M``), so the carriage, not only the set-point, stops at
  the wall; at the wall the velocity into it is cancelled;
* **velocity limit**: the admittance's velocity is clipped to ``max_velocity_mps``;
* **handle force limit**: a human-force estimate beyond ``max_handle_force_n`` is a protective
  stop (the loop ends the run with a fault saying so, :mod:`coopcarry.simulation`);
* **impedance rate limit** (off by default): the damping and stiffness may change by at most
  their rate per second (the paper's laws switch in a moment, so a default would change them);
* **energy tank** (on by default): a passivity guard for time-varying stiffness.

The tank (Ferraguti et al. 2013, *A tank-based approach to impedance control with variable
stiffness*, ICRA; Kronander & Billard 2016, *Stability considerations for variable impedance
control*, IEEE T-RO) keeps account of the energy the varying stiffness injects.  The admittance
``m x'' + c(t) x' + k(t) x = f`` stores ``H = m v^2 / 2 + k(t) x^2 / 2``; its rate is
``dH/dt = f v - c v^2 + k'(t) x^2 / 2``: the port power, the damping's dissipation and the
injection by a changing stiffness.  Only rising stiffness (``k' > 0`` with ``x != 0``) injects
energy; moving the stiffness origin would too, but the controller moves it only at onsets and
rests, to the current position, where ``x = 0`` and the spring stores nothing.  The tank is
filled by what the damping dissipates and by what falling stiffness releases (up to its
capacity), and each period pays ``(k_end - k_before) x^2 / 2`` for a stiffness rise out of it;
when it cannot pay, the rise is capped at what it can.  The laws bundled with the project
never raise the stiffness during a movement, so the tank never binds on them (a test holds
this), while a law pumping the stiffness cannot make the admittance gain energy beyond the
tank's (a test shows the energy growing without the tank and bounded with it).

All values are SI: m, m/s, N, N s/m, N/m, J.
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class SafetyEnvelope:
    """The limits of the follower controller (``[safety]``, docs/safety in the README).

    Attributes:
        soft_limits_m: ``(low, high)`` absolute positions of the virtual walls [m].
        max_velocity_mps: Largest set-point speed [m/s].
        max_handle_force_n: Largest |human force| at the handle before a protective stop [N].
        max_damping_rate_nspmps: Largest change of damping per second [N s/m per s]; 0: off.
        max_stiffness_rate_npmps: Largest change of stiffness per second [N/m per s]; 0: off.
        tank: Whether the energy tank guards the stiffness.
        tank_initial_j: Energy in the tank at the start [J].
        tank_capacity_j: Most energy the tank holds [J].
        braking_mps2: Deceleration that shapes the approach to a wall [m/s^2] (``inf``: none,
            the set-point stops at the wall at once).
        damping_range_nspm: ``(low, high)`` every law's damping is clipped to [N s/m].
        stiffness_range_npm: ``(low, high)`` every law's stiffness is clipped to [N/m].
    """

    soft_limits_m: tuple[float, float] = (-0.37, 0.37)
    max_velocity_mps: float = 1.0
    max_handle_force_n: float = 140.0
    max_damping_rate_nspmps: float = 0.0
    max_stiffness_rate_npmps: float = 0.0
    tank: bool = True
    tank_initial_j: float = 0.5
    tank_capacity_j: float = 1.0
    braking_mps2: float = math.inf
    damping_range_nspm: tuple[float, float] = (0.0, math.inf)
    stiffness_range_npm: tuple[float, float] = (0.0, math.inf)

    def __post_init__(self) -> None:
        for name in ("damping_range_nspm", "stiffness_range_npm"):
            a, b = getattr(self, name)
            if not 0.0 <= a <= b:
                raise ValueError(f"{name} must be (low, high) with 0 <= low <= high")
        lo, hi = self.soft_limits_m
        if not lo < hi:
            raise ValueError(f"soft_limits_m must be (low, high) with low < high, got {lo}, {hi}")
        if not self.max_velocity_mps > 0 or not self.max_handle_force_n > 0:
            raise ValueError("max_velocity_mps and max_handle_force_n must be > 0")
        if self.max_damping_rate_nspmps < 0 or self.max_stiffness_rate_npmps < 0:
            raise ValueError("the impedance rate limits must be >= 0 (0: off)")
        if not self.braking_mps2 > 0:
            raise ValueError("braking_mps2 must be > 0")
        if not 0 <= self.tank_initial_j <= self.tank_capacity_j:
            raise ValueError("the tank needs 0 <= tank_initial_j <= tank_capacity_j")

    @property
    def rate_limited(self) -> bool:
        """Whether an impedance rate limit is on."""
        return self.max_damping_rate_nspmps > 0 or self.max_stiffness_rate_npmps > 0


#: No limits at all: the controller exactly as the paper's law and admittance alone.
UNLIMITED = SafetyEnvelope(
    soft_limits_m=(-math.inf, math.inf),
    max_velocity_mps=math.inf,
    max_handle_force_n=math.inf,
    tank=False,
)


def rate_limit(value: float, previous: float, max_step: float) -> float:
    """``value`` moved at most ``max_step`` from ``previous`` (``max_step <= 0``: unchanged)."""
    if max_step <= 0.0:
        return value
    lo, hi = previous - max_step, previous + max_step
    return lo if value < lo else (hi if value > hi else value)


class EnergyTank:
    """The energy tank of a time-varying stiffness (see the module docstring).

    Args:
        initial_j: Energy at the start [J].
        capacity_j: Most energy it holds [J].

    Attributes:
        energy_j: Energy in the tank [J].
        capped: Periods in which it capped a stiffness rise.
    """

    def __init__(self, *, initial_j: float, capacity_j: float) -> None:
        self.energy_j = float(initial_j)
        self.capacity_j = float(capacity_j)
        self.capped = 0

    def pay(
        self, k_before: float, k0: float, k1: float, k2: float, x_m: float, x_end_m: float
    ) -> tuple[float, float, float]:
        """The stage stiffnesses ``(k0, k1, k2)`` [N/m] of one period the tank allows.

        ``k_before`` is the stiffness at the end of the previous period, ``x_m`` the spring's
        extension at the period's start and ``x_end_m`` its first-order prediction at the end
        (``x + dt v``).  A rise to ``k2`` costs ``(k2 - k_before) x^2 / 2`` at the larger of the
        two extensions; a fall refunds as much at the smaller, so the account errs on the safe
        side.  When the tank cannot pay, every stage is capped at ``k_before + 2 E / x^2`` and
        the tank is emptied.
        """
        # Conservative over the period: a rise is paid at the larger extension, a fall refunds
        # at the smaller (the spring's extension moves between the two).
        big, small = (x_m, x_end_m) if abs(x_m) > abs(x_end_m) else (x_end_m, x_m)
        x = big if k2 > k_before else small
        half_x2 = 0.5 * x * x
        cost = (k2 - k_before) * half_x2
        if cost <= self.energy_j:
            e = self.energy_j - cost
            self.energy_j = e if e < self.capacity_j else self.capacity_j
            return k0, k1, k2
        cap = k_before + self.energy_j / half_x2  # cost > energy >= 0, so x != 0
        self.energy_j = 0.0
        self.capped += 1
        return min(k0, cap), min(k1, cap), min(k2, cap)

    def fill(self, damping_nspm: float, v_mps: float, dt_s: float) -> None:
        """Add what the damping dissipated over a period, ``c v^2 dt`` [J], up to capacity."""
        e = self.energy_j + damping_nspm * v_mps * v_mps * dt_s
        self.energy_j = e if e < self.capacity_j else self.capacity_j
