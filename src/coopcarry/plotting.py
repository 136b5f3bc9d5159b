"""``coopcarry plot`` and ``coopcarry compare``: figures and tables of run logs (matplotlib).

* :func:`plot_run`: one run, five panels on one time axis: object position and velocity against
  the minimum jerk fitted to each movement (and the leader's plan), forces, impedance and the
  controller state, with the run's events marked, every axis with its unit;
* :func:`compare_runs`: the metric differences of two or more runs, per movement and summary,
  as a table, and an overlay of their position, velocity, force and damping.

Both read only the run logs (a run folder or its ``run.rrd``): the metrics come from the log's
recorded ``metrics.json`` document, or are recomputed from its signals when it has none.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .errors import InputFileError
from .report_figures import _plt

#: What a figure can be written as (matplotlib picks the format from the suffix).
FORMATS = (".png", ".svg", ".pdf")

#: Per-movement metrics of ``compare``'s table, with their units.
MOVEMENT_KEYS = (
    ("velocity_error_fitted", ""),
    ("velocity_error_vs_plan", ""),
    ("fit.duration_s", "s"),
    ("fit.amplitude_m", "m"),
    ("peak_speed_mps", "m/s"),
    ("overshoot_m", "m"),
    ("sparc", ""),
    ("human_work_j", "J"),
    ("peak_human_force_n", "N"),
)

#: The controller states' names (``signals/controller/state``).
STATE_NAMES = {0: "rest", 1: "move", 2: "robot leads", 3: "no robot", 4: "human partner",
               5: "hold"}  # fmt: skip


def log_path(target: str | Path) -> Path:
    """The ``run.rrd`` of a run folder, or the file itself.

    Raises:
        InputFileError: A folder without a ``run.rrd``.
    """
    p = Path(target)
    if p.is_dir():
        if not (p / "run.rrd").is_file():
            raise InputFileError(str(p), "not a run folder (no run.rrd)")
        return p / "run.rrd"
    return p


def figure_path(path: str | Path) -> Path:
    """Check a figure's file name: its suffix must be one of :data:`FORMATS`.

    Raises:
        InputFileError: Another suffix.
    """
    p = Path(path)
    if p.suffix.lower() not in FORMATS:
        raise InputFileError(str(p), f"a figure is written as {', '.join(FORMATS)}")
    return p


class LoadedRun:
    """A run log with its metrics (recorded, or recomputed from its signals)."""

    def __init__(self, target: str | Path) -> None:
        from .inspection import fault_message, metrics_from_log
        from .rrd import read_run

        self.path = log_path(target)
        self.log = read_run(self.path)
        recorded = self.log.recorded_metrics
        self.metrics: dict[str, Any] = recorded if recorded else metrics_from_log(self.log)
        self.fault = fault_message(self.log)
        sc = self.metrics["scenario"]
        self.label = f"{sc['name']} (law {sc['law']}, seed {sc['seed']})"

    def signal(self, entity: str) -> tuple[np.ndarray, np.ndarray] | None:
        """``(time_s, values)`` of an entity, or ``None`` when the run does not log it."""
        return self.log.signals.get(entity)

    def fitted(self, time_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Position [m] and velocity [m/s] of the minimum-jerk fits of every movement, on
        ``time_s`` (NaN outside the fitted movements and their holds)."""
        from .minjerk_fit import MinimumJerkFit

        x, v = np.full(time_s.size, np.nan), np.full(time_s.size, np.nan)
        for m in self.metrics.get("movements", []):
            f = m.get("fit")
            if not f:
                continue
            fit = MinimumJerkFit(
                f["onset_s"], f["duration_s"], f["start_m"], f["amplitude_m"],
                f.get("residual_rms_m", math.nan), bool(f.get("converged")),
            )  # fmt: skip
            # The movement, with a fifth of its duration of rest on each side.
            pad = 0.2 * fit.duration_s
            sel = (time_s >= fit.onset_s - pad) & (time_s <= fit.end_s + pad)
            x[sel], v[sel] = fit.evaluate(time_s[sel])
        return x, v


