"""Identification study: every method and regressor against the testbed's ground truth.

Simulates Experiment 1 (the robot leads, the passive follower arm of subject s2 follows) over
the paper's 3 amplitudes x 6 durations, forward and back, with 0.05 N force noise and a 1 µm
encoder, once as published (no perturbation) and once with the robot's small multisine
(``exp1_follower_perturbed``). The estimators see what a lab sees: the encoder position and the
force on the arm (minus the controller's human force). Errors are RMS over 0.02-0.4 s after the
true onset of the arm's schedule, relative to the true mass and the peak damping/stiffness.

Usage::

    PYTHONPATH=src python scripts/identification_study.py [--figures docs/figures]

Prints the Markdown table of docs/identification.md and writes
``identification_ensemble.png``, ``identification_recursive.png``.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from coopcarry import channels as ch
from coopcarry.identification import Trial
from coopcarry.identification.io import observed_trial
from coopcarry.identification.pipeline import identify_ensemble, identify_samples
from coopcarry.scenario import load
from coopcarry.simulation import simulate as simulate_run

ROOT = Path(__file__).resolve().parent.parent
AMPLITUDES_M = (0.11, 0.15, 0.19)
DURATIONS_S = (0.4, 0.6, 0.8, 1.0, 1.2, 1.4)
WINDOW_S = (0.02, 0.4)
CLOCK = "human schedule clock started"
METHODS = ("ff", "kf", "ng", "ug", "batch")
REGRESSORS = ("paper", "physical")


def simulate(scenario: str, seed0: int) -> list[tuple[np.ndarray, np.ndarray]]:
    """18 runs of a bundled scenario: (record, true onsets of the arm's schedule)."""
    runs = []
    for i, amp in enumerate(AMPLITUDES_M):
        for j, dur in enumerate(DURATIONS_S):
            overrides = [
                f"plan.movements=[{{to_m={amp}, duration_s={dur}, hold_s=1.5}}, "
                f"{{to_m=0.0, duration_s={dur}, hold_s=1.0}}]",
                f"duration_s={1.0 + 2 * dur + 3.0}",
            ]
            sc = load(ROOT / "scenarios" / f"{scenario}.toml", overrides=overrides,
                      seed=seed0 + 6 * i + j)  # fmt: skip
            res = simulate_run(sc)
            onsets = np.array([t for t, _, text in res.events if text.startswith(CLOCK)])
            runs.append((res.record, onsets))
    return runs


def observed(record: np.ndarray) -> Trial:
    x = record[:, ch.ENC_X]
    return observed_trial(record[:, ch.T], x, record[:, ch.F_HUMAN])


TRUTH_COLS = (ch.TRUTH_M, ch.TRUTH_C, ch.TRUTH_K)


def window_mask(t: np.ndarray, onsets: np.ndarray, lo: float, hi: float) -> np.ndarray:
    mask = np.zeros(t.size, dtype=bool)
    for on in onsets:
        mask |= (t - on >= lo) & (t - on <= hi)
    return mask


def recursive_errors(runs, method: str, regressor: str) -> np.ndarray:
    """Relative RMS errors (m, c, k) pooled over all movements of all runs."""
    sq, truth_all, peak = [], [], np.zeros(3)
    for rec, onsets in runs:
        est = identify_samples(observed(rec), method=method, regressor=regressor)
        t = rec[:, ch.T]
        w = window_mask(t, onsets, *WINDOW_S)
        truth = rec[:, TRUTH_COLS]
        sq.append((est.physical[w] - truth[w]) ** 2)
        truth_all.append(truth[w])
        peak = np.maximum(peak, truth[window_mask(t, onsets, 0.0, WINDOW_S[1])].max(axis=0))
    rms = np.sqrt(np.nanmean(np.concatenate(sq), axis=0))
    ref = np.array([np.concatenate(truth_all)[:, 0].mean(), peak[1], peak[2]])
    return np.asarray(rms / ref)


def truth_profile(runs, grid: np.ndarray) -> np.ndarray:
    rows = []
    for rec, onsets in runs:
        t = rec[:, ch.T]
        for on in onsets:
            rows.append(np.column_stack([np.interp(on + grid, t, rec[:, c]) for c in TRUTH_COLS]))
    return np.mean(rows, axis=0)


def ensemble_errors(runs):
    est = identify_ensemble([observed(rec) for rec, _ in runs])
    ens = est.fit.ensemble
    g = ens.time_since_onset_s
    truth = truth_profile(runs, g)
    w = (g >= WINDOW_S[0]) & (g <= WINDOW_S[1])
    e = np.column_stack([ens.mass_kg, ens.damping_nspm, ens.stiffness_npm])
    rms = np.sqrt(np.nanmean((e[w] - truth[w]) ** 2, axis=0))
    ref = np.array([truth[w, 0].mean(), *truth[g <= WINDOW_S[1], 1:].max(axis=0)])
    true_on = np.concatenate([o for _, o in runs])
    return rms / ref, ens, truth, est.onsets_s - true_on


def fmt(v: float) -> str:
    return f"{100 * v:.0f} %" if v < 10 else f"{v:.0f}×"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--figures", default=str(ROOT / "docs" / "figures"))
    args = ap.parse_args()
    figdir = Path(args.figures)
    figdir.mkdir(parents=True, exist_ok=True)
    data = {
        "no perturbation (paper)": simulate("exp1_follower", 500),
        "perturbed": simulate("exp1_follower_perturbed", 500),
    }
    print("| method | regressor | " + " | ".join(
        f"{p}: m / c / k" for p in data) + " |")  # fmt: skip
    print("|---|---|" + "---|" * len(data))
    for method in METHODS:
        for reg in REGRESSORS:
            cells = []
            for runs in data.values():
                e = recursive_errors(runs, method, reg)
                cells.append(" / ".join(fmt(v) for v in e))
            print(f"| {method} | {reg} | " + " | ".join(cells) + " |")
    ens_out = {}
    cells = []
    for name, runs in data.items():
        try:
            e, ens, truth, onset_err = ensemble_errors(runs)
        except Exception as exc:  # a failed fit is a result of the study
            cells.append(f"fails ({type(exc).__name__})")
            continue
        ens_out[name] = (ens, truth)
        cells.append(" / ".join(fmt(v) for v in e))
        ms = 1e3 * onset_err
        print(
            f"<!-- {name}: onset error mean {ms.mean():.1f} ms, std {ms.std():.1f} ms, "
            f"max |{np.abs(ms).max():.1f}| ms -->"
        )
    print("| ensemble | physical | " + " | ".join(cells) + " |")

    # Figure 1: ensemble estimates against the truth.
    fig, axes = plt.subplots(1, 3, figsize=(11, 3.2), constrained_layout=True)
    labels = ("mass [kg]", "damping [N s/m]", "stiffness [N/m]")
    for name, (ens, _) in ens_out.items():
        g = ens.time_since_onset_s
        for ax, y in zip(axes, (ens.mass_kg, ens.damping_nspm, ens.stiffness_npm), strict=True):
            ax.plot(g, y, lw=1.2, label=f"ensemble, {name}")
    g = next(iter(ens_out.values()))[0].time_since_onset_s if ens_out else np.zeros(1)
    truth = next(iter(ens_out.values()))[1] if ens_out else np.zeros((1, 3))
    for i, (ax, lab) in enumerate(zip(axes, labels, strict=True)):
        ax.plot(g, truth[:, i], "k--", lw=1.5, label="ground truth")
        ax.axvspan(*WINDOW_S, color="0.92", zorder=-1)
        ax.set_xlabel("time since onset [s]")
        ax.set_title(lab)
        ax.set_xlim(0, 0.8)
    axes[0].set_ylim(-1, 5)
    axes[1].set_ylim(-20, 60)
    axes[2].set_ylim(-300, 700)
    axes[0].legend(fontsize=7)
    fig.savefig(figdir / "identification_ensemble.png", dpi=90)
    plt.close(fig)

    # Figure 2: recursive estimates on one unperturbed run (paper protocol), as the paper did.
    rec, onsets = data["no perturbation (paper)"][9]  # 0.15 m in 1.0 s
    t = rec[:, ch.T]
    fig, axes = plt.subplots(3, 1, figsize=(8, 6.5), sharex=True, constrained_layout=True)
    for method, reg, style in (("ff", "paper", "-"), ("ff", "physical", "-"), ("kf", "paper", ":")):
        est = identify_samples(observed(rec), method=method, regressor=reg)
        for i, ax in enumerate(axes):
            ax.plot(t, est.physical[:, i], style, lw=1, label=f"{method}, {reg}")
    for i, (ax, lab) in enumerate(zip(axes, labels, strict=True)):
        ax.plot(t, rec[:, TRUTH_COLS[i]], "k--", lw=1.5, label="ground truth")
        for on in onsets:
            ax.axvline(on, color="0.6", lw=0.8)
        ax.set_ylabel(lab)
    axes[0].set_ylim(-2, 6)
    axes[1].set_ylim(-30, 80)
    axes[2].set_ylim(-300, 800)
    axes[2].set_xlim(0.8, 5.0)
    axes[2].set_xlabel("time [s] (vertical lines: true onsets)")
    axes[0].legend(fontsize=7, ncol=4)
    fig.savefig(figdir / "identification_recursive.png", dpi=80)
    plt.close(fig)


if __name__ == "__main__":
    main()
