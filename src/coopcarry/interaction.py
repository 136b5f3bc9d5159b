"""How two partners share a carried object: internal force and load share (pure numpy).

The paper's carrying model (Rahman et al. 1999, eqs. 1-5) splits each partner's force into a
share of the object's inertial force and an internal force the two exert against each other:

.. math::

    m\\ddot x = f_1 + f_2, \\quad f_1 = \\alpha\\, m\\ddot x + f_i, \\quad
    f_2 = (1 - \\alpha)\\, m\\ddot x - f_i .

Two equations do not fix ``alpha`` and ``f_i`` at one instant, so we use the standard
decomposition of Groten et al. (2009, "Experimental analysis of dominance in haptic
collaboration", IEEE RO-MAN): the internal force is the part of the two forces that cancels,
nonzero only while they push against each other,

.. math::

    f_i = \\begin{cases} f_1 & \\operatorname{sign} f_1 \\ne \\operatorname{sign} f_2,\\
    |f_1| \\le |f_2| \\\\ -f_2 & \\operatorname{sign} f_1 \\ne \\operatorname{sign} f_2,\\
    |f_1| > |f_2| \\\\ 0 & \\text{otherwise,} \\end{cases}

so that ``f_1 - f_i`` and ``f_2 + f_i`` both act along the net force ``f_1 + f_2``.  The load
share of partner 1 over a window is the least-squares ``alpha`` of ``f_1 - f_i = alpha (f_1 +
f_2)``: 1 when partner 1 supplies all of the object's inertial force (the paper's requirement
that the robot must not lead), 0 when the other partner does.  Neither needs the object's mass.

The decomposition is per instant: while the net force and the internal force have the same
sign, the two partners do not oppose each other and nothing counts as internal.  So a constant
internal force held through a movement (the paper's model with ``alpha = 1`` and ``f_i``
constant) lowers the load share below 1, to 0.5 once ``|f_i|`` exceeds the peak inertial force,
instead of showing as internal force alone.
"""

from __future__ import annotations

import math

import numpy as np

from .trajectory import FloatArray


def internal_force(f1_n: FloatArray, f2_n: FloatArray) -> FloatArray:
    """Internal force ``f_i`` [N] of two forces on one object (same axis, same sign convention).

    Positive when partner 1 pulls (+) against partner 2, negative when it pushes against it.
    """
    f1 = np.asarray(f1_n, dtype=float)
    f2 = np.asarray(f2_n, dtype=float)
    opposed = f1 * f2 < 0.0
    return np.where(opposed, np.where(np.abs(f1) <= np.abs(f2), f1, -f2), 0.0)


def load_share(f1_n: FloatArray, f2_n: FloatArray) -> float:
    """Least-squares share ``alpha`` in [0, 1] of the net force that partner 1 supplies.

    NaN when the net force is zero throughout (nothing to share).
    """
    f1 = np.asarray(f1_n, dtype=float)
    net = f1 + np.asarray(f2_n, dtype=float)
    den = float(np.dot(net, net))
    if not den > 0.0:
        return math.nan
    return float(np.dot(f1 - internal_force(f1, f2_n), net)) / den