def _events(ax: Any, run: LoadedRun, *, labels: bool) -> None:
    """The run's events as vertical lines: onsets green, rests grey, faults and limits red."""
    ymax = ax.get_ylim()[1]
    for t, level, text in run.log.events:
        kind = text.split(" at ")[0]
        colour = ("tab:red" if level in ("ERROR", "WARN") else
                  "tab:green" if kind == "onset" else "0.55")  # fmt: skip
        ax.axvline(t, color=colour, lw=0.7, ls=":", alpha=0.9)
        if labels and (level != "INFO" or kind not in ("onset", "rest")):
            ax.text(t, ymax, kind[:24], rotation=90, va="top", ha="right", fontsize=6,
                    color=colour)  # fmt: skip


def plot_run(target: str | Path, out: str | Path) -> Path:
    """Plot one run to ``out`` (``.png``, ``.svg`` or ``.pdf``); returns the file written."""
    out_path = figure_path(out)
    run = LoadedRun(target)
    plt = _plt()
    fig, axes = plt.subplots(
        5, 1, figsize=(11, 11), sharex=True, constrained_layout=True,
        gridspec_kw={"height_ratios": [3, 3, 3, 3, 1.2]},
    )  # fmt: skip
    ax_x, ax_v, ax_f, ax_i, ax_s = axes
    t, x = run.log.signals["signals/object/position"]
    _, v = run.log.signals["signals/object/velocity"]
    x_fit, v_fit = run.fitted(t)
    ref = run.signal("signals/reference/position")
    vref = run.signal("signals/reference/velocity")
    hand = run.signal("signals/human/position")
    ax_x.plot(t, x, color="tab:blue", lw=1.2, label="object")
    ax_x.plot(t, x_fit, color="k", lw=1.0, ls="--", label="minimum jerk fitted to it")
    if ref is not None:
        ax_x.plot(*ref, color="0.6", lw=0.9, label="leader's plan")
    if hand is not None:
        ax_x.plot(*hand, color="tab:red", lw=0.7, alpha=0.6, label="hand")
    ax_x.set_ylabel("position [m]")
    ax_v.plot(t, v, color="tab:blue", lw=1.2, label="object")
    ax_v.plot(t, v_fit, color="k", lw=1.0, ls="--", label="minimum jerk fitted to it")
    if vref is not None:
        ax_v.plot(*vref, color="0.6", lw=0.9, label="leader's plan")
    ax_v.set_ylabel("velocity [m/s]")
    for entity, label, colour in (
        ("signals/force/human", "human force (controller's estimate)", "tab:red"),
        ("signals/force/human_true", "human force (true, at the grip)", "tab:purple"),
        ("signals/robot/motor_force", "motor force", "tab:brown"),
    ):
        s = run.signal(entity)
        if s is not None:
            ax_f.plot(*s, color=colour, lw=0.8, label=label)
    ax_f.set_ylabel("force [N]")
    robot = run.metrics["scenario"]["leader"] == "human"
    prefix = "signals/impedance" if robot else "signals/human/truth"
    whose = "robot" if robot else "arm (ground truth)"
    c, k = run.signal(f"{prefix}/damping"), run.signal(f"{prefix}/stiffness")
    if c is not None:
        ax_i.plot(*c, color="tab:green", lw=1.0, label=f"{whose} damping [N s/m]")
    ax_i.set_ylabel("damping [N s/m]")
    ax_k = ax_i.twinx()
    if k is not None:
        ax_k.plot(*k, color="tab:cyan", lw=1.0, ls="--", label=f"{whose} stiffness [N/m]")
    ax_k.set_ylabel("stiffness [N/m]")
    _legend_outside(ax_i, extra=ax_k)
    st = run.signal("signals/controller/state")
    if st is not None:
        ax_s.step(st[0], st[1], where="post", color="tab:pink", lw=1.0)
        codes = sorted({int(s) for s in np.unique(st[1][np.isfinite(st[1])])} | {0, 1})
        ax_s.set_yticks(codes, [STATE_NAMES.get(s, str(s)) for s in codes], fontsize=7)
        ax_s.set_ylim(min(codes) - 0.4, max(codes) + 0.4)
    ax_s.set_ylabel("controller\nstate")
    ax_s.set_xlabel("simulation time [s]")
    for ax in (ax_x, ax_v, ax_f):
        _legend_outside(ax)
    for ax in axes:
        ax.grid(alpha=0.3)
        _events(ax, run, labels=ax is ax_x)
    s = run.metrics["summary"]
    fault = f"; FAULT: {run.fault}" if run.fault else ""
    fig.suptitle(
        f"{run.label}: velocity_error_fitted_mean = {_fmt(s.get('velocity_error_fitted_mean'))}"
        f", velocity_rmse_vs_plan = {_fmt(s.get('velocity_rmse_vs_plan_mps'))} m/s{fault}\n"
        "dotted lines: events (green onset, grey rest, red faults and limits)",
        fontsize=9,
    )
    out_path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out_path, dpi=100)
    plt.close(fig)
    return out_path


