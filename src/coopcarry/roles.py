"""Who leads: the two roles of the paper's experiments behind one interface (pure Python).

A role owns the robot's side and the human's side of one kind of run:

* :class:`HumanLeads` (Experiment 2): the human's leader arm moves along its plan; the robot
  follows with the variable-impedance controller (law + Fig. 15 state machine + admittance).
* :class:`RobotLeads` (Experiment 1): the motor follows the plan (plus an optional perturbation);
  a passive follower arm with known, time-varying impedance holds the handle.
* :class:`HumanAlone`: the leader carries the object alone (the reference floor).
* :class:`HumanPair`: the leader and a second human, whose hand the motor renders (the
  human-human reference).
* :class:`PersonLeads`: a person leads through the handle (``coopcarry play``); no simulated
  arm.

The loop calls, per block of ticks, :meth:`Role.begin_block` (the role's per-tick inputs for those
ticks), then per tick :meth:`Role.tick`, which returns the motor set-point and the muscle force,
and at the block's end :meth:`Role.end_block`, which returns the role's own record columns.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Protocol

import numpy as np

from .admittance import Admittance
from .controller import ControllerState, FollowerController
from .human import FollowerArm, LeaderArm

Block = Callable[[int, int], dict[str, np.ndarray]]
"""``(i0, i1) -> arrays`` of per-tick inputs for ticks ``i0 <= i < i1``."""

#: The role's record columns, in this order (see :mod:`coopcarry.channels`).
ROLE_COLUMNS = (
    "command_acceleration",
    "damping",
    "stiffness",
    "state",
    "truth_damping",
    "truth_stiffness",
    "truth_origin",
    "truth_schedule_time",
    "tank_energy",
)


class Role(Protocol):
    """One interface for both roles (see the module docstring)."""

    #: ``"human"`` or ``"robot"``.
    leader: str
    #: Constant of ``signals/impedance/mass`` [kg].
    impedance_mass_kg: float
    #: Constant of ``signals/human/truth/mass`` [kg] (NaN when the human leads).
    truth_mass_kg: float

    def begin_block(self, i0: int, i1: int) -> None:
        """Prepare the per-tick inputs of ticks ``i0 <= i < i1``."""
        ...

    def tick(
        self, j: int, t_s: float, x_obj: float, v_obj: float, x_hand: float, v_hand: float,
        f_h: float, f_hand: float,
    ) -> tuple[float, float, float, float]:  # fmt: skip
        """One control period: ``(x_cmd [m], v_cmd [m/s], a_cmd [m/s^2], f_muscle [N])``.

        Args:
            j: Tick index within the block.
            t_s: Simulation time [s].
            x_obj / v_obj: Carriage position [m] and velocity [m/s].
            x_hand / v_hand: Hand position [m] and velocity [m/s].
            f_h: The controller's human-force estimate [N] (from its F/T reading).
            f_hand: The force the human feels at the hand [N] (the palm compliance's force on
                the handle): the human's only force sense.
        """
        ...

    def end_block(self) -> dict[str, np.ndarray]:
        """The role's record columns (:data:`ROLE_COLUMNS`) of the block, shape ``(n,)`` each."""
        ...

    def events(self) -> list[tuple[float, str, float]]:
        """``(time_s, kind, position_m)`` of the role's transitions."""
        ...


def _follower_row(ctl: FollowerController, a_cmd: float) -> tuple[float, ...]:
    """The role columns of a tick where the robot follows with ``ctl`` (no arm ground truth)."""
    nan = math.nan
    tank = ctl.tank
    return (a_cmd, ctl.damping_nspm, ctl.stiffness_npm, ctl.state, nan, nan, nan, nan,
            tank.energy_j if tank is not None else nan)  # fmt: skip


def _columns(rows: list[tuple[float, ...]]) -> dict[str, np.ndarray]:
    arr = np.array(rows, dtype=float).reshape(len(rows), len(ROLE_COLUMNS))
    return {name: arr[:, j] for j, name in enumerate(ROLE_COLUMNS)}


class HumanLeads:
    """Experiment 2: leader arm + variable-impedance follower controller.

    Args:
        controller: The robot's controller.
        arm: The human's leader arm.
        inputs: Per-block leader inputs: ``x_eq``, ``v_eq``, ``f_ff``, ``noise`` [m, m/s, N, 1]
            (``noise``: unit-variance samples the arm scales).
        virtual_mass_kg: The admittance's mass (logged as the robot's impedance mass).
    """

    leader = "human"
    truth_mass_kg = math.nan

    def __init__(
        self,
        *,
        controller: FollowerController,
        arm: LeaderArm,
        inputs: Block,
        virtual_mass_kg: float,
    ) -> None:
        self.controller = controller
        self.arm = arm
        self.inputs = inputs
        self.impedance_mass_kg = virtual_mass_kg
        #: Set by the loop's fault monitor: the controller holds position (coopcarry.faults).
        self.holding = False
        self._rows: list[tuple[float, ...]] = []

    def begin_block(self, i0: int, i1: int) -> None:
        b = self.inputs(i0, i1)
        self.arm.set_inputs(b["x_eq"], b["v_eq"], b["f_ff"], b["noise"])
        self._rows = []

    def tick(
        self, j: int, t_s: float, x_obj: float, v_obj: float, x_hand: float, v_hand: float,
        f_h: float, f_hand: float,
    ) -> tuple[float, float, float, float]:  # fmt: skip
        ctl = self.controller
        x_cmd, v_cmd, a_cmd = ctl.step(t_s, f_h, self.holding)
        f_m = self.arm.step(j, t_s, x_hand, v_hand, f_hand, x_obj, v_obj)
        self._rows.append(_follower_row(ctl, a_cmd))
        return x_cmd, v_cmd, a_cmd, f_m

    def end_block(self) -> dict[str, np.ndarray]:
        return _columns(self._rows)

    def events(self) -> list[tuple[float, str, float]]:
        return sorted(self.controller.events + self.arm.events, key=lambda e: e[0])


