"""Inputs of ``coopcarry identify``: lab CSV files and testbed runs; the output CSV.

**CSV input.** A header row with at least ``time_s,position_m,force_n`` (any order, extra
columns ignored), then one row per sample: uniformly sampled time [s], position along the
motion axis [m] (any origin: estimators measure it from the start of each movement) and the
force *acting on the arm* along +x [N] (eq. 9's f). Rules, each reported as one line naming the
file, the column and the rule: the three columns present, every value a finite number, time
strictly increasing and uniform (relative tolerance
:data:`coopcarry.identification.regressor.UNIFORM_SAMPLING_RTOL`), at least
:data:`MIN_SAMPLES` rows.

**Run input.** A run folder (its ``run.rrd``) or a ``.rrd`` file of the testbed: position =
``signals/robot/encoder_position`` (the quantised encoder), force on the arm =
``-signals/force/human`` (the controller's human force is the force *of* the human on the
handle). The follower's ground truth ``signals/human/truth/*`` comes along when logged.
Reading an ``.rrd`` imports rerun (lazily).
"""

from __future__ import annotations

import csv
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from ..errors import ScenarioError
from .regressor import UNIFORM_SAMPLING_RTOL
from .trials import Trial

FloatArray = NDArray[np.float64]

COLUMNS = ("time_s", "position_m", "force_n")
#: Fewest samples accepted (the filters and the onset fit need some rest and some movement).
MIN_SAMPLES = 100

ENC = "signals/robot/encoder_position"
FORCE = "signals/force/human"
TRUTH = {
    "mass_kg": "signals/human/truth/mass",
    "damping_nspm": "signals/human/truth/damping",
    "stiffness_npm": "signals/human/truth/stiffness",
}


@dataclass(frozen=True, eq=False)
class Record:
    """One input: its samples and, for a simulated run, the logged ground truth.

    Attributes:
        source: File it came from (for messages).
        trial: Time [s], position [m] (relative to the first sample) and force on the arm [N].
        truth: ``{"mass_kg", "damping_nspm", "stiffness_npm"}`` per sample, or ``None``.
    """

    source: str
    trial: Trial
    truth: dict[str, FloatArray] | None = None


def _check_time(source: str, t: FloatArray) -> None:
    if t.size < MIN_SAMPLES:
        raise ScenarioError(source, "time_s", f"too short: {t.size} samples, need >= {MIN_SAMPLES}")
    dt = np.diff(t)
    bad = np.flatnonzero(dt <= 0.0)
    if bad.size:
        raise ScenarioError(
            source, "time_s", f"must be strictly increasing (row {int(bad[0]) + 2} of the data)"
        )
    period = float((t[-1] - t[0]) / (t.size - 1))
    dev = np.abs(dt - period)
    if dev.max() > UNIFORM_SAMPLING_RTOL * period:
        i = int(np.argmax(dev))
        raise ScenarioError(
            source,
            "time_s",
            f"must be uniformly sampled (step {dt[i]:.6g} s at data row {i + 2}, "
            f"mean {period:.6g} s)",
        )


def read_csv(path: str | Path) -> Record:
    """Read and validate a CSV input (module docstring).

    Raises:
        ScenarioError: One line naming the file, the column and the broken rule.
        FileNotFoundError: If the file does not exist.
    """
    source = str(path)
    with open(path, newline="", encoding="utf-8") as fh:
        rows = list(csv.reader(fh))
    if not rows:
        raise ScenarioError(source, "header", f"empty file; need a header {','.join(COLUMNS)}")
    header = [h.strip() for h in rows[0]]
    missing = [c for c in COLUMNS if c not in header]
    if missing:
        raise ScenarioError(
            source, missing[0], f"missing column (header must contain {','.join(COLUMNS)})"
        )
    idx = [header.index(c) for c in COLUMNS]
    data = np.empty((len(rows) - 1, 3))
    for r, row in enumerate(rows[1:]):
        for j, (col, i) in enumerate(zip(COLUMNS, idx, strict=True)):
            cell = row[i].strip() if i < len(row) else ""
            try:
                value = float(cell)
            except ValueError:
                value = math.nan
            if not math.isfinite(value):
                raise ScenarioError(source, col, f"row {r + 2}: {cell!r} is not a finite number")
            data[r, j] = value
    t, x, f = data[:, 0], data[:, 1], data[:, 2]
    _check_time(source, t)
    return Record(source, Trial(t, x - x[0], f))


