r"""A constant time skew between the force and the position channel, estimated from the data.

Force and position often come from different acquisition boards or sensors, each with its own
delay, so sample :math:`i` of the force may belong to the instant of sample :math:`i - s` of
the position. A skew of :math:`s` samples adds :math:`sT` times the force's derivative to what
the model must explain, :math:`f(t - sT) \approx f - sT(m\dddot x + c\ddot x + k\dot x)`: the
damping absorbs :math:`-skT` and the mass :math:`-scT`, biases that grow with the stiffness.

:func:`~coopcarry.identification.grip.estimate_grip` searches whole-sample skews together with
the grip's compliance (both make the force lag the handle's motion, so they must be told apart
together). Positive skew: the force channel is late (its sample :math:`i + s` belongs to
position sample :math:`i`). :func:`deskewed` applies a skew by trimming the channels' ends.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from .errors import IdentificationError
from .trials import Trial

FloatArray = NDArray[np.float64]


def deskewed(trial: Trial, skew_samples: int) -> Trial:
    """Pair position sample ``i`` with force sample ``i + skew_samples`` (ends trimmed; the
    times are the position's)."""
    s = int(skew_samples)
    n = trial.time_s.size
    if abs(s) >= n // 2:
        raise IdentificationError(f"skew of {s} samples is too long for a {n}-sample record")
    if s == 0:
        return trial
    if s > 0:
        return Trial(trial.time_s[: n - s], trial.position_m[: n - s], trial.force_n[s:])
    return Trial(trial.time_s[-s:], trial.position_m[-s:], trial.force_n[: n + s])