class PersonLeads:
    """A person leads (``coopcarry play``): the robot follows with the controller, and the
    person's force reaches the handle from outside the roles (the viewer's perturbation, or a
    scripted force in tests); no simulated arm acts (its grip is released, its muscles off).

    Args:
        controller: The robot's controller.
        virtual_mass_kg: The admittance's mass (logged as the robot's impedance mass).
    """

    leader = "human"
    truth_mass_kg = math.nan

    def __init__(self, *, controller: FollowerController, virtual_mass_kg: float) -> None:
        self.controller = controller
        self.impedance_mass_kg = virtual_mass_kg
        self.holding = False
        self._rows: list[tuple[float, ...]] = []

    def begin_block(self, i0: int, i1: int) -> None:
        self._rows = []

    def tick(
        self, j: int, t_s: float, x_obj: float, v_obj: float, x_hand: float, v_hand: float,
        f_h: float, f_hand: float,
    ) -> tuple[float, float, float, float]:  # fmt: skip
        ctl = self.controller
        x_cmd, v_cmd, a_cmd = ctl.step(t_s, f_h, self.holding)
        self._rows.append(_follower_row(ctl, a_cmd))
        return x_cmd, v_cmd, a_cmd, 0.0

    def end_block(self) -> dict[str, np.ndarray]:
        return _columns(self._rows)

    def events(self) -> list[tuple[float, str, float]]:
        return sorted(self.controller.events, key=lambda e: e[0])


class HumanAlone:
    """The human-alone reference: the leader arm carries the object, no robot acts on it.

    The scene has no carriage mass and no motor gains (``robot.present = false``), so the object
    is a free body on the rail; the robot's impedance columns are NaN.

    Args:
        arm: The human's leader arm.
        inputs: Per-block leader inputs, as for :class:`HumanLeads`.
    """

    leader = "human"
    impedance_mass_kg = math.nan
    truth_mass_kg = math.nan

    def __init__(self, *, arm: LeaderArm, inputs: Block) -> None:
        self.arm = arm
        self.inputs = inputs
        self._n = 0

    def begin_block(self, i0: int, i1: int) -> None:
        b = self.inputs(i0, i1)
        self.arm.set_inputs(b["x_eq"], b["v_eq"], b["f_ff"], b["noise"])
        self._n = 0

    def tick(
        self, j: int, t_s: float, x_obj: float, v_obj: float, x_hand: float, v_hand: float,
        f_h: float, f_hand: float,
    ) -> tuple[float, float, float, float]:  # fmt: skip
        self._n += 1
        return x_obj, v_obj, 0.0, self.arm.step(j, t_s, x_hand, v_hand, f_hand, x_obj, v_obj)

    def end_block(self) -> dict[str, np.ndarray]:
        n = self._n
        cols = {name: np.full(n, math.nan) for name in ROLE_COLUMNS}
        cols["command_acceleration"] = np.zeros(n)
        cols["state"] = np.full(n, float(ControllerState.NO_ROBOT))
        return cols

    def events(self) -> list[tuple[float, str, float]]:
        return list(self.arm.events)


