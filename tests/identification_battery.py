"""Outside data for the identification defaults: an arm the testbed did not simulate.

A generator written for the tests only, sharing no code with :mod:`coopcarry.identification`
or the simulator. A position-controlled handle moves along a minimum-jerk movement plus an
identification perturbation that runs through the whole record (before, during and after the
movement); an arm holds it. The arm has a constant mass and a damping and stiffness that step
from their rest values to their peaks at the movement's onset and decay back with one time
constant (the shape the paper reports):

    c(u) = c_r + (c_p - c_r) exp(-u / tau) for u >= 0, c_r before the onset (k likewise),

with the spring relaxed at the start position. The sensor is *rigid* (it reads
f = m x'' + c x' + k x from the handle's analytic kinematics) or *compliant* (it sees the arm
through a spring-damper grip; the arm's own motion is integrated by fourth-order Runge-Kutta
at 0.1 ms). Then the samples are taken at 1 or 2 kHz with Gaussian force noise and an encoder
quantisation; the force channel may be skewed by whole samples.

A family varies one property around :data:`BASE`; each has 18 trials (3 amplitudes x 6
durations, one movement each, the onset at a random time in the family's range).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
import scipy.linalg

from coopcarry.identification import Trial

from .analytic import min_jerk

AMPLITUDES_M = (0.1, 0.15, 0.2)
DURATIONS_S = (0.5, 0.6, 0.7, 0.8, 1.0, 1.2)
SCORE_WINDOW_S = (0.02, 0.4)


@dataclass(frozen=True)
class Arm:
    """The arm's truth: mass [kg], peak damping [N s/m] and stiffness [N/m], their rest values
    as a fraction of the peak, and the decay time constant [s]."""

    mass_kg: float = 1.0
    damping_peak_nspm: float = 80.0
    stiffness_peak_npm: float = 400.0
    rest_fraction: float = 0.1
    tau_s: float = 0.08

    def damping(self, u: np.ndarray) -> np.ndarray:
        """c at times ``u`` since onset [N s/m]."""
        rest = self.rest_fraction * self.damping_peak_nspm
        e = np.where(u >= 0.0, np.exp(-np.maximum(u, 0.0) / self.tau_s), 0.0)
        return rest + np.where(u >= 0.0, self.damping_peak_nspm - rest, 0.0) * e

    def stiffness(self, u: np.ndarray) -> np.ndarray:
        """k at times ``u`` since onset [N/m]."""
        rest = self.rest_fraction * self.stiffness_peak_npm
        e = np.where(u >= 0.0, np.exp(-np.maximum(u, 0.0) / self.tau_s), 0.0)
        return rest + np.where(u >= 0.0, self.stiffness_peak_npm - rest, 0.0) * e


@dataclass(frozen=True)
class Case:
    """One family's conditions (see the module docstring)."""

    arm: Arm = Arm()
    sensor: str = "rigid"  # or "compliant"
    grip_stiffness_npm: float = 8000.0
    grip_damping_ratio: float = 0.2
    perturbation: str = "multisine"  # or "prbs"
    band_hz: tuple[float, float] = (2.0, 20.0)
    perturbation_rms_m: float = 0.5e-3
    onset_range_s: tuple[float, float] = (0.3, 0.6)
    rate_hz: float = 1000.0
    force_noise_n: float = 0.05
    encoder_m: float = 1e-6
    skew_samples: int = 0  # the force channel late by this many samples


BASE = Case()

#: Each family varies one property of :data:`BASE` within the ranges the battery covers.
FAMILIES: dict[str, Case] = {
    "base": BASE,
    "light arm (m 0.3 kg)": replace(BASE, arm=replace(BASE.arm, mass_kg=0.3)),
    "heavy arm (m 2 kg)": replace(BASE, arm=replace(BASE.arm, mass_kg=2.0)),
    "fast decay (tau 0.03 s)": replace(BASE, arm=replace(BASE.arm, tau_s=0.03)),
    "slow decay (tau 0.2 s)": replace(BASE, arm=replace(BASE.arm, tau_s=0.2)),
    "low damping (c 30)": replace(BASE, arm=replace(BASE.arm, damping_peak_nspm=30.0)),
    "high damping (c 150)": replace(BASE, arm=replace(BASE.arm, damping_peak_nspm=150.0)),
    "low stiffness (k 100)": replace(BASE, arm=replace(BASE.arm, stiffness_peak_npm=100.0)),
    "high stiffness (k 800)": replace(BASE, arm=replace(BASE.arm, stiffness_peak_npm=800.0)),
    "compliant sensor": replace(BASE, sensor="compliant"),
    "band 5-40 Hz": replace(BASE, band_hz=(5.0, 40.0)),
    "PRBS": replace(BASE, perturbation="prbs"),
    "early onsets (0.1-0.2 s)": replace(BASE, onset_range_s=(0.1, 0.2)),
    "late onsets (0.8-1 s)": replace(BASE, onset_range_s=(0.8, 1.0)),
    "2 kHz": replace(BASE, rate_hz=2000.0),
}


