"""Robot follower controller: the rest -> move -> rest state machine of Fig. 15 around the law.

At rest the robot holds the rest impedance (paper: c = 100 N s/m, k = 0).  A movement onset is
detected from the human force and/or the admittance velocity (``mode``: ``force``, ``velocity``,
``either``, ``both``); it measures ``x`` from the current position and starts the law's clock.
The movement ends when speed and force both stay below their end thresholds for ``hold_s`` (and
at least ``min_duration_s`` after onset); the controller returns to rest.  Laws with
``uses_rest_state = False`` (``constant``) keep their own values in both states; the state machine
still runs so onsets are detected and logged.

Thresholds are documented defaults of ours [I]; the paper does not publish them.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

from .admittance import Admittance
from .impedance import ConstantLaw, ImpedanceLaw, uses_rest_state
from .safety import UNLIMITED, EnergyTank, SafetyEnvelope, rate_limit


class ControllerState(enum.IntEnum):
    """Values of ``signals/controller/state``."""

    REST = 0
    """Between movements: the rest impedance (Fig. 15's ``c(t) = 100 & k = 0``)."""
    MOVE = 1
    """A movement is on: the law, on its clock from the detected onset."""
    ROBOT_LEADS = 2
    """The robot leads (Experiment 1): its position servo, no admittance."""
    NO_ROBOT = 3
    """No robot: the human carries the object alone (the human-alone reference)."""
    HUMAN_PARTNER = 4
    """A second human holds the object in the robot's place (the motor renders its hand)."""
    HOLD = 5
    """A fault: the set-point frozen where it was, the force ignored (:mod:`coopcarry.faults`)."""


@dataclass(frozen=True)
class OnsetRule:
    """Movement onset and end detection.

    Attributes:
        mode: ``force``, ``velocity``, ``either`` or ``both``.
        force_threshold_n: |human force| above which a movement starts [N].
        velocity_threshold_mps: |admittance velocity| above which a movement starts [m/s].
        end_velocity_mps: |velocity| below which the movement may end [m/s].
        end_force_n: |force| below which the movement may end [N].
        end_hold_s: Time both must stay below their end thresholds [s].
        min_duration_s: Shortest movement [s].
    """

    mode: str = "either"
    force_threshold_n: float = 1.0
    velocity_threshold_mps: float = 0.01
    end_velocity_mps: float = 0.005
    end_force_n: float = 0.5
    end_hold_s: float = 0.1
    min_duration_s: float = 0.2

    def __post_init__(self) -> None:
        if self.mode not in ("force", "velocity", "either", "both"):
            raise ValueError(
                f"unknown onset mode {self.mode!r}; valid: force, velocity, either, both"
            )


_REST, _MOVE, _HOLD = (
    int(ControllerState.REST),
    int(ControllerState.MOVE),
    int(ControllerState.HOLD),
)


class FollowerController:
    """Variable-impedance follower: state machine + law + RK4 admittance.

    Args:
        law: Impedance law used during movements (:class:`~coopcarry.impedance.ImpedanceLaw`).
        rest: Rest impedance (Fig. 15's ``c(t) = 100 & k = 0``), a law as well.
        admittance: The admittance integrator (holds the virtual mass and period).
        rule: Onset and end detection.
        envelope: The safety envelope (:mod:`coopcarry.safety`); default: none.

    Attributes:
        state: :class:`ControllerState` value (``REST`` or ``MOVE``) as an int.
        onset_time_s: Time of the last detected onset [s].
        damping_nspm / stiffness_npm: The values in force at the start of the last step.
        events: ``(time_s, "onset" | "rest", position_m)`` of every transition.
        tank: The energy tank, or ``None`` when the envelope has none.
    """

    REST, MOVE = _REST, _MOVE

    def __init__(
        self,
        *,
        law: ImpedanceLaw,
        rest: ImpedanceLaw,
        admittance: Admittance,
        rule: OnsetRule,
        envelope: SafetyEnvelope = UNLIMITED,
    ) -> None:
        self.rest = rest
        self.adm = admittance
        self.rule = rule
        self.state = _REST
        self.onset_time_s = 0.0
        self._quiet_ticks = 0
        self._end_ticks = max(1, round(rule.end_hold_s / admittance.dt_s))
        r = rule
        self._need_both = r.mode == "both"  # then _onset asks for both, whatever these say
        self._use_f = r.mode in ("force", "either")
        self._use_v = r.mode in ("velocity", "either")
        self.use_law(law)
        c, k = self._rest_law(0.0, 0.0, 0.0, 0.0)
        self.damping_nspm, self.stiffness_npm = c, k
        self.events: list[tuple[float, str, float]] = []
        self.envelope = envelope
        self.tank = (
            EnergyTank(initial_j=envelope.tank_initial_j, capacity_j=envelope.tank_capacity_j)
            if envelope.tank
            else None
        )
        self._k_end = k  # the stiffness at the end of the last period (the tank's reference)
        self._soft_lo, self._soft_hi = envelope.soft_limits_m
        self._v_max = envelope.max_velocity_mps
        self._two_a = 2.0 * envelope.braking_mps2
        h = admittance.dt_s
        self._c_lo, self._c_hi = envelope.damping_range_nspm
        self._k_lo, self._k_hi = envelope.stiffness_range_npm
        self._dc_max = envelope.max_damping_rate_nspmps * h  # largest change per period
        self._dk_max = envelope.max_stiffness_rate_npmps * h

    def use_law(self, law: ImpedanceLaw) -> None:
        """Move with ``law`` from the next period on (and rest with it too when it opts out of
        the rest state); the state machine and the admittance carry on."""
        self.law = law
        self._move_law = law.damping_stiffness
        rest_law = self.rest if uses_rest_state(law) else law
        self._rest_law = rest_law.damping_stiffness
        # Constant impedances (the rest state; the constant law in every state) skip the law
        # calls of the RK4 stages: the same arithmetic with the same values, about 0.7 us less.
        # Exactly ConstantLaw: a subclass may make its values depend on the state.
        self._rest_const = (
            rest_law.damping_stiffness(0.0, 0.0, 0.0, 0.0) if type(rest_law) is ConstantLaw
            else None
        )  # fmt: skip
        self._move_const = (
            (law.damping_nspm, law.stiffness_npm) if type(law) is ConstantLaw else None
        )
        # A law that switches once per movement (latched_damping_nspm, e.g. the
        # velocity-switched law): once it gives that damping, it holds until the next onset.
        self._latch: float | None = getattr(law, "latched_damping_nspm", None)
        self._latched = False

    def _onset(self, force_n: float) -> bool:
        r = self.rule
        f_hit = abs(force_n) > r.force_threshold_n
        v_hit = abs(self.adm.v_mps) > r.velocity_threshold_mps
        if self._need_both:
            return f_hit and v_hit
        return (self._use_f and f_hit) or (self._use_v and v_hit)

    def step(self, t_s: float, force_n: float, hold: bool = False) -> tuple[float, float, float]:
        """One control period at time ``t_s`` [s] with the human force ``force_n`` [N].

        ``hold`` (a fault, :mod:`coopcarry.faults`): freeze the set-point where it is, with zero
        velocity, and ignore the force; the first period without it resumes at rest from there.

        Returns:
            The motor set-point: absolute position [m], velocity [m/s] and the admittance's
            acceleration [m/s^2] at the end of the period.
        """
        adm = self.adm
        if hold:
            if self.state != _HOLD:
                self.state = _HOLD
                self.events.append((t_s, "hold", adm.position_m))
            adm.v_mps, adm.a_mps2 = 0.0, 0.0
            return adm.origin_m + adm.x_m, 0.0, 0.0
        if self.state == _HOLD:
            self.state = _REST
            adm.rebase(adm.position_m)
            self.events.append((t_s, "resume", adm.position_m))
        if self.state == _REST:
            if self._onset(force_n):
                self.state = _MOVE
                self.onset_time_s = t_s
                self._quiet_ticks = 0
                self._latched = False
                adm.rebase(adm.position_m)  # x measured from where this movement starts
                self.events.append((t_s, "onset", adm.position_m))
        else:
            r = self.rule
            quiet = abs(adm.v_mps) < r.end_velocity_mps and abs(force_n) < r.end_force_n
            self._quiet_ticks = self._quiet_ticks + 1 if quiet else 0
            if self._quiet_ticks >= self._end_ticks and t_s - self.onset_time_s >= r.min_duration_s:
                self.state = _REST
                adm.rebase(adm.position_m)
                self.events.append((t_s, "rest", adm.position_m))
        const = self._move_const if self.state == _MOVE else self._rest_const
        if const is not None:
            c0, k0 = const
            c1, k1, c2, k2 = c0, k0, c0, k0
        else:
            # The law at the three RK4 stage times with the period's start state, held over it
            # (as Admittance.step); the values at t_s are the ones in force (logged at t_s).
            law, tl, h = (self._move_law, t_s - self.onset_time_s, adm.dt_s)
            if self.state != _MOVE:
                law, tl = self._rest_law, 0.0
            x, v = adm.x_m, adm.v_mps
            c0, k0 = law(tl, x, v, force_n)
            c1, k1 = law(tl + 0.5 * h, x, v, force_n)
            c2, k2 = law(tl + h, x, v, force_n)
            latch = self._latch
            if latch is not None and self.state == _MOVE and (self._latched or c0 == latch):
                self._latched = True
                c0 = c1 = c2 = latch
        # The envelope's impedance bounds, on every law (bundled laws stay inside the defaults).
        lo, hi, klo, khi = self._c_lo, self._c_hi, self._k_lo, self._k_hi
        if not (lo <= c0 <= hi and lo <= c1 <= hi and lo <= c2 <= hi):
            c0, c1, c2 = (min(max(c, lo), hi) for c in (c0, c1, c2))
        if not (klo <= k0 <= khi and klo <= k1 <= khi and klo <= k2 <= khi):
            k0, k1, k2 = (min(max(k, klo), khi) for k in (k0, k1, k2))
        if self._dc_max > 0.0 or self._dk_max > 0.0:
            c0, k0, c1, k1, c2, k2 = self._rate_limited(c0, k0, c1, k1, c2, k2)
        tank = self.tank
        if tank is not None:
            x = adm.x_m
            k0, k1, k2 = tank.pay(self._k_end, k0, k1, k2, x, x + adm.dt_s * adm.v_mps)
            tank.fill(c0, adm.v_mps, adm.dt_s)
        self._k_end = k2
        adm.integrate(force_n, c0, k0, c1, k1, c2, k2)
        self.damping_nspm, self.stiffness_npm = c0, k0
        self._envelope(adm)
        return adm.origin_m + adm.x_m, adm.v_mps, adm.a_mps2

    def _rate_limited(
        self, c0: float, k0: float, c1: float, k1: float, c2: float, k2: float
    ) -> tuple[float, float, float, float, float, float]:
        """The stage values moved at most the rate limit from the last values in force."""
        dc, dk = self._dc_max, self._dk_max
        c0 = rate_limit(c0, self.damping_nspm, dc)
        k0 = rate_limit(k0, self.stiffness_npm, dk)
        c1, k1 = rate_limit(c1, c0, 0.5 * dc), rate_limit(k1, k0, 0.5 * dk)
        c2, k2 = rate_limit(c2, c0, dc), rate_limit(k2, k0, dk)
        return c0, k0, c1, k1, c2, k2

    def _envelope(self, adm: Admittance) -> None:
        """Velocity limit, braking towards a wall and the soft walls on the integrated set-point
        (in this order)."""
        v, v_max = adm.v_mps, self._v_max
        if v > v_max or v < -v_max:
            adm.v_mps = v = v_max if v > 0.0 else -v_max
            adm.a_mps2 = 0.0
        p = adm.origin_m + adm.x_m
        if v > 0.0:  # towards the high wall: no faster than it can still stop
            d = self._soft_hi - p
            if v * v > self._two_a * d:
                adm.v_mps, adm.a_mps2 = math.sqrt(self._two_a * d) if d > 0.0 else 0.0, 0.0
        elif v < 0.0:
            d = p - self._soft_lo
            if v * v > self._two_a * d:
                adm.v_mps, adm.a_mps2 = -math.sqrt(self._two_a * d) if d > 0.0 else 0.0, 0.0
        # Past a wall the braking above has already stopped any velocity further out.
        if p > self._soft_hi:
            adm.x_m = self._soft_hi - adm.origin_m
        elif p < self._soft_lo:
            adm.x_m = self._soft_lo - adm.origin_m
