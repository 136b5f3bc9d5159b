"""Minimum-jerk movements (Flash & Hogan 1985; eq. 8 of Rahman et al. 1999) and movement plans.

.. math::

    x(t) = x_0 + (x_f - x_0)(10\\tau^3 - 15\\tau^4 + 6\\tau^5), \\quad \\tau = t / t_f

Peak velocity ``1.875 (x_f - x_0) / t_f`` at ``tau = 0.5``; zero velocity and acceleration at
both ends.  All functions are vectorised over time.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]

PEAK_VELOCITY_FACTOR = 1.875
"""Peak velocity of a minimum-jerk movement in units of amplitude / duration."""


def minimum_jerk(
    time_s: ArrayLike, *, start_m: float, end_m: float, duration_s: float, t0_s: float = 0.0
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Position [m], velocity [m/s] and acceleration [m/s^2] of one minimum-jerk movement.

    Before ``t0_s`` the movement rests at ``start_m``, after ``t0_s + duration_s`` at ``end_m``.

    Args:
        time_s: Sample times [s], any shape.
        start_m: Start position [m].
        end_m: End position [m].
        duration_s: Movement duration [s], > 0.
        t0_s: Start time of the movement [s].

    Returns:
        ``(x, v, a)`` arrays of the shape of ``time_s``.
    """
    if not duration_s > 0:
        raise ValueError(f"duration_s must be > 0, got {duration_s!r}")
    t = np.asarray(time_s, dtype=float)
    tau = np.clip((t - t0_s) / duration_s, 0.0, 1.0)
    amp = end_m - start_m
    tau2 = tau * tau
    tau3 = tau2 * tau
    x = start_m + amp * tau3 * (10.0 - 15.0 * tau + 6.0 * tau2)
    v = (amp / duration_s) * 30.0 * tau2 * (1.0 - tau) ** 2
    a = (amp / duration_s**2) * 60.0 * tau * (1.0 - tau) * (1.0 - 2.0 * tau)
    return x, v, a


@dataclass(frozen=True)
class Movement:
    """One planned minimum-jerk movement.

    Attributes:
        start_time_s: Planned start [s] on the simulation clock.
        start_m: Start position [m].
        end_m: Target position [m].
        duration_s: Planned duration [s].
        hold_s: Planned hold after the movement [s].
    """

    start_time_s: float
    start_m: float
    end_m: float
    duration_s: float
    hold_s: float = 0.0

    @property
    def end_time_s(self) -> float:
        """Planned end of the movement [s]."""
        return self.start_time_s + self.duration_s

    @property
    def amplitude_m(self) -> float:
        """Signed amplitude ``end_m - start_m`` [m]."""
        return self.end_m - self.start_m

    @property
    def peak_velocity_mps(self) -> float:
        """Signed peak velocity [m/s]."""
        return PEAK_VELOCITY_FACTOR * self.amplitude_m / self.duration_s