def _legend_outside(ax: Any, extra: Any = None) -> None:
    """The legend to the right of the axes, so it hides no data."""
    handles, labels = ax.get_legend_handles_labels()
    if extra is not None:
        h2, l2 = extra.get_legend_handles_labels()
        handles, labels = handles + h2, labels + l2
    if handles:
        ax.legend(handles, labels, loc="upper left", bbox_to_anchor=(1.06, 1.0), fontsize=7,
                  frameon=False)  # fmt: skip


def _fmt(x: Any, spec: str = ".4g") -> str:
    return "—" if x is None or (isinstance(x, float) and math.isnan(x)) else format(x, spec)


def _get(m: dict[str, Any], key: str) -> Any:
    for part in key.split("."):
        if not isinstance(m, dict):
            return None
        m = m.get(part)  # type: ignore[assignment]
    return m


def comparison_rows(runs: Sequence[LoadedRun]) -> list[tuple[str, str, list[Any]]]:
    """``(scope, metric, values per run)`` of every summary and per-movement metric that is a
    number in at least one run (scope ``summary`` or ``movement N``)."""
    rows: list[tuple[str, str, list[Any]]] = []
    keys: list[str] = []
    for r in runs:
        keys += [k for k, v in r.metrics["summary"].items() if k not in keys and _number(v)]
    for k in keys:
        rows.append(("summary", k, [r.metrics["summary"].get(k) for r in runs]))
    n = max(len(r.metrics.get("movements", [])) for r in runs)
    for i in range(n):
        for key, unit in MOVEMENT_KEYS:
            vals = [
                _get(r.metrics["movements"][i], key) if i < len(r.metrics["movements"]) else None
                for r in runs
            ]
            if any(_number(v) for v in vals):
                rows.append((f"movement {i + 1}", key + (f" [{unit}]" if unit else ""), vals))
    return rows


def _number(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool)


def comparison_table(runs: Sequence[LoadedRun]) -> str:
    """The metrics of every run side by side, with each run's difference from the first."""
    names = [f"[{chr(65 + i)}]" for i in range(len(runs))]
    lines = [f"{n} {r.path}: {r.label}" + (f" FAULT: {r.fault}" if r.fault else "")
             for n, r in zip(names, runs, strict=True)]  # fmt: skip
    head = f"{'':12s} {'metric':40s} " + " ".join(f"{n:>12s}" for n in names)
    head += " " + " ".join(f"{n + '-[A]':>12s}" for n in names[1:])
    lines += ["", head]
    for scope, key, vals in comparison_rows(runs):
        a = vals[0]
        diffs = [
            (v - a) if _number(v) and _number(a) else None for v in vals[1:]
        ]  # fmt: skip
        lines.append(
            f"{scope:12s} {key:40s} " + " ".join(f"{_fmt(v):>12s}" for v in vals) + " "
            + " ".join(f"{_fmt(d, '+.4g'):>12s}" for d in diffs)
        )  # fmt: skip
    return "\n".join(lines)


