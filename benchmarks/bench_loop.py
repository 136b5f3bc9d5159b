"""Benchmark: the project's 1 kHz loop (with logging) against a bare ``mj_step`` loop, and what
each part of a tick costs.

Everything runs in this one process, side by side, interleaved over the repeats, on the same
compiled model and the same number of ticks, so the ratios mean something on a shared, noisy
machine.  Not a test: nothing here asserts.

Parts are timed in isolation over the same number of ticks with the inputs of a real run: the
law (one evaluation, the loop makes three per tick), the admittance step (RK4 with its three law
evaluations), the controller (state machine + admittance), the human arm, the role (controller +
arm + its record row), the block work of the loop (inputs, record composition) and the log.

Usage::

    python benchmarks/bench_loop.py [--scenario exp2_proposed] [--seconds 10] [--repeats 5]
"""

from __future__ import annotations

import argparse
import os
import statistics
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import mujoco
import numpy as np

from coopcarry.api import load_scenario
from coopcarry.assembly import assemble
from coopcarry.recording import Recorder
from coopcarry.simulation import Simulation


def bare_loop(ls, nstep: int) -> float:
    """Seconds for ``nstep`` bare ``mj_step`` calls on the scenario's compiled model."""
    parts = assemble(ls)
    m, d = parts.scene.model, parts.scene.data
    mujoco.mj_resetData(m, d)
    step = mujoco.mj_step
    t0 = time.perf_counter()
    for _ in range(nstep):
        step(m, d)
    return time.perf_counter() - t0


def project_loop(ls, out: Path | None, *, kernel: str = "python") -> float:
    """Seconds for one full run (sense, role, step, record [, run.rrd]) after assembly.

    ``kernel``: ``"python"`` or ``"compiled"`` (the numba loop, compiled before timing).
    """
    parts = assemble(ls)
    k: object = "python"
    if kernel == "compiled":
        from coopcarry.kernel import kernel_for

        os.environ["COOPCARRY_KERNEL"] = "compiled"
        k = kernel_for(parts)
        assert k is not None
    rec = None
    if out is not None:
        info = parts.info
        rec = Recorder(
            out,
            recording_name="bench",
            recording_id="bench",
            world_every=round(1.0 / (info.world_rate_hz * info.control_period_s)),
            human_leads=info.human_leads,
        )
    t0 = time.perf_counter()
    result = Simulation(parts, kernel=k).run([rec.send] if rec is not None else [])
    if rec is not None:
        rec.events(result.events)
        rec.close()
    elapsed = time.perf_counter() - t0
    assert result.fault is None
    return elapsed


def part_costs(ls, n: int) -> dict[str, float]:
    """Seconds for ``n`` ticks of each part alone."""
    out: dict[str, float] = {}

    def timed(name: str, fn: Callable[[], object]) -> None:
        t0 = time.perf_counter()
        fn()
        out[name] = time.perf_counter() - t0

    parts = assemble(ls)
    role = parts.role
    force = np.where((np.arange(n) // 500) % 2 == 1, 3.0, 0.0).tolist()  # move / rest
    if parts.info.human_leads:
        ctl = role.controller
        law = ctl.law.damping_stiffness
        timed("law (1 evaluation)", lambda: [law(j * 1e-3, 0.0, 0.0, 0.0) for j in range(n)])
        from coopcarry.admittance import Admittance

        adm = Admittance(mass_kg=ctl.adm.mass_kg, dt_s=ctl.adm.dt_s)
        timed("admittance (RK4, 3 laws)", lambda: [adm.step(force[j], law, 0.1) for j in range(n)])
        parts = assemble(ls)
        ctl = parts.role.controller
        timed(
            "controller (Fig. 15 + adm.)", lambda: [ctl.step(j * 1e-3, force[j]) for j in range(n)]
        )
        arm = parts.role.arm
        parts.role.begin_block(0, n)
        timed("human arm", lambda: [arm.step(j, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0) for j in range(n)])
    parts = assemble(ls)
    role = parts.role
    timed("role inputs (per block)", lambda: role.begin_block(0, n))
    tick = role.tick
    timed(
        "role tick (robot + human + row)",
        lambda: [tick(j, j * 1e-3, 0.0, 0.0, 0.0, 0.0, force[j], 0.0) for j in range(n)],
    )
    timed("role record (per block)", role.end_block)
    sensor = parts.sensor
    timed(
        "sensor noise (per block)",
        lambda: sensor.axial_noise(sensor.draw_noise(parts.sensor_rng, n)),
    )
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="exp2_proposed", help="bundled name or TOML file")
    ap.add_argument("--seconds", type=float, default=10.0, help="simulated seconds per run")
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()
    ls = load_scenario(args.scenario, overrides={"duration_s": args.seconds})
    n = assemble(ls).nstep
    rows: dict[str, list[float]] = {
        "bare mj_step": [],
        "loop, no log": [],
        "loop + run.rrd": [],
        "compiled loop, no log": [],
        "compiled loop + run.rrd": [],
    }
    with tempfile.TemporaryDirectory() as tmp:
        project_loop(ls, None, kernel="compiled")  # compile (or load the cache) before timing
        for r in range(args.repeats):  # interleaved, so drifts in machine load hit all alike
            rows["bare mj_step"].append(bare_loop(ls, n))
            rows["loop, no log"].append(project_loop(ls, None))
            rows["loop + run.rrd"].append(project_loop(ls, Path(tmp) / f"r{r}.rrd"))
            rows["compiled loop, no log"].append(project_loop(ls, None, kernel="compiled"))
            rows["compiled loop + run.rrd"].append(
                project_loop(ls, Path(tmp) / f"c{r}.rrd", kernel="compiled")
            )
    bare = statistics.median(rows["bare mj_step"])
    print(
        f"{args.scenario}: {n} ticks ({args.seconds:g} s simulated), median of {args.repeats}, "
        f"mujoco {mujoco.__version__}"
    )
    for name, times in rows.items():
        med = statistics.median(times)
        print(
            f"  {name:32s} {med * 1e3:8.1f} ms  {med / n * 1e6:6.2f} us/tick  "
            f"x{med / bare:5.2f} bare  real-time factor {args.seconds / med:6.0f}"
        )
    print("parts alone (per tick):")
    costs: dict[str, list[float]] = {}
    for _ in range(args.repeats):
        for k, v in part_costs(ls, n).items():
            costs.setdefault(k, []).append(v)
    for name, times in costs.items():
        med = statistics.median(times)
        print(f"  {name:32s} {med / n * 1e6:6.2f} us/tick  x{med / bare:5.2f} bare")
    log = statistics.median(rows["loop + run.rrd"]) - statistics.median(rows["loop, no log"])
    print(f"  {'log (run.rrd), by difference':32s} {log / n * 1e6:6.2f} us/tick")
    tick = statistics.median(rows["compiled loop, no log"]) - bare
    print(f"  {'compiled tick minus mj_step':32s} {tick / n * 1e6:6.2f} us/tick")


if __name__ == "__main__":
    main()
