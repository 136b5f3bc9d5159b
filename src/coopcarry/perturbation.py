"""Small zero-mean perturbations added to the leading robot's trajectory (Experiment 1).

Scaled minimum-jerk trials are collinear with each other early in the movement, so damping and
stiffness are not identifiable there from leader trajectories alone; human-impedance labs add a
small random perturbation on top of the movement.  Two kinds, both seeded by the caller:

* ``multisine``: ``n_components`` sines at frequencies drawn uniformly in ``band_hz`` with
  random phases (a random-phase multisine);
* ``prbs``: a pseudo-random binary sequence switching at ``band_hz[1]``, smoothed by a
  critically damped second-order filter at ``band_hz[1]`` so the servo can follow it.

Both are scaled to the requested RMS ``rms_m`` over the perturbed window and faded in and out
with 0.25 s raised-cosine ramps, so set-points stay continuous.
"""

from __future__ import annotations

import numpy as np

FADE_S = 0.25
"""Length of the raised-cosine fade-in and fade-out [s]."""


def _fade(t: np.ndarray, t0: float, t1: float) -> np.ndarray:
    w = np.zeros_like(t)
    inside = (t >= t0) & (t <= t1)
    w[inside] = 1.0
    up = inside & (t < t0 + FADE_S)
    down = inside & (t > t1 - FADE_S)
    w[up] = 0.5 - 0.5 * np.cos(np.pi * (t[up] - t0) / FADE_S)
    w[down] = np.minimum(w[down], 0.5 - 0.5 * np.cos(np.pi * (t1 - t[down]) / FADE_S))
    return w


def perturbation(
    time_s: np.ndarray,
    *,
    kind: str,
    rms_m: float,
    band_hz: tuple[float, float],
    n_components: int,
    window_s: tuple[float, float],
    rng: np.random.Generator,
) -> tuple[np.ndarray, np.ndarray]:
    """Position [m] and velocity [m/s] of a perturbation sampled at ``time_s`` (uniform).

    Args:
        time_s: Uniform sample times [s], shape ``(n,)``.
        kind: ``"none"``, ``"multisine"`` or ``"prbs"``.
        rms_m: RMS amplitude over the window (before fading) [m].
        band_hz: ``(low, high)`` frequency band [Hz].
        n_components: Number of sines (multisine only).
        window_s: ``(start, end)`` of the perturbed interval [s].
        rng: Generator derived from the scenario seed.
    """
    t = np.asarray(time_s, dtype=float)
    if kind == "none" or rms_m == 0.0:
        return np.zeros_like(t), np.zeros_like(t)
    lo, hi = band_hz
    dt = float(t[1] - t[0])
    if kind == "multisine":
        freqs = rng.uniform(lo, hi, n_components)
        phases = rng.uniform(0.0, 2 * np.pi, n_components)
        arg = 2 * np.pi * freqs[:, None] * t[None, :] + phases[:, None]
        raw = np.sin(arg).sum(axis=0)
    elif kind == "prbs":
        from scipy import signal  # only here: importing it costs 1.4-2 s of a run's start-up

        hold = max(1, round(1.0 / (hi * dt)))
        levels = rng.choice([-1.0, 1.0], size=t.size // hold + 1)
        steps = np.repeat(levels, hold)[: t.size]
        wn = 2 * np.pi * hi
        b, a = signal.cont2discrete(([wn**2], [1.0, 2 * wn, wn**2]), dt, method="bilinear")[:2]
        raw = signal.lfilter(np.ravel(b), a, steps)
        raw -= raw[(t >= window_s[0]) & (t <= window_s[1])].mean()
    else:
        raise ValueError(f"unknown perturbation kind {kind!r}; valid: none, multisine, prbs")
    inside = (t >= window_s[0]) & (t <= window_s[1])
    scale = rms_m / np.sqrt(np.mean(raw[inside] ** 2))
    x = scale * raw * _fade(t, *window_s)
    v = np.gradient(x, dt)
    return x, v