class HumanPair:
    """The human-human reference: the leader, and a second human's arm in the robot's place.

    The second human holds the object at the carriage (a rigid grip on its side).  The carriage
    has no mass of its own (``scene`` built with ``carriage_massless``) and the motor renders the
    partner's hand: each tick the object and the partner's hand move as one body of mass
    ``m_f + M_o`` under the leader's force at the handle (the F/T estimate ``f_h``, as a robot
    would measure it) and the partner's muscle force ``f_p``::

        (m_f + M_o) x'' = f_h + f_p

    integrated (RK4, :class:`coopcarry.admittance.Admittance`) into the servo's set-points.  The
    partner is an Experiment 1 follower arm (passive or active), sensing its own hand, which is
    the carriage.  The motor force is then the partner's hand's force on the object,
    ``f_p - m_f x''`` (plus the handle's inertia): the robot-force columns and the load-sharing
    metrics read as the partner's.  The impedance columns hold the partner's own impedance.

    Args:
        arm: The leader's arm.
        inputs: Per-block leader inputs, as for :class:`HumanLeads`.
        partner: The second human's follower arm.
        partner_noise: Per-block unit-variance motor noise samples of the partner.
        admittance: The rendered body, its mass ``m_f + M_o`` [kg].
        partner_mass_kg: The partner's hand mass ``m_f`` [kg] (logged as the impedance mass).
    """

    leader = "human"
    truth_mass_kg = math.nan

    def __init__(
        self,
        *,
        arm: LeaderArm,
        inputs: Block,
        partner: FollowerArm,
        partner_noise: Callable[[int, int], np.ndarray],
        admittance: Admittance,
        partner_mass_kg: float,
    ) -> None:
        self.arm = arm
        self.inputs = inputs
        self.partner = partner
        self.partner_noise = partner_noise
        self.admittance = admittance
        self.impedance_mass_kg = partner_mass_kg
        self.partner_force_n = 0.0
        self._rows: list[tuple[float, ...]] = []

    def begin_block(self, i0: int, i1: int) -> None:
        b = self.inputs(i0, i1)
        self.arm.set_inputs(b["x_eq"], b["v_eq"], b["f_ff"], b["noise"])
        self.partner.set_inputs(self.partner_noise(i0, i1))
        self._rows = []

    @staticmethod
    def _free(t_s: float, x_m: float, v_mps: float, f_n: float) -> tuple[float, float]:
        return 0.0, 0.0

    def tick(
        self, j: int, t_s: float, x_obj: float, v_obj: float, x_hand: float, v_hand: float,
        f_h: float, f_hand: float,
    ) -> tuple[float, float, float, float]:  # fmt: skip
        p = self.partner
        f_p = p.step(j, t_s, x_obj, v_obj)  # its hand is the carriage
        self.partner_force_n = f_p
        adm = self.admittance
        adm.step(f_h + f_p, self._free, t_s)
        f_m = self.arm.step(j, t_s, x_hand, v_hand, f_hand, x_obj, v_obj)
        nan = math.nan
        self._rows.append(
            (adm.a_mps2, p.damping_nspm, p.stiffness_npm, ControllerState.HUMAN_PARTNER,
             nan, nan, nan, nan, nan)
        )  # fmt: skip
        return adm.position_m, adm.v_mps, adm.a_mps2, f_m

    def end_block(self) -> dict[str, np.ndarray]:
        return _columns(self._rows)

    def events(self) -> list[tuple[float, str, float]]:
        leader = list(self.arm.events)
        partner = [(t, f"partner: {kind}", x) for t, kind, x in self.partner.events]
        return sorted(leader + partner, key=lambda e: e[0])


class RobotLeads:
    """Experiment 1: the motor follows its set-points; a passive follower arm holds the handle.

    Args:
        arm: The follower arm (its impedance is the ground truth).
        inputs: Per-block set-points ``x``, ``v``, ``a`` [m, m/s, m/s^2] and arm ``noise``
            (unit-variance samples the arm scales).
        servo_mass_kg / servo_damping_nspm / servo_stiffness_npm: The position servo as the
            robot's impedance (the mass it moves, kv, kp).
        truth_mass_kg: The arm's true mass: every body the arm moves (hand and palm) [kg].
    """

    leader = "robot"

    def __init__(
        self,
        *,
        arm: FollowerArm,
        inputs: Block,
        servo_mass_kg: float,
        servo_damping_nspm: float,
        servo_stiffness_npm: float,
        truth_mass_kg: float,
    ) -> None:
        self.arm = arm
        self.inputs = inputs
        self.impedance_mass_kg = servo_mass_kg
        self.truth_mass_kg = truth_mass_kg
        self._c, self._k = servo_damping_nspm, servo_stiffness_npm
        self._x: list[float] = []
        self._v: list[float] = []
        self._a: list[float] = []
        self._rows: list[tuple[float, ...]] = []

    def begin_block(self, i0: int, i1: int) -> None:
        b = self.inputs(i0, i1)
        self._x, self._v, self._a = b["x"].tolist(), b["v"].tolist(), b["a"].tolist()
        self.arm.set_inputs(b["noise"])
        self._rows = []

    def tick(
        self, j: int, t_s: float, x_obj: float, v_obj: float, x_hand: float, v_hand: float,
        f_h: float, f_hand: float,
    ) -> tuple[float, float, float, float]:  # fmt: skip
        arm = self.arm
        f_m = arm.step(j, t_s, x_hand, v_hand)
        a_cmd = self._a[j]
        self._rows.append(
            (
                a_cmd,
                self._c,
                self._k,
                ControllerState.ROBOT_LEADS,
                arm.damping_nspm,
                arm.stiffness_npm,
                arm.x_start_m,
                arm.clock_s,
                math.nan,
            )
        )
        return self._x[j], self._v[j], a_cmd, f_m

    def end_block(self) -> dict[str, np.ndarray]:
        return _columns(self._rows)

    def events(self) -> list[tuple[float, str, float]]:
        return list(self.arm.events)
