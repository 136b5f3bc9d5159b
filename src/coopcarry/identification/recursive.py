r"""Recursive least-squares estimators with MATLAB ``rarx`` semantics.

All variants share the prediction error and parameter step (Ljung, *System Identification*,
2nd ed., ch. 11; MATLAB System Identification Toolbox ``rarx`` / ``recursiveARX``):

.. math::

    \varepsilon(t) = y(t) - \varphi^T(t)\,\hat\theta(t-1), \qquad
    \hat\theta(t) = \hat\theta(t-1) + K(t)\,\varepsilon(t)

and differ in the gain :math:`K`:

=====  ==========================  ===========================================================
key    class                       gain and covariance update
=====  ==========================  ===========================================================
``ff`` :class:`ForgettingFactor`   :math:`K = P\varphi/(\lambda + \varphi^T P\varphi)`,
                                   :math:`P \leftarrow (P - K\varphi^T P)/\lambda`
``kf`` :class:`KalmanFilter`       :math:`K = P\varphi/(1 + \varphi^T P\varphi)`,
                                   :math:`P \leftarrow P - K\varphi^T P + R_1`,
                                   :math:`R_1 = \text{drift}\cdot I`, :math:`R_2 = 1`
``ng`` :class:`NormalisedGradient` :math:`K = \gamma\varphi/(\epsilon + \varphi^T\varphi)`,
                                   :math:`\epsilon` = machine epsilon
``ug`` :class:`UnnormalisedGradient` :math:`K = \gamma\varphi`
=====  ==========================  ===========================================================

Defaults :math:`\hat\theta(0) = 0` (``rarx`` uses machine epsilon) and :math:`P(0) = 10^4 I`.
A sample whose regressor or target is not finite leaves the state unchanged.

The three-parameter case (the arm model) runs on plain Python floats, with :math:`P` kept
symmetric by storing its upper triangle; other sizes use small NumPy operations and
re-symmetrise :math:`P` after each step. Both matter for ``ff``: in the textbook form the
antisymmetric part of the round-off in :math:`P` is multiplied by :math:`1/\lambda` every
sample (measured: 1e-11 to 1e-2 over 1000 samples at λ = 0.98), so an unsymmetrised
implementation drifts away from the exact recursion on long records.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import ClassVar

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .errors import IdentificationError

FloatArray = NDArray[np.float64]

_EPS = float(np.finfo(float).eps)


@dataclass(frozen=True, eq=False)
class RecursiveResult:
    r"""History of a recursive estimator over a batch of samples.

    Attributes:
        estimator: Registry key of the estimator (``"ff"``, ``"kf"``, ``"ng"``, ``"ug"``).
        theta: Estimate after each sample, shape ``(N, n)``; a skipped (NaN) row repeats the
            previous estimate.
        trace_p: :math:`\operatorname{tr} P` after each sample, shape ``(N,)``; NaN for the
            gradient variants, which have no :math:`P`.
        cond_info: 2-norm condition number of the data information matrix
            :math:`R(t) = \sum_{s \le t} \lambda^{t-s}\varphi(s)\varphi^T(s)` over the valid
            rows so far, shape ``(N,)``; :math:`\lambda` is the forgetting factor for ``ff``
            and 1 for the other variants. The prior :math:`P(0)^{-1}` is not included.
            ``inf`` while :math:`R` is singular (fewer than ``n`` independent rows) or its
            smallest eigenvalue is lost in rounding (condition numbers beyond ~1e15 are not
            resolved). Raw units: for the physical regressor it mixes [m/s²], [m/s], [m].
            NaN if ``run(..., conditioning=False)``.
        cond_info_scaled: The same for :math:`D^{-1} R D^{-1}`, :math:`D = \sqrt{\operatorname
            {diag} R}` (unit-free, equal to column scaling of the regressor).
        valid: Rows that were used, shape ``(N,)``.
    """

    estimator: str
    theta: FloatArray
    trace_p: FloatArray
    cond_info: FloatArray
    cond_info_scaled: FloatArray
    valid: NDArray[np.bool_]


class RecursiveEstimator:
    """Base class: state, input checks, the batch loop and the conditioning history.

    Subclasses implement ``_step3`` (three parameters, floats) and ``_stepn`` (NumPy).

    Args:
        theta0: Initial estimate, shape ``(n,)``; default zeros with ``n = 3``.
        p0: Initial covariance: a scalar ``p`` for ``p * I`` or a symmetric ``(n, n)`` matrix.
            Unused by the gradient variants.
    """

    name: ClassVar[str] = ""
    has_covariance: ClassVar[bool] = True

    def __init__(self, *, theta0: ArrayLike | None = None, p0: ArrayLike = 1e4) -> None:
        th = np.zeros(3) if theta0 is None else np.array(theta0, dtype=float)
        if th.ndim != 1 or th.size < 1 or not np.isfinite(th).all():
            raise IdentificationError(f"theta0 must be a finite 1-D array, got {theta0!r}")
        n = th.size
        p = np.asarray(p0, dtype=float)
        if p.ndim == 0:
            p = float(p) * np.eye(n)
        if p.shape != (n, n) or not np.isfinite(p).all():
            raise IdentificationError(f"p0 must be a scalar or a finite ({n}, {n}) matrix")
        if not np.allclose(p, p.T, rtol=1e-12, atol=0.0):
            raise IdentificationError("p0 must be symmetric")
        self.n_params = n
        self._theta0 = th.copy()
        self._p0 = 0.5 * (p + p.T)
        self.reset()

    # -- state ------------------------------------------------------------------------------
    def reset(self) -> None:
        """Return to the initial estimate and covariance."""
        self._th: tuple[float, ...] = tuple(float(v) for v in self._theta0)
        p = self._p0
        self._p: tuple[float, ...] = (
            (p[0, 0], p[0, 1], p[0, 2], p[1, 1], p[1, 2], p[2, 2]) if self.n_params == 3 else ()
        )
        self._pm = p.copy()
        self._thv = self._theta0.copy()

    @property
    def theta(self) -> FloatArray:
        """Current estimate, shape ``(n,)`` (a copy)."""
        return np.array(self._th) if self.n_params == 3 else self._thv.copy()

    @property
    def P(self) -> FloatArray | None:
        """Current covariance, shape ``(n, n)`` (a copy); ``None`` for gradient variants."""
        if not self.has_covariance:
            return None
        if self.n_params != 3:
            return self._pm.copy()
        p00, p01, p02, p11, p12, p22 = self._p
        return np.array([[p00, p01, p02], [p01, p11, p12], [p02, p12, p22]])

    @property
    def info_forgetting(self) -> float:
        """Forgetting factor of the information matrix reported in ``cond_info``."""
        return 1.0

    def _trace(self) -> float:
        if not self.has_covariance:
            return math.nan
        if self.n_params == 3:
            return self._p[0] + self._p[3] + self._p[5]
        return float(np.trace(self._pm))

    # -- steps (overridden) -----------------------------------------------------------------
    def _step3(self, f0: float, f1: float, f2: float, y: float) -> None:
        raise NotImplementedError

    def _stepn(self, phi: FloatArray, y: float) -> None:
        raise NotImplementedError

    # -- public API -------------------------------------------------------------------------
    def update(self, phi: Sequence[float] | FloatArray, y: float) -> FloatArray:
        """Process one sample.

        Args:
            phi: Regressor, shape ``(n,)``.
            y: Target [N].

        Returns:
            The estimate after the sample, shape ``(n,)``; unchanged if ``phi`` or ``y`` is
            not finite.
        """
        if self.n_params == 3:
            f0, f1, f2 = (float(v) for v in phi)
            y = float(y)
            if math.isfinite(f0 + f1 + f2 + y):
                self._step3(f0, f1, f2, y)
            return np.array(self._th)
        ph = np.asarray(phi, dtype=float)
        if ph.shape != (self.n_params,):
            raise IdentificationError(f"phi must have shape ({self.n_params},), got {ph.shape}")
        if np.isfinite(ph).all() and math.isfinite(y):
            self._stepn(ph, float(y))
        return self._thv.copy()

    def run(self, phi: ArrayLike, y: ArrayLike, *, conditioning: bool = True) -> RecursiveResult:
        """Process a batch of samples from the current state, as ``update`` would in a loop.

        The loop calls the same step as :meth:`update`, without re-checking and copying the
        estimate on every sample.

        Args:
            phi: Regressor matrix, shape ``(N, n)``; NaN rows are skipped.
            y: Targets, shape ``(N,)`` [N].
            conditioning: Compute ``cond_info`` (vectorised after the loop).

        Returns:
            The estimate history and conditioning.
        """
        Phi = np.asarray(phi, dtype=float)
        Y = np.asarray(y, dtype=float)
        n = self.n_params
        if Phi.ndim != 2 or Phi.shape[1] != n or Y.shape != (Phi.shape[0],):
            raise IdentificationError(
                f"phi must have shape (N, {n}) and y shape (N,), got {Phi.shape} and {Y.shape}"
            )
        valid = np.isfinite(Phi).all(axis=1) & np.isfinite(Y)
        hist: list[tuple[float, ...]] = []
        trace: list[float] = []
        append_h, append_t, tr = hist.append, trace.append, self._trace
        if n == 3:
            step = self._step3
            for (f0, f1, f2), yk, ok in zip(Phi.tolist(), Y.tolist(), valid.tolist(), strict=True):
                if ok:
                    step(f0, f1, f2, yk)
                append_h(self._th)
                append_t(tr())
            theta = np.array(hist, dtype=float).reshape(-1, 3)
        else:
            theta = np.empty_like(Phi)
            for i in range(Phi.shape[0]):
                if valid[i]:
                    self._stepn(Phi[i], float(Y[i]))
                theta[i] = self._thv
                append_t(tr())
        cond = np.full(Y.shape, np.nan)
        cond_s = np.full(Y.shape, np.nan)
        if conditioning:
            cond, cond_s = running_condition(Phi, valid, forgetting=self.info_forgetting)
        return RecursiveResult(self.name, theta, np.array(trace, dtype=float), cond, cond_s, valid)


def running_condition(
    phi: FloatArray, valid: NDArray[np.bool_], *, forgetting: float = 1.0
) -> tuple[FloatArray, FloatArray]:
    r"""Condition numbers of the running information matrix, raw and scaled.

    :math:`R(t) = \lambda R(t-1) + \varphi\varphi^T` over the valid rows (invalid rows
    leave :math:`R` unchanged). See :attr:`RecursiveResult.cond_info`.

    Args:
        phi: Regressor matrix, shape ``(N, n)``.
        valid: Rows to use, shape ``(N,)``.
        forgetting: :math:`\lambda` in (0, 1].

    Returns:
        ``(cond, cond_scaled)``, each shape ``(N,)``.
    """
    N = phi.shape[0]
    cond = np.full(N, np.inf)
    cond_s = np.full(N, np.inf)
    idx = np.flatnonzero(valid)
    if idx.size == 0:
        return cond, cond_s
    pv = phi[idx]
    outer = pv[:, :, None] * pv[:, None, :]
    if forgetting == 1.0:
        R = np.cumsum(outer, axis=0)
    else:
        import scipy.signal  # where used, as in regressor.py (its import costs 2 s)

        R = scipy.signal.lfilter([1.0], [1.0, -forgetting], outer, axis=0)
    d = np.sqrt(np.einsum("kii->ki", R))
    with np.errstate(divide="ignore", invalid="ignore"):
        Rs = R / (d[:, :, None] * d[:, None, :])
        for out, mat in ((cond, R), (cond_s, Rs)):
            ok = np.isfinite(mat).all(axis=(1, 2))
            c = np.full(idx.size, np.inf)
            ev = np.linalg.eigvalsh(mat[ok])
            c[ok] = np.where(ev[:, 0] > 0.0, ev[:, -1] / ev[:, 0], np.inf)
            # Forward-fill over skipped rows: the matrix does not change there.
            pos = np.searchsorted(idx, np.arange(N), side="right") - 1
            out[pos >= 0] = c[pos[pos >= 0]]
    return cond, cond_s


class ForgettingFactor(RecursiveEstimator):
    r"""RLS with exponential forgetting (``rarx(..., 'ff', lam)``).

    :math:`K = P\varphi/(\lambda + \varphi^T P\varphi)`, :math:`P \leftarrow (P - K\varphi^T P)
    /\lambda`. Memory ≈ :math:`1/(1-\lambda)` samples (50 ms at 1 kHz for 0.98).

    Args:
        lam: Forgetting factor :math:`\lambda` in (0, 1].
        theta0: Initial estimate, shape ``(n,)``; default zeros (``n = 3``).
        p0: Initial covariance (scalar times identity, or matrix); default 1e4.
    """

    name = "ff"

    def __init__(
        self, lam: float = 0.98, *, theta0: ArrayLike | None = None, p0: ArrayLike = 1e4
    ) -> None:
        if not 0.0 < lam <= 1.0:
            raise IdentificationError(f"lam must be in (0, 1], got {lam}")
        self.lam = float(lam)
        super().__init__(theta0=theta0, p0=p0)

    @property
    def info_forgetting(self) -> float:
        return self.lam

    def _step3(self, f0: float, f1: float, f2: float, y: float) -> None:
        p00, p01, p02, p11, p12, p22 = self._p
        v0 = p00 * f0 + p01 * f1 + p02 * f2
        v1 = p01 * f0 + p11 * f1 + p12 * f2
        v2 = p02 * f0 + p12 * f1 + p22 * f2
        lam = self.lam
        den = lam + f0 * v0 + f1 * v1 + f2 * v2
        k0, k1, k2 = v0 / den, v1 / den, v2 / den
        t0, t1, t2 = self._th
        e = y - (f0 * t0 + f1 * t1 + f2 * t2)
        self._th = (t0 + k0 * e, t1 + k1 * e, t2 + k2 * e)
        il = 1.0 / lam
        self._p = (
            (p00 - k0 * v0) * il,
            (p01 - k0 * v1) * il,
            (p02 - k0 * v2) * il,
            (p11 - k1 * v1) * il,
            (p12 - k1 * v2) * il,
            (p22 - k2 * v2) * il,
        )

    def _stepn(self, phi: FloatArray, y: float) -> None:
        v = self._pm @ phi
        K = v / (self.lam + phi @ v)
        self._thv += K * (y - phi @ self._thv)
        P = (self._pm - np.outer(K, v)) / self.lam
        # Re-symmetrise: the antisymmetric part of the round-off grows like lam**-t otherwise.
        self._pm = 0.5 * (P + P.T)


class KalmanFilter(RecursiveEstimator):
    r"""Kalman filter for a random-walk parameter (``rarx(..., 'kf', R1)``).

    :math:`K = P\varphi/(1 + \varphi^T P\varphi)`, :math:`P \leftarrow P - K\varphi^T P + R_1`,
    :math:`R_1 = \text{drift}\cdot I`, measurement noise variance :math:`R_2 = 1`.

    Args:
        drift: Parameter random-walk variance per sample (units of :math:`\theta^2`,
            relative to a unit noise variance of ``y``); the default 1e-2 is arbitrary.
        theta0: Initial estimate, shape ``(n,)``; default zeros (``n = 3``).
        p0: Initial covariance (scalar times identity, or matrix); default 1e4.
    """

    name = "kf"

    def __init__(
        self, drift: float = 1e-2, *, theta0: ArrayLike | None = None, p0: ArrayLike = 1e4
    ) -> None:
        if not drift >= 0.0:
            raise IdentificationError(f"drift must be >= 0, got {drift}")
        self.drift = float(drift)
        super().__init__(theta0=theta0, p0=p0)

    def _step3(self, f0: float, f1: float, f2: float, y: float) -> None:
        p00, p01, p02, p11, p12, p22 = self._p
        v0 = p00 * f0 + p01 * f1 + p02 * f2
        v1 = p01 * f0 + p11 * f1 + p12 * f2
        v2 = p02 * f0 + p12 * f1 + p22 * f2
        den = 1.0 + f0 * v0 + f1 * v1 + f2 * v2
        k0, k1, k2 = v0 / den, v1 / den, v2 / den
        t0, t1, t2 = self._th
        e = y - (f0 * t0 + f1 * t1 + f2 * t2)
        self._th = (t0 + k0 * e, t1 + k1 * e, t2 + k2 * e)
        r = self.drift
        self._p = (
            p00 - k0 * v0 + r,
            p01 - k0 * v1,
            p02 - k0 * v2,
            p11 - k1 * v1 + r,
            p12 - k1 * v2,
            p22 - k2 * v2 + r,
        )

    def _stepn(self, phi: FloatArray, y: float) -> None:
        v = self._pm @ phi
        K = v / (1.0 + phi @ v)
        self._thv += K * (y - phi @ self._thv)
        P = self._pm - np.outer(K, v) + self.drift * np.eye(self.n_params)
        self._pm = 0.5 * (P + P.T)


class NormalisedGradient(RecursiveEstimator):
    r"""Normalised gradient (``rarx(..., 'ng', gamma)``): :math:`K = \gamma\varphi/(\epsilon +
    \varphi^T\varphi)`.

    Args:
        gain: Adaptation gain :math:`\gamma` (stable for 0 < γ < 2); default 0.5.
        theta0: Initial estimate, shape ``(n,)``; default zeros (``n = 3``).
        p0: Accepted for a uniform signature; unused.
    """

    name = "ng"
    has_covariance = False

    def __init__(
        self, gain: float = 0.5, *, theta0: ArrayLike | None = None, p0: ArrayLike = 1e4
    ) -> None:
        if not gain > 0.0:
            raise IdentificationError(f"gain must be > 0, got {gain}")
        self.gain = float(gain)
        super().__init__(theta0=theta0, p0=p0)

    def _step3(self, f0: float, f1: float, f2: float, y: float) -> None:
        t0, t1, t2 = self._th
        g = self.gain * (y - (f0 * t0 + f1 * t1 + f2 * t2)) / (_EPS + f0 * f0 + f1 * f1 + f2 * f2)
        self._th = (t0 + g * f0, t1 + g * f1, t2 + g * f2)

    def _stepn(self, phi: FloatArray, y: float) -> None:
        self._thv += self.gain * phi * (y - phi @ self._thv) / (_EPS + phi @ phi)


class UnnormalisedGradient(RecursiveEstimator):
    r"""Unnormalised gradient (``rarx(..., 'ug', gamma)``): :math:`K = \gamma\varphi`.

    Stable only for :math:`\gamma\,\varphi^T\varphi < 2`: the gain depends on the regressor's
    units.

    Args:
        gain: Adaptation gain :math:`\gamma` [1/(unit of φ)²]; default 1e-2 (arbitrary).
        theta0: Initial estimate, shape ``(n,)``; default zeros (``n = 3``).
        p0: Accepted for a uniform signature; unused.
    """

    name = "ug"
    has_covariance = False

    def __init__(
        self, gain: float = 1e-2, *, theta0: ArrayLike | None = None, p0: ArrayLike = 1e4
    ) -> None:
        if not gain > 0.0:
            raise IdentificationError(f"gain must be > 0, got {gain}")
        self.gain = float(gain)
        super().__init__(theta0=theta0, p0=p0)

    def _step3(self, f0: float, f1: float, f2: float, y: float) -> None:
        t0, t1, t2 = self._th
        g = self.gain * (y - (f0 * t0 + f1 * t1 + f2 * t2))
        self._th = (t0 + g * f0, t1 + g * f1, t2 + g * f2)

    def _stepn(self, phi: FloatArray, y: float) -> None:
        self._thv += self.gain * phi * (y - phi @ self._thv)


#: Registry of the recursive variants by ``rarx`` method key.
ESTIMATORS: dict[str, type[RecursiveEstimator]] = {
    "ff": ForgettingFactor,
    "kf": KalmanFilter,
    "ng": NormalisedGradient,
    "ug": UnnormalisedGradient,
}


def make_estimator(name: str, *args: float, **kwargs: object) -> RecursiveEstimator:
    """Construct a registered estimator by key.

    Args:
        name: One of ``ESTIMATORS`` (``"ff"``, ``"kf"``, ``"ng"``, ``"ug"``).
        *args: The variant's tuning argument (λ, drift or γ).
        **kwargs: ``theta0``, ``p0``.

    Raises:
        IdentificationError: For an unknown name (the message lists the valid ones).
    """
    try:
        cls = ESTIMATORS[name]
    except KeyError:
        raise IdentificationError(
            f"unknown estimator {name!r}; valid: {', '.join(sorted(ESTIMATORS))}"
        ) from None
    return cls(*args, **kwargs)  # type: ignore[arg-type]
