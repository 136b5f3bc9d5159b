"""Benchmark: the project's 1 kHz loop (with logging) against a bare ``mj_step`` loop.

Both run in this one process, side by side, on the same compiled model and the same number of
ticks, so the ratio is meaningful on a shared, noisy machine.  Not a test: nothing here asserts.

Usage::

    python benchmarks/bench_loop.py [--seconds 10] [--repeats 5]
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

import mujoco

from coopcarry._resources import bundled_scenarios
from coopcarry.recording import Recorder
from coopcarry.scenario import load
from coopcarry.simulation import Simulation


def bare_loop(sim: Simulation, nstep: int) -> float:
    """Seconds for ``nstep`` bare ``mj_step`` calls on the simulation's model."""
    m, d = sim.scene.model, sim.scene.data
    mujoco.mj_resetData(m, d)
    step = mujoco.mj_step
    t0 = time.perf_counter()
    for _ in range(nstep):
        step(m, d)
    return time.perf_counter() - t0


def project_loop(sim: Simulation, out: Path | None) -> float:
    """Seconds for one full run (sense, law, admittance, human, step, record [, .rrd])."""
    rec = None
    if out is not None:
        rec = Recorder(out, recording_name="bench", recording_id="bench", world_every=20)
    t0 = time.perf_counter()
    result = sim.run(rec)
    if rec is not None:
        rec.events(result.events)
        rec.close()
    elapsed = time.perf_counter() - t0
    assert result.fault is None
    return elapsed


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=10.0, help="simulated seconds per run")
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()
    path = bundled_scenarios()["exp2_proposed"]
    loaded = load(path, overrides=[f"duration_s={args.seconds}"] if args.seconds >= 10.0 else [])
    sim = Simulation(loaded.scenario)
    n = sim.nstep
    rows: dict[str, list[float]] = {"bare mj_step": [], "loop, no log": [], "loop + run.rrd": []}
    with tempfile.TemporaryDirectory() as tmp:
        for r in range(args.repeats):  # interleaved, so drifts in machine load hit all alike
            rows["bare mj_step"].append(bare_loop(sim, n))
            rows["loop, no log"].append(project_loop(sim, None))
            rows["loop + run.rrd"].append(project_loop(sim, Path(tmp) / f"r{r}.rrd"))
    bare = statistics.median(rows["bare mj_step"])
    print(
        f"{n} ticks ({sim.sc['duration_s']:g} s simulated at {1 / sim.dt_s:g} Hz), "
        f"median of {args.repeats}, mujoco {mujoco.__version__}"
    )
    for name, times in rows.items():
        med = statistics.median(times)
        print(
            f"  {name:15s} {med * 1e3:8.1f} ms  {med / n * 1e6:6.2f} us/tick  "
            f"x{med / bare:5.2f} bare"
        )


if __name__ == "__main__":
    main()
