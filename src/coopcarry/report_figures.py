"""The figures of ``coopcarry reproduce`` (matplotlib, PNG), named after the paper's.

* ``fig04_minimum_jerk.png``: minimum-jerk position and velocity of the 0.15 m movement at the
  paper's durations (its Fig. 4);
* ``fig10_11_identified.png``: identified m, c, k against time with the ground truth, one
  column per movement duration (its Figs. 10-11);
* ``fig12_profile.png``: the ensemble's averaged c(t), k(t) with the fitted proposed model, the
  bundled one and the truth (its Fig. 12);
* ``fig16_velocity_<leader>.png``: the object's velocity under every robot model against the
  minimum jerk fitted to it, first pull and first push, per leader model (its Fig. 16).

Every function takes the study's results and writes one file; :func:`make_all` returns the
files' paths relative to the report.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

#: Line styles per robot model (the paper's Fig. 16: dotted proposed, dash-dot arbitrary,
#: dashed constant).
_COLOURS = {
    "proposed (fitted)": "tab:blue",
    "proposed": "tab:cyan",
    "arbitrary": "tab:orange",
    "constant": "tab:red",
    "velocity_switched": "tab:green",
    "damping_decay": "tab:purple",
    "intention_damping": "tab:brown",
    "human alone": "0.3",
}
DPI = 90


def _plt() -> Any:
    import matplotlib

    matplotlib.use("Agg")  # files only: no display, no GUI toolkit
    import matplotlib.pyplot as plt

    return plt


def fig4_minimum_jerk(path: Path, *, amplitude_m: float = 0.15,
                      durations_s: Sequence[float] = (0.4, 0.8, 1.2)) -> None:  # fmt: skip
    """Minimum-jerk position and velocity (eq. 8) of one amplitude at several durations."""
    from .trajectory import minimum_jerk

    plt = _plt()
    fig, (ax_x, ax_v) = plt.subplots(1, 2, figsize=(9, 3.2), constrained_layout=True)
    for d in durations_s:
        t = np.linspace(0.0, max(durations_s), 400)
        x, v, _ = minimum_jerk(t, start_m=0.0, end_m=amplitude_m, duration_s=d)
        ax_x.plot(t, x, label=f"tf = {d:g} s")
        ax_v.plot(t, v, label=f"tf = {d:g} s")
    ax_x.set(xlabel="time [s]", ylabel="position [m]", title=f"{amplitude_m:g} m: position")
    ax_v.set(xlabel="time [s]", ylabel="velocity [m/s]", title="velocity")
    for a in (ax_x, ax_v):
        a.grid(alpha=0.3)
    ax_v.legend(fontsize=8)
    fig.savefig(path, dpi=DPI)
    plt.close(fig)


def fig10_11_identified(path: Path, figure_runs: dict[float, tuple[Any, dict[str, Any]]]) -> None:
    """Identified m, c, k (recursive estimators) and the truth over each run's first movement."""
    plt = _plt()
    durs = sorted(figure_runs)
    fig, axes = plt.subplots(
        3, len(durs), figsize=(3.0 * len(durs) + 1, 6.5), sharey="row", squeeze=False,
        constrained_layout=True,
    )  # fmt: skip
    names = ("mass [kg]", "damping [N s/m]", "stiffness [N/m]")
    truth_keys = ("mass_kg", "damping_nspm", "stiffness_npm")
    for col, dur in enumerate(durs):
        rec, ests = figure_runs[dur]
        t = rec.trial.time_s
        window = (t >= 0.8) & (t <= 1.0 + dur + 0.8)  # the forward movement and its hold
        for label, est in ests.items():
            for row in range(3):
                axes[row, col].plot(t[window], est.physical[window, row], lw=1, label=label)
        if rec.truth is not None:
            for row in range(3):
                axes[row, col].plot(t[window], rec.truth[truth_keys[row]][window], "k--",
                                    lw=1.5, label="ground truth")  # fmt: skip
        axes[0, col].set_title(f"movement {dur:g} s")
        axes[2, col].set_xlabel("time [s]")
    for row in range(3):
        axes[row, 0].set_ylabel(names[row])
        for a in axes[row]:
            a.grid(alpha=0.3)
    # Estimates diverge at rest, where nothing excites them: show the plausible range.
    axes[0, 0].set_ylim(-2, 6)
    axes[1, 0].set_ylim(-40, 120)
    axes[2, 0].set_ylim(-400, 1000)
    axes[0, -1].legend(fontsize=7, loc="upper right")
    fig.savefig(path, dpi=DPI)
    plt.close(fig)


