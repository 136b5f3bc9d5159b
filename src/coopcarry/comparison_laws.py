"""Published comparison laws: the earlier and later variable-damping controllers of this field.

Rahman, Ikeura & Mizutani (1999) compare their time-varying impedance with a constant and an
arbitrary one; a study also wants the laws it was meant to improve on and what came after.
These three are registered like every law (``robot.impedance.law = NAME``, parameters in
``[robot.impedance.NAME]``) and are compiled for the batch executor like the paper's laws:

``velocity_switched``: Ikeura & Inooka, "Variable impedance control of a robot for cooperation
    with a human", IEEE ICRA 1995 (ref. 3 of the 1999 paper).  As the 1999 paper summarises it,
    "the damping factor was changed from low level to the high level in a moment at a specified
    velocity": low damping lets the human move quickly, high damping makes positioning stable.
    The switch happens on the decelerating side: ``c = high`` while the movement is
    decelerating and slower than ``switch_speed_mps``, ``c = low`` otherwise; ``k = 0``.

``damping_decay``: Ikeura & Mizutani, "Control of robot cooperating with human motion", IEEE
    RO-MAN 1998 (ref. 1): ``f = c(t) x'`` with an exponential ``c(t)`` and no stiffness, the
    damping-only predecessor of the 1999 model.  ``c(t) = c_inf + (c0 - c_inf) e^(-t/tau)``.

``intention_damping``: Lecours, Mayer-St-Onge & Gosselin, "Variable admittance control of a
    four-degree-of-freedom intelligent assist device", IEEE ICRA 2012: the damping falls when
    the human accelerates the load and rises when they decelerate it, in proportion to the
    magnitude of the acceleration, so that starting is light and stopping is firm.
    ``c = clip(c_nom -/+ gain |e|, c_min, c_max)`` (minus when accelerating).

**What is reconstructed.**  The 1995 and 2012 papers' full texts were not available to us; the
formulas follow their published descriptions (the 1999 paper's summary of ref. 3; the 2012
abstract and its patent, US 9,308,645, which describe the damping and virtual mass lowered while
accelerating and raised while decelerating).  Every numeric default is illustrative [I].  Two
choices are ours and are stated where they act:

* **Accelerating or decelerating** is read from the measured state, not from a differentiated
  signal: ``e = f - c_ref v`` is the force left to accelerate the load through an admittance
  of damping ``c_ref`` (``e = m a`` for its virtual mass ``m``, with ``k = 0``), so the movement
  accelerates when ``e v > 0`` and decelerates when ``e v < 0``.  No derivative, no filter, no
  memory: the law stays a function of ``(t, x, v, f)`` like every other.
* **Lecours' gain** is per newton rather than per m/s^2: ``gain |e| = (alpha / m) |m a|``.  Their
  virtual-mass variation is left out: the testbed's virtual mass is constant.

Each law is a frozen dataclass with a float path (the 1 kHz loop) and an array path (N carries
at once); :mod:`coopcarry._jit` repeats the float path for the compiled loop.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Annotated, Any

import numpy as np
from pydantic import Field

from .impedance import FloatOrArray, _FloatFastPath, exponential_schedule, register_law


def accelerating_force(f_n: FloatOrArray, v_mps: FloatOrArray, c_ref_nspm: float) -> FloatOrArray:
    """``e = f - c_ref v`` [N]: the force that accelerates the load through damping ``c_ref``.

    ``e * v > 0``: the movement is speeding up; ``e * v < 0``: it is slowing down.
    """
    return f_n - c_ref_nspm * v_mps


def _state_arrays(t_s: Any, v_mps: Any, f_n: Any) -> tuple[Any, Any, tuple[int, ...]]:
    """Velocity and force as float arrays, and the shape the law's result takes."""
    v = np.asarray(v_mps, dtype=float)
    f = np.asarray(f_n, dtype=float)
    return v, f, np.broadcast_shapes(np.shape(t_s), v.shape, f.shape)


