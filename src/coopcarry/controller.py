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
from dataclasses import dataclass

from .admittance import Admittance
from .impedance import ConstantLaw, ImpedanceLaw, uses_rest_state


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


_REST, _MOVE = int(ControllerState.REST), int(ControllerState.MOVE)


class FollowerController:
    """Variable-impedance follower: state machine + law + RK4 admittance.

    Args:
        law: Impedance law used during movements (:class:`~coopcarry.impedance.ImpedanceLaw`).
        rest: Rest impedance (Fig. 15's ``c(t) = 100 & k = 0``), a law as well.
        admittance: The admittance integrator (holds the virtual mass and period).
        rule: Onset and end detection.

    Attributes:
        state: :class:`ControllerState` value (``REST`` or ``MOVE``) as an int.
        onset_time_s: Time of the last detected onset [s].
        damping_nspm / stiffness_npm: The values in force at the start of the last step.
        events: ``(time_s, "onset" | "rest", position_m)`` of every transition.
    """

    REST, MOVE = _REST, _MOVE

    def __init__(
        self,
        *,
        law: ImpedanceLaw,
        rest: ImpedanceLaw,
        admittance: Admittance,
        rule: OnsetRule,
    ) -> None:
        self.law = law
        self.rest = rest
        self.adm = admittance
        self.rule = rule
        self.state = _REST
        self.onset_time_s = 0.0
        self._quiet_ticks = 0
        self._end_ticks = max(1, round(rule.end_hold_s / admittance.dt_s))
        r = rule
        self._use_f = r.mode in ("force", "either", "both")
        self._use_v = r.mode in ("velocity", "either", "both")
        self._need_both = r.mode == "both"
        self._move_law = law.damping_stiffness
        rest_law = rest if uses_rest_state(law) else law
        self._rest_law = rest_law.damping_stiffness
        c, k = self._rest_law(0.0, 0.0, 0.0, 0.0)
        self.damping_nspm, self.stiffness_npm = c, k
        # Constant impedances (the rest state; the constant law in every state) skip the law
        # calls of the RK4 stages: the same arithmetic with the same values, about 0.7 us less.
        # Exactly ConstantLaw: a subclass may make its values depend on the state.
        self._rest_const = (c, k) if type(rest_law) is ConstantLaw else None
        self._move_const = (
            law.damping_stiffness(0.0, 0.0, 0.0, 0.0) if type(law) is ConstantLaw else None
        )
        self.events: list[tuple[float, str, float]] = []

    def _onset(self, force_n: float) -> bool:
        r = self.rule
        f_hit = abs(force_n) > r.force_threshold_n
        v_hit = abs(self.adm.v_mps) > r.velocity_threshold_mps
        if self._need_both:
            return f_hit and v_hit
        return (self._use_f and f_hit) or (self._use_v and v_hit)

    def step(self, t_s: float, force_n: float) -> tuple[float, float, float]:
        """One control period at time ``t_s`` [s] with the human force ``force_n`` [N].

        Returns:
            The motor set-point: absolute position [m], velocity [m/s] and the admittance's
            acceleration [m/s^2] at the end of the period.
        """
        adm = self.adm
        if self.state == _REST:
            if self._onset(force_n):
                self.state = _MOVE
                self.onset_time_s = t_s
                self._quiet_ticks = 0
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
            c, k = const
            adm.integrate(force_n, c, k, c, k, c, k)
            self.damping_nspm, self.stiffness_npm = c, k
        elif self.state == _MOVE:
            # The values in force at t_s (the first RK4 stage): logged with the tick at t_s.
            self.damping_nspm, self.stiffness_npm = adm.step(
                force_n, self._move_law, t_s - self.onset_time_s
            )
        else:
            self.damping_nspm, self.stiffness_npm = adm.step(force_n, self._rest_law, 0.0)
        return adm.origin_m + adm.x_m, adm.v_mps, adm.a_mps2