def fig12_profile(path: Path, ident: Any) -> None:
    """The subjects' averaged ensemble profile with the fitted proposed model, the bundled one
    and the truth; each subject's profile thin."""
    from .impedance import evaluate, make_law

    plt = _plt()
    prof = ident.profile
    g, est, se = prof.time_s, prof.estimate, prof.std_error
    fig, axes = plt.subplots(1, 3, figsize=(11, 3.3), constrained_layout=True)
    labels = ("mass [kg]", "damping [N s/m]", "stiffness [N/m]")
    for i, (ax, lab) in enumerate(zip(axes, labels, strict=True)):
        for name, sub in ident.subjects.items():
            n = min(g.size, sub.estimate.shape[0])
            ax.plot(g[:n], sub.estimate[:n, i], lw=0.7, alpha=0.5,
                    label=f"subject {name}" if i == 1 else None)  # fmt: skip
        y = est[:, i]
        ax.fill_between(g, y - 1.96 * se[:, i], y + 1.96 * se[:, i], color="tab:blue", alpha=0.2)
        ax.plot(g, y, color="tab:blue", lw=1.6, label="averaged (±1.96 SE)" if i == 1 else None)
        if prof.truth is not None:
            ax.plot(g, prof.truth[:, i], "k--", lw=1.3,
                    label="ground truth (averaged)" if i == 1 else None)  # fmt: skip
        ax.set(xlabel="time since onset [s]", title=lab)
        ax.grid(alpha=0.3)
    if ident.fit is not None:
        fit = ident.fit
        c, k = evaluate(fit.law(), g)
        axes[0].axhline(fit.mass_kg, color="tab:orange", lw=1.5)
        axes[1].plot(g, c, color="tab:orange", lw=1.5, label="fitted proposed model")
        axes[2].plot(g, k, color="tab:orange", lw=1.5)
    cb, kb = evaluate(make_law("proposed"), g)
    axes[1].plot(g, cb, ":", color="tab:green", lw=1.5, label="bundled proposed model")
    axes[2].plot(g, kb, ":", color="tab:green", lw=1.5)
    axes[0].set_ylim(-1, 5)
    axes[1].legend(fontsize=7)
    fig.savefig(path, dpi=DPI)
    plt.close(fig)


#: Movements drawn in Fig. 16: the first pull and the first push of the protocol.
PULL, PUSH = 0, 2


def fig16_velocity(
    path: Path, runs: dict[str, list[tuple[Any, dict[str, Any]]]], *, leader: str
) -> None:
    """Object velocity of each model's runs against the minimum jerk fitted to them.

    Args:
        runs: ``model -> [(signals of run.rrd, metrics.json), ...]``.
    """
    from .trajectory import minimum_jerk

    plt = _plt()
    models = list(runs)
    fig, axes = plt.subplots(
        len(models), 2, figsize=(9, 1.5 * len(models) + 1), sharex=True, sharey="col",
        squeeze=False, constrained_layout=True,
    )  # fmt: skip
    span = np.linspace(-0.3, 1.6, 380)
    for row, model in enumerate(models):
        for col, (index, what) in enumerate(((PULL, "pull"), (PUSH, "push"))):
            ax = axes[row, col]
            fits = []
            for sig, doc in runs[model]:
                mv = doc["movements"][index] if len(doc.get("movements", [])) > index else {}
                fit = mv.get("fit")
                if fit is None:
                    continue
                t, v = sig["signals/object/velocity"]
                on = fit["onset_s"]
                sel = (t >= on + span[0]) & (t <= on + span[-1])
                ax.plot(t[sel] - on, v[sel], color=_COLOURS.get(model, "tab:gray"), lw=0.8,
                        alpha=0.8)  # fmt: skip
                fits.append((fit["duration_s"], fit["amplitude_m"]))
            if fits:
                d, a = np.mean(fits, axis=0)
                _, vmj, _ = minimum_jerk(span, start_m=0.0, end_m=float(a), duration_s=float(d))
                ax.plot(span, vmj, "k-", lw=2.2, alpha=0.7)
            ax.grid(alpha=0.3)
            if row == 0:
                ax.set_title(f"{what} (bold: minimum jerk fitted, mean of the runs)", fontsize=9)
            if col == 0:
                ax.set_ylabel(model, fontsize=8)
    for a in axes[-1]:
        a.set_xlabel("time since the fitted onset [s]")
    fig.suptitle(f"object velocity [m/s], leader model {leader!r}", fontsize=10)
    fig.savefig(path, dpi=DPI)
    plt.close(fig)


def make_all(
    figdir: Path, *, design: Any, ident: Any, exp2: Any, results: Sequence[Any]
) -> dict[str, str]:
    """Every figure of the report; ``{kind: path relative to the report}``."""
    import json

    from .rrd import read_signals

    out: dict[str, str] = {}
    rel = figdir.name
    fig4_minimum_jerk(figdir / "fig04_minimum_jerk.png", durations_s=design.fig10_durations_s)
    out["fig4"] = f"{rel}/fig04_minimum_jerk.png"
    if ident.figure_runs:
        fig10_11_identified(figdir / "fig10_11_identified.png", ident.figure_runs)
        out["fig10"] = f"{rel}/fig10_11_identified.png"
    if ident.profile is not None:
        fig12_profile(figdir / "fig12_profile.png", ident)
        out["fig12"] = f"{rel}/fig12_profile.png"
    ok = {r.id for r in results if r.status != "failed"}
    models = list(exp2.axes[0][1])
    for leader in design.leader_models:
        runs: dict[str, list[tuple[Any, dict[str, Any]]]] = {}
        for model in models:
            chosen = [
                p for p in exp2.points
                if p.values["model"] == model and p.values["leader"] == leader and p.id in ok
            ][: design.figure_subjects]  # fmt: skip
            for p in chosen:
                d = exp2.run_dir(p)
                doc = json.loads((d / "metrics.json").read_text())
                runs.setdefault(model, []).append((read_signals(d / "run.rrd"), doc))
        if runs:
            name = f"fig16_velocity_{leader}.png"
            fig16_velocity(figdir / name, runs, leader=leader)
            out[f"fig16_{leader}"] = f"{rel}/{name}"
    return out
