"""Make the README figure: object velocity of the three robot models against minimum jerk.

Usage::

    python scripts/make_figures.py [--out docs/figures]

Runs the three bundled Experiment 2 scenarios (and, with ``--feedforward``, the same with a
leader that has an internal model of the robot's law) and plots Fig. 16 of the paper for this
simulated human.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from coopcarry import channels as ch
from coopcarry._resources import bundled_scenarios
from coopcarry.metrics import rms
from coopcarry.scenario import load
from coopcarry.simulation import simulate as simulate_run

LAWS = ("proposed", "arbitrary", "constant")
STYLE = {"proposed": ":", "arbitrary": "-.", "constant": "--"}


def simulate(law: str, overrides: list[str]) -> np.ndarray:
    path = bundled_scenarios()[f"exp2_{law}"]
    return simulate_run(load(path, overrides=overrides)).record


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("docs/figures"))
    args = ap.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    leaders = {
        "passive equilibrium-point leader (bundled default)": [],
        "leader with an internal model of the robot's law": ["human.feedforward.model=robot_law"],
    }
    fig, axes = plt.subplots(
        2, 2, figsize=(11, 6.5), sharey=True, gridspec_kw={"width_ratios": [3, 1]}
    )
    for row, (title, overrides) in enumerate(leaders.items()):
        ax, zoom = axes[row]
        for law in LAWS:
            rec = simulate(law, overrides)
            t, v = rec[:, ch.T], rec[:, ch.OBJ_V]
            err = rms(v - rec[:, ch.REF_V])
            label = f"{law} (velocity RMSE {err * 1000:.1f} mm/s)"
            for a in (ax, zoom):
                a.plot(t, v, STYLE[law], lw=1.3, label=label if a is ax else None)
        for a in (ax, zoom):
            a.plot(
                t,
                rec[:, ch.REF_V],
                "k-",
                lw=2.4,
                alpha=0.6,
                label="minimum jerk (human's plan)" if a is ax else None,
            )
            a.grid(alpha=0.3)
        zoom.set_xlim(0.9, 2.3)
        ax.set_title(title, fontsize=10)
        zoom.set_title("first pull, zoomed", fontsize=10)
        ax.set_ylabel("object velocity [m/s]")
        ax.legend(fontsize=8, loc="upper right")
    for a in axes[-1]:
        a.set_xlabel("simulated time [s]")
    fig.suptitle(
        "Experiment 2 in simulation: pull, back, push, back (cf. Fig. 16 of Rahman et al. 1999)"
    )
    fig.tight_layout()
    out = args.out / "exp2_velocity.png"
    fig.savefig(out, dpi=90)
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