def read_run(path: str | Path) -> Record:
    """Read a testbed run folder or ``run.rrd`` (module docstring).

    Raises:
        ScenarioError: Missing file or signal, or an unusable record.
    """
    p = Path(path)
    rrd = p / "run.rrd" if p.is_dir() else p
    source = str(rrd)
    if not rrd.is_file():
        raise ScenarioError(str(p), "run.rrd", "no such file (a run folder holds run.rrd)")
    from ..rrd import read_signals

    try:
        sig = read_signals(rrd)
    except Exception as exc:  # any reader failure is bad input
        raise ScenarioError(source, "", f"not a readable .rrd ({type(exc).__name__})") from None
    for entity in (ENC, FORCE):
        if entity not in sig:
            raise ScenarioError(source, entity, "signal missing from the recording")
    t, x = sig[ENC]
    tf, fh = sig[FORCE]
    if tf.shape != t.shape or not np.allclose(tf, t):
        raise ScenarioError(source, FORCE, "not sampled like the encoder position")
    ok = np.isfinite(x) & np.isfinite(fh)
    if not ok.all():
        raise ScenarioError(source, FORCE, "contains non-finite values")
    _check_time(source, t)
    truth = None
    if all(e in sig for e in TRUTH.values()):
        vals = {k: np.asarray(sig[e][1], dtype=float) for k, e in TRUTH.items()}
        if all(v.shape == t.shape and np.isfinite(v).all() for v in vals.values()):
            truth = vals
    return Record(source, observed_trial(t, x, fh), truth)


def observed_trial(
    time_s: np.ndarray, encoder_position_m: np.ndarray, human_force_n: np.ndarray
) -> Trial:
    """What a lab sees of a testbed run: encoder position and the force acting on the arm.

    Args:
        time_s: ``sim_time`` [s], shape ``(N,)``.
        encoder_position_m: ``signals/robot/encoder_position`` [m] (made relative to its first
            sample).
        human_force_n: ``signals/force/human`` [N]: the hand's force on the handle that the
            controller used at each tick, i.e. the sensor reading of the *previous* tick's state
            (a 1 ms sensor delay). It is shifted back by one sample, so that force and position
            belong to the same instant as a lab's simultaneous samples would, and negated: eq. 9
            wants the force acting on the arm.
    """
    fh = np.asarray(human_force_n, dtype=float)
    f_state = np.concatenate([fh[1:], fh[-1:]])
    x = np.asarray(encoder_position_m, dtype=float)
    return Trial(np.asarray(time_s, dtype=float), x - x[0], -f_state)


def read_input(path: str | Path) -> Record:
    """A CSV file, a run folder or a ``.rrd`` file, by what the path is."""
    p = Path(path)
    if p.is_dir() or p.suffix == ".rrd":
        return read_run(p)
    if not p.exists():
        raise ScenarioError(str(p), "INPUT", "no such file or run folder")
    return read_csv(p)


def write_csv(path: str | Path, columns: Sequence[tuple[str, NDArray[np.generic]]]) -> None:
    """Write named columns of equal length (NaN written as ``nan``, 10 significant digits)."""
    names = [c[0] for c in columns]
    arrays = [np.asarray(c[1]) for c in columns]
    n = arrays[0].shape[0]
    with open(path, "w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(names)
        cols = [
            a.astype(str).tolist()
            if a.dtype.kind in "iub"
            else [f"{v:.10g}" for v in a.astype(float).tolist()]
            for a in arrays
        ]
        for i in range(n):
            w.writerow([c[i] for c in cols])
