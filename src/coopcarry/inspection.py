"""``coopcarry inspect``: everything about a run from its ``run.rrd`` alone.

The scenario, versions and subject come from the recording properties; the metrics are
*recomputed* from the logged signals with the same code as at the end of the run (and on the same
nanosecond time stamps), so ``inspect --json`` equals ``metrics.json``.
"""

from __future__ import annotations

import csv
from pathlib import Path
from typing import Any

import numpy as np

from . import channels as ch
from .errors import InputFileError
from .metrics import compute_metrics, metrics_document
from .rrd import RunLog


def metrics_from_log(log: RunLog) -> dict[str, Any]:
    """Recompute the ``metrics.json`` document from a run log's signals."""
    from .assembly import logged_run

    run = logged_run(log.scenario_toml, source=str(log.path))
    sig = log.signals
    t, x = sig["signals/object/position"]
    _, v = sig["signals/object/velocity"]
    _, xr = sig["signals/reference/position"]
    _, vr = sig["signals/reference/velocity"]
    _, f = sig["signals/force/human_true"]
    if not (t.size == v.size == xr.size == vr.size == f.size):
        raise InputFileError(str(log.path), "signals have different lengths (incomplete log?)")
    body = compute_metrics(
        time_s=t,
        object_x_m=x,
        object_v_mps=v,
        ref_x_m=xr,
        ref_v_mps=vr,
        human_force_n=f,
        plan=run.plan,
    )
    props = log.properties
    doc = metrics_document(
        name=run.name,
        seed=run.seed,
        leader=run.leader,
        law=run.law,
        scenario_sha256=str(props["scenario"].get("sha256", "")),
        subject=str(props.get("subject", {}).get("name", "")),
        versions={k: str(v) for k, v in props.get("versions", {}).items()},
        body=body,
    )
    fault = fault_message(log)
    if fault is not None:  # a faulted run has no metrics.json: say so in the document
        doc["fault"] = fault
    return doc


def fault_message(log: RunLog) -> str | None:
    """The fault that ended the run, or ``None`` for a run that completed."""
    faults = [e[2] for e in log.events if e[1] == "ERROR"]
    if faults:
        return faults[0]
    return None if log.recorded_metrics is not None else "the run did not complete"


def _fmt(x: Any, spec: str) -> str:
    return "—" if x is None else format(x, spec)


def report(log: RunLog, metrics: dict[str, Any]) -> str:
    """Human-readable summary of a run log."""
    sc = metrics["scenario"]
    lines = [
        f"run log      {log.path}",
        f"scenario     {sc['name']} (seed {sc['seed']}, sha256 {sc['sha256'][:12]}…)",
        f"             {sc['leader']} leads; robot law {sc['law']}; subject {sc['subject']}",
        "versions     " + ", ".join(f"{k} {v}" for k, v in metrics["versions"].items()),
    ]
    t = log.signals["signals/object/velocity"][0]
    lines.append(f"samples      {t.size} over {t[-1]:.3f} s of sim_time")
    if "fault" in metrics:
        lines.append(f"FAULT        {metrics['fault']}")
    lines.append("")
    lines.append(
        " #  planned        measured onset  duration  amplitude  err(intended)  err(fitted)"
        "  peak v ratio  work    peak F"
    )
    for m in metrics["movements"]:
        g = m.get
        lines.append(
            f"{m['index']:2d}  {m['planned_amplitude_m']:+.3f} m/{m['planned_duration_s']:.2f} s"
            f"  {_fmt(g('onset_s'), '8.3f')} s  {_fmt(g('duration_s'), '6.3f')} s"
            f"  {_fmt(g('amplitude_m'), '+7.4f')} m"
            f"  {_fmt(g('velocity_rms_error_intended'), '10.4f')}"
            f"    {_fmt(g('velocity_rms_error_fitted'), '10.4f')}"
            f"  {_fmt(g('peak_velocity_ratio'), '10.3f')}"
            f"  {_fmt(g('human_work_j'), '+6.3f')} J {_fmt(g('peak_human_force_n'), '5.2f')} N"
        )
    lines.append("")
    lines += [f"{k:34s} {_fmt(v, '.6g')}" for k, v in metrics["summary"].items()]
    return "\n".join(lines)


def write_csv(log: RunLog, path: Path) -> int:
    """Export every signal as one CSV column (``time_s`` first); returns the number of rows.

    Column names are entity paths without ``signals/`` (``object/velocity``), 6-axis series get
    an axis suffix (``force/sensor/fx``); values in SI units.
    """
    sig = log.signals
    t = sig["signals/object/velocity"][0]
    header, cols = ["time_s"], [t]
    axes = ("fx", "fy", "fz", "tx", "ty", "tz")
    for entity in (e for e in ch.SIGNALS if e in sig):
        te, v = sig[entity]
        if te.size != t.size:
            raise InputFileError(str(log.path), f"{entity} has {te.size} samples, not {t.size}")
        name = entity.removeprefix("signals/")
        if v.ndim == 1:
            header.append(name)
            cols.append(v)
        else:
            header += [f"{name}/{axes[j] if v.shape[1] == 6 else j}" for j in range(v.shape[1])]
            cols += [v[:, j] for j in range(v.shape[1])]
    table = np.column_stack(cols)
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(header)
        w.writerows(table.tolist())
    tmp.replace(path)
    return int(table.shape[0])