@dataclass(frozen=True)
class MovementPlan:
    """A sequence of minimum-jerk movements separated by holds (move, hold, move, ...).

    Attributes:
        movements: Movements in time order, non-overlapping, each starting where the previous one
            ended.
        trials: Number of repeated trials the movements fall into, equally many in each
            (:meth:`repeated`).
        trial_period_s: Time from one trial's start to the next [s] (0 for one trial).
    """

    movements: tuple[Movement, ...]
    trials: int = 1
    trial_period_s: float = 0.0

    @classmethod
    def from_segments(
        cls,
        *,
        start_s: float,
        start_m: float,
        targets_m: Sequence[float],
        durations_s: Sequence[float],
        holds_s: Sequence[float],
    ) -> MovementPlan:
        """Build a plan: rest until ``start_s``, then move to each target and hold there.

        Args:
            start_s: Time of the first movement's start [s].
            start_m: Initial position [m].
            targets_m: Absolute target of each movement [m].
            durations_s: Duration of each movement [s].
            holds_s: Hold after each movement [s].
        """
        if not len(targets_m) == len(durations_s) == len(holds_s):
            raise ValueError("targets_m, durations_s and holds_s must have the same length")
        t, x = float(start_s), float(start_m)
        moves = []
        for target, dur, hold in zip(targets_m, durations_s, holds_s, strict=True):
            moves.append(Movement(t, x, float(target), float(dur), float(hold)))
            t += float(dur) + float(hold)
            x = float(target)
        return cls(tuple(moves))

    def repeated(self, trials: int, period_s: float) -> MovementPlan:
        """The plan repeated ``trials`` times, trial ``k`` shifted by ``k * period_s`` [s] (the
        plan must end where it starts and fit in ``period_s``)."""
        if trials == 1:
            return self
        if self.trials != 1:
            raise ValueError("the plan is already repeated")
        moves = tuple(
            Movement(mv.start_time_s + k * period_s, mv.start_m, mv.end_m, mv.duration_s, mv.hold_s)
            for k in range(trials)
            for mv in self.movements
        )
        return MovementPlan(moves, trials, float(period_s))

    @property
    def per_trial(self) -> int:
        """Movements per trial."""
        return len(self.movements) // self.trials

    def trial_movements(self, k: int) -> tuple[Movement, ...]:
        """The movements of trial ``k`` (0-based)."""
        n = self.per_trial
        return self.movements[k * n : (k + 1) * n]

    @property
    def start_m(self) -> float:
        """Position before the first movement [m]."""
        return self.movements[0].start_m if self.movements else 0.0

    @property
    def end_time_s(self) -> float:
        """End of the last movement [s]."""
        return self.movements[-1].end_time_s if self.movements else 0.0

    @property
    def window_end_s(self) -> float:
        """End of the plan window: the last movement's planned end plus its hold [s]."""
        return self.movements[-1].end_time_s + self.movements[-1].hold_s if self.movements else 0.0

    def evaluate(self, time_s: ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Position [m], velocity [m/s], acceleration [m/s^2] of the whole plan at ``time_s``.

        Each sample takes the movement that started last at or before it (rest at the start
        before the first); ``time_s`` sorted ascending (a block of ticks) is evaluated movement
        by movement on its own samples only.
        """
        t = np.asarray(time_s, dtype=float)
        x = np.full(t.shape, self.start_m)
        v = np.zeros(t.shape)
        a = np.zeros(t.shape)
        if t.ndim == 1 and t.size > 1 and bool(np.all(t[1:] >= t[:-1])):
            starts = np.searchsorted(t, [mv.start_time_s for mv in self.movements], side="left")
            for k, mv in enumerate(self.movements):
                i0 = int(starts[k])
                i1 = int(starts[k + 1]) if k + 1 < len(self.movements) else t.size
                if i1 <= i0:
                    continue
                x[i0:i1], v[i0:i1], a[i0:i1] = minimum_jerk(
                    t[i0:i1], start_m=mv.start_m, end_m=mv.end_m, duration_s=mv.duration_s,
                    t0_s=mv.start_time_s,
                )  # fmt: skip
            return x, v, a
        for mv in self.movements:
            xi, vi, ai = minimum_jerk(
                t,
                start_m=mv.start_m,
                end_m=mv.end_m,
                duration_s=mv.duration_s,
                t0_s=mv.start_time_s,
            )
            after = t >= mv.start_time_s
            x = np.where(after, xi, x)
            v = np.where(after, vi, v)
            a = np.where(after, ai, a)
        return x, v, a

    def evaluate_ticks(
        self, i0: int, i1: int, dt_s: float
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        """:meth:`evaluate` at ticks ``i0 <= i < i1`` (``t = i dt``), cached: the loop, the role
        inputs and every copy of a batch with this plan ask for the same block.  The arrays are
        read-only."""
        return _ticks(self, int(i0), int(i1), float(dt_s))


@functools.lru_cache(maxsize=16)
def _ticks(
    plan: MovementPlan, i0: int, i1: int, dt_s: float
) -> tuple[FloatArray, FloatArray, FloatArray]:
    out = plan.evaluate(np.arange(i0, i1) * dt_s)
    for arr in out:
        arr.setflags(write=False)
    return out