@dataclass(frozen=True)
class Record:
    """One generated trial and its truth."""

    trial: Trial
    onset_s: float


class _Multisine:
    """Sum of 8 sines at random frequencies in the band, random phases, given RMS."""

    def __init__(self, rng: np.random.Generator, band_hz: tuple[float, float], rms_m: float):
        self.w = 2 * np.pi * rng.uniform(*band_hz, 8)
        self.phase = rng.uniform(0.0, 2 * np.pi, 8)
        self.amp = rms_m * np.sqrt(2.0 / 8)

    def __call__(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        arg = np.multiply.outer(t, self.w) + self.phase
        return (
            self.amp * np.sin(arg).sum(-1),
            self.amp * (self.w * np.cos(arg)).sum(-1),
            -self.amp * (self.w**2 * np.sin(arg)).sum(-1),
        )


class _Prbs:
    """A random binary sequence (clock 1 / (1.1 f_hi)) through a position servo of two
    cascaded second-order sections (natural frequency 1.5 f_hi, damping ratio 0.7, so the
    acceleration is continuous and the sampled force barely aliases), discretised exactly
    (zero-order hold) on a 10 kHz grid; values between grid points are linearly interpolated."""

    def __init__(self, rng: np.random.Generator, band_hz: tuple[float, float], rms_m: float,
                 length_s: float):  # fmt: skip
        dt = 1e-4
        n = round(length_s / dt) + 2
        clock = max(1, round(1.0 / (1.1 * band_hz[1]) / dt))
        bits = rng.choice([-1.0, 1.0], size=n // clock + 1)
        u = np.repeat(bits, clock)[:n]
        w2, d = (2 * np.pi * 1.5 * band_hz[1]) ** 2, 2 * 0.7 * 2 * np.pi * 1.5 * band_hz[1]
        # state [p1, v1, p2, v2]: p1'' = w2 (u - p1) - d v1, p2'' = w2 (p1 - p2) - d v2
        A = np.array([[0, 1, 0, 0], [-w2, -d, 0, 0], [0, 0, 0, 1], [w2, 0, -w2, -d]], float)
        B = np.array([0.0, w2, 0.0, 0.0])
        M = scipy.linalg.expm(np.block([[A, B[:, None]], [np.zeros((1, 5))]]) * dt)
        Ad, Bd = M[:4, :4], M[:4, 4]
        state = np.zeros((n, 4))
        for i in range(1, n):
            state[i] = Ad @ state[i - 1] + Bd * u[i - 1]
        acc = state @ A[3]
        scale = rms_m / state[:, 2].std()
        self.t = np.arange(n) * dt
        self.p, self.v, self.a = state[:, 2] * scale, state[:, 3] * scale, acc * scale

    def __call__(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return tuple(np.interp(t, self.t, s) for s in (self.p, self.v, self.a))  # type: ignore[return-value]


def _handle(case: Case, rng: np.random.Generator, amplitude: float, duration: float,
            onset: float, length_s: float):  # fmt: skip
    if case.perturbation == "multisine":
        pert = _Multisine(rng, case.band_hz, case.perturbation_rms_m)
    else:
        pert = _Prbs(rng, case.band_hz, case.perturbation_rms_m, length_s)

    def kinematics(t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        x, v, a = min_jerk(t - onset, amplitude, duration)
        p, pv, pa = pert(t)
        return x + p, v + pv, a + pa

    return kinematics


def _compliant_force(case: Case, kinematics, onset: float, t: np.ndarray) -> np.ndarray:
    """The force through a spring-damper grip on an arm whose own motion is integrated by
    classical fourth-order Runge-Kutta at 0.1 ms (ten or more steps per sample; the step at the
    onset falls inside one step, an error of one step's worth of impedance)."""
    arm = case.arm
    kg = case.grip_stiffness_npm
    cg = 2 * case.grip_damping_ratio * np.sqrt(kg * arm.mass_kg)
    h = 1e-4
    sub = round((t[1] - t[0]) / h)
    n = (t.size - 1) * sub + 1
    tt = t[0] + np.arange(n) * h
    xf, vf, _ = kinematics(tt)
    xm, vm, _ = kinematics(tt + 0.5 * h)
    cf, kf = arm.damping(tt - onset), arm.stiffness(tt - onset)
    cm, km = arm.damping(tt + 0.5 * h - onset), arm.stiffness(tt + 0.5 * h - onset)

    def acc(x: float, v: float, xh_: float, vh_: float, c: float, k: float) -> float:
        return (kg * (xh_ - x) + cg * (vh_ - v) - c * v - k * x) / arm.mass_kg

    k_rest = float(arm.stiffness(np.array(-1.0)))
    x, v = float(xf[0]) * kg / (kg + k_rest), float(vf[0])
    xa, va = np.empty(n), np.empty(n)
    for i in range(n):
        xa[i], va[i] = x, v
        if i == n - 1:
            break
        a1 = acc(x, v, xf[i], vf[i], cf[i], kf[i])
        x2, v2 = x + 0.5 * h * v, v + 0.5 * h * a1
        a2 = acc(x2, v2, xm[i], vm[i], cm[i], km[i])
        x3, v3 = x + 0.5 * h * v2, v + 0.5 * h * a2
        a3 = acc(x3, v3, xm[i], vm[i], cm[i], km[i])
        x4, v4 = x + h * v3, v + h * a3
        a4 = acc(x4, v4, xf[i + 1], vf[i + 1], cf[i + 1], kf[i + 1])
        x += h / 6 * (v + 2 * v2 + 2 * v3 + v4)
        v += h / 6 * (a1 + 2 * a2 + 2 * a3 + a4)
    xa, va = xa[::sub], va[::sub]
    return kg * (xf[::sub] - xa) + cg * (vf[::sub] - va)


def generate(case: Case, seed: int) -> list[Record]:
    """The 18 trials of a family (see the module docstring)."""
    rng = np.random.default_rng(seed)
    T = 1.0 / case.rate_hz
    out = []
    for amplitude in AMPLITUDES_M:
        for duration in DURATIONS_S:
            onset = float(rng.uniform(*case.onset_range_s))
            length = onset + duration + 0.7
            t = np.arange(round(length / T) + 1) * T
            kinematics = _handle(case, rng, amplitude, duration, onset, length + 0.01)
            tf = t - case.skew_samples * T  # the force channel samples late
            if case.sensor == "rigid":
                x, v, a = kinematics(tf)
                u = tf - onset
                f = case.arm.mass_kg * a + case.arm.damping(u) * v + case.arm.stiffness(u) * x
            else:
                f = _compliant_force(case, kinematics, onset, tf)
            f = f + case.force_noise_n * rng.standard_normal(t.size)
            x, _, _ = kinematics(t)
            offset = rng.uniform(-0.05, 0.05)
            xq = np.round((x + offset) / case.encoder_m) * case.encoder_m
            out.append(Record(Trial(t, xq, f), onset))
    return out


def relative_errors(case: Case, grid_s: np.ndarray, m: np.ndarray, c: np.ndarray,
                    k: np.ndarray) -> tuple[float, float, float]:  # fmt: skip
    """RMS errors over :data:`SCORE_WINDOW_S` of estimates on times since onset: m relative to
    the mass, c and k relative to their peaks."""
    sel = (grid_s >= SCORE_WINDOW_S[0] - 1e-9) & (grid_s <= SCORE_WINDOW_S[1] + 1e-9)
    arm = case.arm
    u = grid_s[sel]
    em = np.sqrt(np.mean((m[sel] - arm.mass_kg) ** 2)) / arm.mass_kg
    ec = np.sqrt(np.mean((c[sel] - arm.damping(u)) ** 2)) / arm.damping_peak_nspm
    ek = np.sqrt(np.mean((k[sel] - arm.stiffness(u)) ** 2)) / arm.stiffness_peak_npm
    return float(em), float(ec), float(ek)


def identify(case: Case, seed: int = 1):  # type: ignore[no-untyped-def]
    """The ensemble with default settings on a family: (estimate, (m, c, k) errors, true
    onsets). A module-level function, so a process pool can run families side by side."""
    from coopcarry.identification.pipeline import identify_ensemble

    recs = generate(case, seed)
    est = identify_ensemble([r.trial for r in recs])
    ens = est.fit.ensemble
    err = relative_errors(case, ens.time_since_onset_s, ens.mass_kg, ens.damping_nspm,
                          ens.stiffness_npm)  # fmt: skip
    return est, err, np.array([r.onset_s for r in recs])
