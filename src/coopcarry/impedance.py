"""Robot impedance laws: damping c(t) [N s/m] and stiffness k(t) [N/m] against time since onset.

Eq. 12 of Rahman et al. (1999): ``f = m x'' + c(t) x' + k(t) x``.  A law maps the time since the
detected movement onset ``t`` [s] to ``(c, k)``; the virtual mass ``m`` [kg] is constant and lives
in the admittance.  Laws are selected by name from :data:`LAWS` (scenario key
``robot.impedance.law``), each reading its own parameter sub-table, so an unselected law's
parameters never get in the way.

The paper publishes only: constant model c = 16 N s/m, k = 0; rest state c = 100 N s/m, k = 0
(Fig. 15); the proposed model is high at onset and ~0 (its lowest values, c = 16) after 0.4 s
(Fig. 12); the arbitrary model goes from high to low within 0.2 s (Fig. 13).  Decay laws and peak
stiffness are illustrative (DESIGN.md section 2).

Laws are evaluated three times per 1 ms RK4 step, so ``damping_stiffness`` works on plain floats;
``evaluate`` is the vectorised twin for plots and logs.
"""

from __future__ import annotations

import bisect
import math
from abc import ABC, abstractmethod
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray


class ImpedanceLaw(ABC):
    """A schedule ``t -> (c(t), k(t))`` with ``t`` the time since movement onset [s]."""

    #: Whether the controller's rest state (Fig. 15) applies between movements.  ``False`` for
    #: laws that are constant by definition.
    uses_rest_state: bool = True

    @abstractmethod
    def damping_stiffness(self, t_s: float) -> tuple[float, float]:
        """Damping [N s/m] and stiffness [N/m] at ``t_s`` seconds after onset (plain floats)."""

    def evaluate(self, t_s: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Vectorised :meth:`damping_stiffness`: arrays of damping [N s/m], stiffness [N/m]."""
        t = np.asarray(t_s, dtype=float)
        out = np.array([self.damping_stiffness(float(ti)) for ti in t.ravel()]).reshape(
            (*t.shape, 2)
        )
        return out[..., 0], out[..., 1]


@dataclass(frozen=True)
class ConstantLaw(ImpedanceLaw):
    """Constant impedance (paper: c = 16 N s/m, k = 0, the lowest values of the proposed model).

    Attributes:
        damping_nspm: Damping [N s/m].
        stiffness_npm: Stiffness [N/m].
    """

    damping_nspm: float = 16.0
    stiffness_npm: float = 0.0
    uses_rest_state = False

    def damping_stiffness(self, t_s: float) -> tuple[float, float]:
        return self.damping_nspm, self.stiffness_npm


@dataclass(frozen=True)
class ExponentialLaw(ImpedanceLaw):
    """Exponential decay from onset values to final values with time constant ``tau_s``.

    .. math:: c(t) = c_\\infty + (c_0 - c_\\infty) e^{-t/\\tau}, \\;
              k(t) = k_\\infty + (k_0 - k_\\infty) e^{-t/\\tau}

    Attributes:
        c0_nspm: Damping at onset [N s/m].
        c_inf_nspm: Final damping [N s/m].
        k0_npm: Stiffness at onset [N/m].
        k_inf_npm: Final stiffness [N/m].
        tau_s: Time constant [s].
    """

    c0_nspm: float = 100.0
    c_inf_nspm: float = 16.0
    k0_npm: float = 0.0
    k_inf_npm: float = 0.0
    tau_s: float = 0.09

    def damping_stiffness(self, t_s: float) -> tuple[float, float]:
        e = math.exp(-t_s / self.tau_s) if t_s > 0.0 else 1.0
        return (
            self.c_inf_nspm + (self.c0_nspm - self.c_inf_nspm) * e,
            self.k_inf_npm + (self.k0_npm - self.k_inf_npm) * e,
        )


@dataclass(frozen=True)
class LinearRampLaw(ImpedanceLaw):
    """Linear ramp from onset values to final values, reached at ``ramp_s`` (Fig. 13 shape).

    Attributes:
        c0_nspm: Damping at onset [N s/m].
        c_inf_nspm: Damping from ``ramp_s`` on [N s/m].
        k0_npm: Stiffness at onset [N/m].
        k_inf_npm: Stiffness from ``ramp_s`` on [N/m].
        ramp_s: Ramp duration [s].
    """

    c0_nspm: float = 100.0
    c_inf_nspm: float = 16.0
    k0_npm: float = 0.0
    k_inf_npm: float = 0.0
    ramp_s: float = 0.2

    def damping_stiffness(self, t_s: float) -> tuple[float, float]:
        s = min(max(t_s / self.ramp_s, 0.0), 1.0)
        return (
            self.c0_nspm + (self.c_inf_nspm - self.c0_nspm) * s,
            self.k0_npm + (self.k_inf_npm - self.k0_npm) * s,
        )


@dataclass(frozen=True)
class TabulatedLaw(ImpedanceLaw):
    """Piecewise-linear schedule through tabulated points, held constant outside the table.

    Attributes:
        time_s: Strictly increasing times since onset [s], first >= 0.
        damping_nspm: Damping at each time [N s/m].
        stiffness_npm: Stiffness at each time [N/m].
    """

    time_s: tuple[float, ...]
    damping_nspm: tuple[float, ...]
    stiffness_npm: tuple[float, ...]

    def __post_init__(self) -> None:
        n = len(self.time_s)
        if n < 2 or len(self.damping_nspm) != n or len(self.stiffness_npm) != n:
            raise ValueError("a tabulated schedule needs >= 2 points and equal-length columns")
        if any(b <= a for a, b in zip(self.time_s, self.time_s[1:], strict=False)):
            raise ValueError("time_s must be strictly increasing")

    def damping_stiffness(self, t_s: float) -> tuple[float, float]:
        ts = self.time_s
        if t_s <= ts[0]:
            return self.damping_nspm[0], self.stiffness_npm[0]
        if t_s >= ts[-1]:
            return self.damping_nspm[-1], self.stiffness_npm[-1]
        i = bisect.bisect_right(ts, t_s) - 1
        w = (t_s - ts[i]) / (ts[i + 1] - ts[i])
        c = self.damping_nspm[i] + w * (self.damping_nspm[i + 1] - self.damping_nspm[i])
        k = self.stiffness_npm[i] + w * (self.stiffness_npm[i + 1] - self.stiffness_npm[i])
        return c, k

    def evaluate(self, t_s: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        t = np.asarray(t_s, dtype=float)
        return (
            np.interp(t, self.time_s, self.damping_nspm),
            np.interp(t, self.time_s, self.stiffness_npm),
        )


def _schedule_from_params(params: Mapping[str, Any]) -> ImpedanceLaw:
    """Build the schedule of a ``proposed``/``arbitrary`` sub-table (see scenarios/README.md)."""
    shape = params["shape"]
    if shape == "exponential":
        return ExponentialLaw(
            c0_nspm=params["c0_nspm"],
            c_inf_nspm=params["c_inf_nspm"],
            k0_npm=params["k0_npm"],
            k_inf_npm=params["k_inf_npm"],
            tau_s=params["tau_s"],
        )
    if shape == "linear":
        return LinearRampLaw(
            c0_nspm=params["c0_nspm"],
            c_inf_nspm=params["c_inf_nspm"],
            k0_npm=params["k0_npm"],
            k_inf_npm=params["k_inf_npm"],
            ramp_s=params["ramp_s"],
        )
    if shape == "table":
        return TabulatedLaw(
            time_s=tuple(params["time_s"]),
            damping_nspm=tuple(params["damping_nspm"]),
            stiffness_npm=tuple(params["stiffness_npm"]),
        )
    raise ValueError(f"unknown schedule shape {shape!r}; valid: exponential, linear, table")


def _constant_from_params(params: Mapping[str, Any]) -> ImpedanceLaw:
    return ConstantLaw(damping_nspm=params["damping_nspm"], stiffness_npm=params["stiffness_npm"])


#: Law name -> builder from that law's parameter sub-table.  A new law is a class plus a line here
#: (and its sub-table in :mod:`coopcarry.scenario`).
LAWS: dict[str, Callable[[Mapping[str, Any]], ImpedanceLaw]] = {
    "constant": _constant_from_params,
    "proposed": _schedule_from_params,
    "arbitrary": _schedule_from_params,
}


def make_law(name: str, params: Mapping[str, Any]) -> ImpedanceLaw:
    """Build the law ``name`` from its parameter sub-table.

    Raises:
        KeyError: ``name`` is not in :data:`LAWS` (the message lists the valid names).
    """
    try:
        builder = LAWS[name]
    except KeyError:
        raise KeyError(
            f"unknown impedance law {name!r}; valid: {', '.join(sorted(LAWS))}"
        ) from None
    return builder(params)


def law_names() -> Sequence[str]:
    """Registered law names, sorted."""
    return sorted(LAWS)