def compare_runs(targets: Sequence[str | Path], out: str | Path | None) -> tuple[str, Path | None]:
    """Compare runs: the table (:func:`comparison_table`) and, with ``out``, an overlay figure.

    Returns:
        The table and the figure written (``None`` without ``out``).
    """
    out_path = figure_path(out) if out is not None else None
    runs = [LoadedRun(t) for t in targets]
    table = comparison_table(runs)
    if out_path is None:
        return table, None
    plt = _plt()
    fig, axes = plt.subplots(4, 1, figsize=(11, 9), sharex=True, constrained_layout=True)
    panels = (
        ("signals/object/position", "object position [m]"),
        ("signals/object/velocity", "object velocity [m/s]"),
        ("signals/force/human", "human force, controller's estimate [N]"),
        ("signals/impedance/damping", "robot damping [N s/m]"),
    )
    for i, r in enumerate(runs):
        colour = f"C{i % 10}"
        for ax, (entity, _) in zip(axes, panels, strict=True):
            s = r.signal(entity)
            if s is not None:
                ax.plot(*s, color=colour, lw=1.0, alpha=0.85, label=f"[{chr(65 + i)}] {r.label}")
        t, _ = r.log.signals["signals/object/velocity"]
        _, v_fit = r.fitted(t)
        axes[1].plot(t, v_fit, color=colour, lw=0.8, ls="--")
    for ax, (_, ylabel) in zip(axes, panels, strict=True):
        ax.set_ylabel(ylabel, fontsize=8)
        ax.grid(alpha=0.3)
    _legend_outside(axes[0])
    axes[1].set_title("dashed: the minimum jerk fitted to each run", fontsize=8, loc="left")
    axes[-1].set_xlabel("simulation time [s]")
    out_path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out_path, dpi=100)
    plt.close(fig)
    return table, out_path


def stability_map(
    path: str | Path,
    x: tuple[str, Sequence[float]],
    y: tuple[str, Sequence[float]],
    growth_per_s: np.ndarray,
    *,
    title: str,
) -> Path:
    """A coupled-stability map: the worst mode's growth rate over two grid axes.

    Args:
        path: Figure file (:data:`FORMATS`).
        x / y: ``(grid key, values)`` of the horizontal and vertical axes.
        growth_per_s: Growth rate [1/s] per ``(y, x)`` cell, shape ``(len(y), len(x))``
            (negative: disturbances decay; the largest over seeds for a population).
        title: The figure's title.

    Each cell is one grid point, in grid order (the axes are the values, evenly spaced as cells
    whatever their spacing), coloured by its growth rate on a scale symmetric about 0 (linear
    within 5 /s, logarithmic beyond) and marked ``U`` where it grows; the black line is the
    stability boundary.
    """
    p = figure_path(path)
    plt = _plt()
    g = np.asarray(growth_per_s, dtype=float)
    (xk, xs), (yk, ys) = x, y
    lim = float(np.nanmax(np.abs(g[np.isfinite(g)]))) if np.isfinite(g).any() else 1.0
    fig, ax = plt.subplots(figsize=(1.0 + 0.8 * len(xs) + 2.0, 1.2 + 0.5 * len(ys) + 0.8),
                           constrained_layout=True)  # fmt: skip
    from matplotlib.colors import SymLogNorm

    # Logarithmic beyond 5 /s either way: a slow decay and a fast divergence both show.
    norm = SymLogNorm(linthresh=5.0, vmin=-lim, vmax=lim)
    mesh = ax.pcolormesh(np.clip(g, -lim, lim), cmap="RdBu_r", norm=norm)
    grows = g > 0
    for i in range(len(ys)):  # the boundary: every cell edge between growth and decay
        for j in range(len(xs)):
            if grows[i, j]:
                ax.text(j + 0.5, i + 0.5, "U", ha="center", va="center", fontsize=8)
            if j + 1 < len(xs) and grows[i, j] != grows[i, j + 1]:
                ax.plot([j + 1, j + 1], [i, i + 1], color="k", lw=2)
            if i + 1 < len(ys) and grows[i, j] != grows[i + 1, j]:
                ax.plot([j, j + 1], [i + 1, i + 1], color="k", lw=2)
    ax.set_xticks(np.arange(len(xs)) + 0.5, [f"{v:g}" for v in xs])
    ax.set_yticks(np.arange(len(ys)) + 0.5, [f"{v:g}" for v in ys])
    ax.set(xlabel=xk, ylabel=yk, title=title)
    ticks = [t for t in (-1000.0, -100.0, -10.0, 0.0, 10.0, 100.0, 1000.0) if abs(t) <= lim]
    fig.colorbar(mesh, ax=ax, ticks=ticks, format="%g",
                 label="growth of the worst mode [1/s] (< 0: stable)")  # fmt: skip
    fig.savefig(p, dpi=90)
    plt.close(fig)
    return p
