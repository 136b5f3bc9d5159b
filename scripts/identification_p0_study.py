"""Why the paper's estimator returns m ≈ 0: initial covariance and encoder quantisation.

Exact, noise-free data of a constant arm (m = 1.6 kg, c = 20 N s/m, k = 300 N/m) moved 0.15 m
in 0.8 s (minimum jerk, the paper's protocol), at 1 kHz. First the paper's ARX regressor
(eqs. 10-11) with forgetting-factor RLS (λ = 0.98, θ0 = 0, as MATLAB's ``rarx``) for initial
covariances P0 = 1e2 ... 1e12 · I, reported as the mean over the movement (0.1-0.8 s after its
start), with and without a 1 mm RMS multisine of 2-15 Hz; then batch least squares on the
paper's and on the physical regressor with the position quantised to 0.1, 1 and 10 µm.

Usage::

    PYTHONPATH=src python scripts/identification_p0_study.py

Prints the two Markdown tables of docs/identification.md.
"""

from __future__ import annotations

import numpy as np

from coopcarry.identification import Trial
from coopcarry.identification.pipeline import identify_samples

M, C, K = 1.6, 20.0, 300.0
T = 1e-3


def record(quantum_m: float = 0.0, perturbation_rms_m: float = 0.0) -> Trial:
    rng = np.random.default_rng(0)
    t = np.arange(2500) * T
    u = np.clip((t - 0.5) / 0.8, 0.0, 1.0)
    inside = (t >= 0.5) & (t <= 1.3)
    x = 0.15 * (10 * u**3 - 15 * u**4 + 6 * u**5)
    v = np.where(inside, 0.15 / 0.8 * (30 * u**2 - 60 * u**3 + 30 * u**4), 0.0)
    a = np.where(inside, 0.15 / 0.8**2 * (60 * u - 180 * u**2 + 120 * u**3), 0.0)
    w = 2 * np.pi * rng.uniform(2.0, 15.0, 6)
    ph = rng.uniform(0.0, 2 * np.pi, 6)
    amp = perturbation_rms_m * np.sqrt(2.0 / 6)
    arg = np.outer(t, w) + ph
    x = x + amp * np.sin(arg).sum(1)
    v = v + amp * (w * np.cos(arg)).sum(1)
    a = a - amp * (w**2 * np.sin(arg)).sum(1)
    f = M * a + C * v + K * x
    if quantum_m > 0.0:
        x = np.round(x / quantum_m) * quantum_m
    return Trial(t, x, f)


def main() -> None:
    print("| P0 | m [kg] | c [N s/m] | k [N/m] | m, perturbed [kg] |")
    print("|---|---|---|---|---|")
    sel = slice(600, 1300)  # during the movement
    for p0 in (1e2, 1e4, 1e6, 1e8, 1e10, 1e12):
        out = []
        for rms in (0.0, 1e-3):
            est = identify_samples(record(perturbation_rms_m=rms), method="ff", regressor="paper",
                                   p0=p0, onset_s=0.5)  # fmt: skip
            out.append(np.nanmean(est.physical[sel], axis=0))
        (m, c, k), (mp, _, _) = out
        print(f"| 1e{np.log10(p0):.0f} | {m:.3g} | {c:.3g} | {k:.4g} | {mp:.3g} |")
    print()
    print("| encoder | regressor | m [kg] | c [N s/m] | k [N/m] |")
    print("|---|---|---|---|---|")
    for q in (0.0, 1e-7, 1e-6, 1e-5):
        tr = record(q)
        for reg, cut in (("paper", None), ("physical", 30.0)):
            est = identify_samples(tr, method="batch", regressor=reg, cutoff_hz=cut, onset_s=0.5)
            m, c, k = est.physical[-1]
            label = "exact" if q == 0 else f"{q * 1e6:g} µm"
            form = "paper (ARX)" if cut is None else f"physical, {cut:g} Hz"
            print(f"| {label} | {form} | {m:.3g} | {c:.3g} | {k:.4g} |")


if __name__ == "__main__":
    main()