@dataclass(frozen=True)
class VelocitySwitchedLaw(_FloatFastPath):
    """Velocity-switched damping (Ikeura & Inooka 1995): low, then high "in a moment" on the
    decelerating side at a specified speed; no stiffness.

    ``c = high_damping_nspm`` when the movement decelerates (``e v < 0`` with
    ``e = f - low_damping_nspm v``) and ``|v| < switch_speed_mps``; ``c = low_damping_nspm``
    otherwise; ``k = 0``.  The switch is once per movement: the robot's controller holds the
    high damping from the first tick the law gives it to the next detected onset
    (:attr:`latched_damping_nspm`).  Without the latch the rule chatters: under the high
    damping the leader's force exceeds ``low_damping_nspm v``, the rule reads that as
    accelerating and drops back to low, about 20 times per movement.  (A leader's model of
    this law, :mod:`coopcarry.human`, uses the rule without the latch.)

    Attributes:
        low_damping_nspm: Damping while moving [N s/m].
        high_damping_nspm: Damping after the switch, for positioning [N s/m].
        switch_speed_mps: Speed below which a decelerating movement switches [m/s].
    """

    low_damping_nspm: Annotated[
        float, Field(gt=0.0, description="damping while moving [I: the paper's lowest, 16]")
    ] = 16.0
    high_damping_nspm: Annotated[
        float, Field(gt=0.0, description="damping after the switch [I: the rest damping, 100]")
    ] = 100.0
    switch_speed_mps: Annotated[
        float, Field(gt=0.0, description="switching speed, decelerating side [I]")
    ] = 0.05

    def __post_init__(self) -> None:
        lo, hi, vs = self.low_damping_nspm, self.high_damping_nspm, self.switch_speed_mps
        if hi < lo:
            raise ValueError("high_damping_nspm must be >= low_damping_nspm")

        def fast(t_s: Any, x_m: Any, v_mps: Any, f_n: Any) -> tuple[Any, Any]:
            if v_mps.__class__ is float and f_n.__class__ is float:
                slowing = (f_n - lo * v_mps) * v_mps < 0.0
                return (hi if slowing and abs(v_mps) < vs else lo), 0.0
            return VelocitySwitchedLaw.damping_stiffness(self, t_s, x_m, v_mps, f_n)

        self._use_fast_path(VelocitySwitchedLaw, fast)

    def _array(self, t_s: Any, v_mps: Any, f_n: Any) -> tuple[Any, Any]:
        v, f, shape = _state_arrays(t_s, v_mps, f_n)
        lo, hi = self.low_damping_nspm, self.high_damping_nspm
        slowing = accelerating_force(f, v, lo) * v < 0.0
        c = np.where(slowing & (np.abs(v) < self.switch_speed_mps), hi, lo)
        return np.broadcast_to(c, shape).astype(float), np.zeros(shape)

    def damping_stiffness(
        self, t_s: FloatOrArray, x_m: FloatOrArray, v_mps: FloatOrArray, f_n: FloatOrArray
    ) -> tuple[FloatOrArray, FloatOrArray]:
        if isinstance(v_mps, float | int) and isinstance(f_n, float | int):
            v, f = float(v_mps), float(f_n)
            slowing = accelerating_force(f, v, self.low_damping_nspm) * v < 0.0
            if slowing and abs(v) < self.switch_speed_mps:
                return self.high_damping_nspm, 0.0
            return self.low_damping_nspm, 0.0
        return self._array(t_s, v_mps, f_n)

    @property
    def damping_floor_nspm(self) -> float:
        """Lowest damping the law ever gives [N s/m]."""
        return self.low_damping_nspm

    @property
    def latched_damping_nspm(self) -> float:
        """The damping the controller holds, once given, until the next onset [N s/m]."""
        return self.high_damping_nspm


@dataclass(frozen=True)
class DampingDecayLaw(_FloatFastPath):
    """Damping-only exponential (Ikeura & Mizutani 1998): ``c(t) = c_inf + (c0 - c_inf)
    e^(-t/tau)``, ``k = 0``, on the law's clock from the detected onset.

    Attributes:
        c0_nspm: Damping at onset [N s/m].
        c_inf_nspm: Final damping [N s/m].
        tau_s: Time constant [s].
    """

    c0_nspm: Annotated[
        float, Field(gt=0.0, description="damping at onset [I: the 1999 model's 100]")
    ] = 100.0
    c_inf_nspm: Annotated[
        float, Field(gt=0.0, description="final damping [I: the 1999 model's 16]")
    ] = 16.0
    tau_s: Annotated[float, Field(gt=0.0, description="time constant [I]")] = 0.09

    def __post_init__(self) -> None:
        c0, ci, tau, exp = self.c0_nspm, self.c_inf_nspm, self.tau_s, math.exp
        dc = c0 - ci

        def fast(t_s: Any, x_m: Any, v_mps: Any, f_n: Any) -> tuple[Any, Any]:
            if t_s.__class__ is float:
                e = exp(-t_s / tau) if t_s > 0.0 else 1.0
                return ci + dc * e, 0.0
            return DampingDecayLaw.damping_stiffness(self, t_s, x_m, v_mps, f_n)

        self._use_fast_path(DampingDecayLaw, fast)

    def damping_stiffness(
        self, t_s: FloatOrArray, x_m: FloatOrArray, v_mps: FloatOrArray, f_n: FloatOrArray
    ) -> tuple[FloatOrArray, FloatOrArray]:
        c = exponential_schedule(t_s, self.c0_nspm, self.c_inf_nspm, self.tau_s)
        if isinstance(t_s, float | int):
            return c, 0.0
        return c, np.zeros(np.shape(c))

    @property
    def damping_floor_nspm(self) -> float:
        """Lowest damping the law ever gives [N s/m]."""
        return min(self.c0_nspm, self.c_inf_nspm)


@dataclass(frozen=True)
class IntentionDampingLaw(_FloatFastPath):
    """Intention-based variable damping (Lecours, Mayer-St-Onge & Gosselin 2012): lower while
    the human accelerates the load, higher while they decelerate it; no stiffness.

    With ``e = f - nominal_damping_nspm v``: ``c = c_nom - gain |e|`` when ``e v > 0``,
    ``c = c_nom + gain |e|`` when ``e v < 0``, ``c = c_nom`` when ``e v = 0``; clipped to
    ``[min_damping_nspm, max_damping_nspm]``; ``k = 0``.

    Attributes:
        nominal_damping_nspm: Damping with no intention read [N s/m].
        gain_spm: Damping change per newton of accelerating force [N s/m per N = s/m].
        min_damping_nspm: Lower bound [N s/m] (> 0 keeps the admittance stable).
        max_damping_nspm: Upper bound [N s/m].
    """

    nominal_damping_nspm: Annotated[float, Field(gt=0.0, description="nominal damping [I]")] = 30.0
    gain_spm: Annotated[
        float, Field(ge=0.0, description="damping change per newton of accelerating force [I]")
    ] = 5.0
    min_damping_nspm: Annotated[float, Field(gt=0.0, description="lower bound [I]")] = 10.0
    max_damping_nspm: Annotated[float, Field(gt=0.0, description="upper bound [I]")] = 100.0

    def __post_init__(self) -> None:
        cn, g = self.nominal_damping_nspm, self.gain_spm
        lo, hi = self.min_damping_nspm, self.max_damping_nspm
        if not lo <= cn <= hi:
            raise ValueError("need min_damping_nspm <= nominal_damping_nspm <= max_damping_nspm")

        def fast(t_s: Any, x_m: Any, v_mps: Any, f_n: Any) -> tuple[Any, Any]:
            if v_mps.__class__ is float and f_n.__class__ is float:
                e = f_n - cn * v_mps
                s = e * v_mps
                c = cn - g * abs(e) if s > 0.0 else (cn + g * abs(e) if s < 0.0 else cn)
                return (lo if c < lo else (hi if c > hi else c)), 0.0
            return IntentionDampingLaw.damping_stiffness(self, t_s, x_m, v_mps, f_n)

        self._use_fast_path(IntentionDampingLaw, fast)

    def _array(self, t_s: Any, v_mps: Any, f_n: Any) -> tuple[Any, Any]:
        v, f, shape = _state_arrays(t_s, v_mps, f_n)
        e = accelerating_force(f, v, self.nominal_damping_nspm)
        c = self.nominal_damping_nspm - np.sign(e * v) * self.gain_spm * np.abs(e)
        c = np.clip(c, self.min_damping_nspm, self.max_damping_nspm)
        return np.broadcast_to(c, shape).astype(float), np.zeros(shape)

    def damping_stiffness(
        self, t_s: FloatOrArray, x_m: FloatOrArray, v_mps: FloatOrArray, f_n: FloatOrArray
    ) -> tuple[FloatOrArray, FloatOrArray]:
        if isinstance(v_mps, float | int) and isinstance(f_n, float | int):
            c, k = self._array(0.0, float(v_mps), float(f_n))
            return float(c), float(k)
        return self._array(t_s, v_mps, f_n)

    @property
    def damping_floor_nspm(self) -> float:
        """Lowest damping the law ever gives [N s/m]."""
        return self.min_damping_nspm


#: The comparison laws, by registry name.
COMPARISON_LAWS: dict[str, type] = {
    "velocity_switched": VelocitySwitchedLaw,
    "damping_decay": DampingDecayLaw,
    "intention_damping": IntentionDampingLaw,
}
_DOCS = {
    "velocity_switched": "Ikeura & Inooka 1995: damping switched low to high at a speed, "
    "decelerating (reconstruction)",
    "damping_decay": "Ikeura & Mizutani 1998: exponential damping, no stiffness",
    "intention_damping": "Lecours et al. 2012: damping lowered when accelerating, raised when "
    "decelerating (reconstruction)",
}
for _name, _cls in COMPARISON_LAWS.items():
    register_law(_name, _cls, doc=_DOCS[_name])

__all__ = [
    "COMPARISON_LAWS",
    "DampingDecayLaw",
    "IntentionDampingLaw",
    "VelocitySwitchedLaw",
    "accelerating_force",
]
