"""Benchmark: a 64-seed ``coopcarry sweep`` of the default scenario against 64 x 14 s of bare
single-model ``mj_step``, the batched loop's cost per carry-tick against a run alone, and the
process executor's parallel efficiency from 1 to 2 workers.

Side by side in one run, interleaved over the repeats, so the ratios mean something on a shared,
noisy machine.  Not a test: nothing here asserts.

* **bare**: ``mj_step`` of the default scenario's compiled model, 64 runs of 14 001 steps each in
  MuJoCo's own C loop (``mj_step(m, d, n)``), fresh data per run: the floor of a sweep that
  steps one model per run.
* **sweep batch, --logs none / all**: the whole command in a new process (``python -m coopcarry
  sweep --seeds 64 --out DIR``), start-up, assembly, the compiled batched loop, metrics,
  ``summary.csv`` and ``stats.csv`` included; its batches stepped on every core's thread (the
  default) and on one (``--jobs 1``).  Each ratio to bare is the median of the ratios of one
  repeat, whose runs are measured one right after the other.
* **bare, in motion**: the same 64 x 14 001 single-model ``mj_step``, each run driven by the
  motor and muscle set-points a run of the default scenario recorded (seeds 1-4, replayed open
  loop from compiled code): the solver's work of a carry that moves, without any controller.
* **bare, two threads**: the 64 bare runs at rest split over two threads at once: how much of a
  second core this machine gives to two ``mj_step`` loops (2.0 on an idle, ideal machine).
* **per carry-tick**: in this process, the compiled loop of 64 runs in one model against the
  same 64 runs alone (compiled loop, one model each); loop time only.
* **loop, two batches on two threads**: the compiled loop of two 32-run batches, one after the
  other and on two threads at once: the speed-up the batch executor's threads get (against
  "bare, two threads": what the interpreter's lock and the larger models leave of a second core).
* **process 1 -> 2 workers**: ``--executor process --jobs 1`` and ``--jobs 2`` on the same sweep
  (``--logs none``); efficiency = T1 / (2 T2), and ``--jobs 2``'s ratio to bare.

Usage::

    python benchmarks/bench_sweep.py [--seeds 64] [--repeats 3]
"""

from __future__ import annotations

import argparse
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import mujoco
import numpy as np


def bare(seeds: int) -> float:
    """Seconds of ``seeds`` x 14 001 bare ``mj_step`` on the default model, fresh data each."""
    from coopcarry.api import load_scenario
    from coopcarry.assembly import assemble

    parts = assemble(load_scenario("exp2_proposed"))
    m = parts.scene.model
    t0 = time.perf_counter()
    for _ in range(seeds):
        d = mujoco.MjData(m)
        mujoco.mj_step(m, d, parts.nstep)
    return time.perf_counter() - t0


def bare_in_motion(seeds: int, setpoints: list[np.ndarray]) -> float:
    """Seconds of ``seeds`` single-model runs replaying recorded set-points, fresh data each."""
    from bench_solver import _replay

    from coopcarry.api import load_scenario
    from coopcarry.assembly import assemble
    from coopcarry.kernel import _mj_step_address

    m = assemble(load_scenario("exp2_proposed")).scene.model
    step = _mj_step_address()
    t0 = time.perf_counter()
    for i in range(seeds):
        d = mujoco.MjData(m)
        _replay(step, m._address, d._address, d.ctrl, setpoints[i % len(setpoints)])
    return time.perf_counter() - t0


def bare_two_threads(seeds: int) -> float:
    """Seconds of :func:`bare` split over two threads running at once."""
    import threading

    half = [seeds // 2, seeds - seeds // 2]
    threads = [threading.Thread(target=bare, args=(h,)) for h in half]
    t0 = time.perf_counter()
    for th in threads:
        th.start()
    for th in threads:
        th.join()
    return time.perf_counter() - t0


def sweep(seeds: int, *extra: str) -> float:
    """Wall seconds of a whole ``coopcarry sweep`` command in a new process."""
    out = Path(tempfile.mkdtemp(prefix="bench-sweep-"))
    try:
        t0 = time.perf_counter()
        subprocess.run(
            [sys.executable, "-m", "coopcarry", "sweep", "--seeds", str(seeds), "--out",
             str(out / "s"), *extra],
            check=True, capture_output=True, env={**os.environ},
        )  # fmt: skip
        return time.perf_counter() - t0
    finally:
        shutil.rmtree(out, ignore_errors=True)


def loops(seeds: int) -> tuple[float, float]:
    """Loop seconds of ``seeds`` runs batched in one model and of the same runs alone."""
    from coopcarry.api import load_scenario, resolve_scenario_path
    from coopcarry.assembly import assemble
    from coopcarry.batch import BatchSimulation, combined_parts
    from coopcarry.kernel import SingleKernel
    from coopcarry.simulation import Simulation

    path = resolve_scenario_path("exp2_proposed")
    loaded = [load_scenario(path, seed=s) for s in range(1, seeds + 1)]
    parts = [assemble(ld) for ld in loaded]
    sim = BatchSimulation(combined_parts(loaded, parts))
    t0 = time.perf_counter()
    sim.run([[] for _ in parts])
    t_batch = time.perf_counter() - t0
    t_alone = 0.0
    for ld in loaded:
        p = assemble(ld)
        s = Simulation(p, kernel=SingleKernel(p))
        t0 = time.perf_counter()
        s.run([])
        t_alone += time.perf_counter() - t0
    return t_batch, t_alone


def loops_two_threads(seeds: int) -> tuple[float, float]:
    """Loop seconds of two batches of ``seeds / 2`` runs, one after the other and on two threads."""
    import threading

    from coopcarry.api import load_scenario, resolve_scenario_path
    from coopcarry.assembly import assemble
    from coopcarry.batch import BatchSimulation, combined_parts

    path = resolve_scenario_path("exp2_proposed")
    half = seeds // 2
    sims = []
    for first in (1, half + 1):
        loaded = [load_scenario(path, seed=s) for s in range(first, first + half)]
        sims.append(BatchSimulation(combined_parts(loaded, [assemble(ld) for ld in loaded])))
    t0 = time.perf_counter()
    for sim in sims:
        sim.run([[] for _ in sim.parts])
    t_seq = time.perf_counter() - t0
    threads = [threading.Thread(target=sim.run, args=([[] for _ in sim.parts],)) for sim in sims]
    t0 = time.perf_counter()
    for th in threads:
        th.start()
    for th in threads:
        th.join()
    return t_seq, time.perf_counter() - t0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0] if __doc__ else None)
    ap.add_argument("--seeds", type=int, default=64)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args(argv)
    n = args.seeds
    from bench_solver import recorded_setpoints

    sweep(2)  # compile the kernels and warm the caches once, outside the timings
    setpoints = recorded_setpoints()
    bare_in_motion(1, setpoints)  # compile the replay loop
    names = ("bare", "motion", "two", "none", "none1", "all", "batch", "alone", "seq", "par",
             "jobs1", "jobs2")  # fmt: skip
    res: dict[str, list[float]] = {k: [] for k in names}
    for _ in range(args.repeats):
        res["bare"].append(bare(n))
        res["motion"].append(bare_in_motion(n, setpoints))
        res["two"].append(bare_two_threads(n))
        res["none"].append(sweep(n, "--logs", "none"))
        res["none1"].append(sweep(n, "--logs", "none", "--jobs", "1"))
        res["all"].append(sweep(n, "--logs", "all"))
        tb, ta = loops(n)
        res["batch"].append(tb)
        res["alone"].append(ta)
        ts, tp = loops_two_threads(n)
        res["seq"].append(ts)
        res["par"].append(tp)
        res["jobs1"].append(sweep(n, "--logs", "none", "--executor", "process", "--jobs", "1"))
        res["jobs2"].append(sweep(n, "--logs", "none", "--executor", "process", "--jobs", "2"))
    med = {k: statistics.median(v) for k, v in res.items()}
    ticks = n * 14_001
    print(f"{n} seeds of exp2_proposed (14 001 ticks each), median of {args.repeats}:")
    us = 1e6 * med["bare"] / ticks
    print(f"  bare single-model mj_step     {med['bare']:7.2f} s  ({us:.2f} us/step)")
    mot = statistics.median(x / b for x, b in zip(res["motion"], res["bare"], strict=True))
    print(
        f"  ... in motion (replayed)      {med['motion']:7.2f} s  "
        f"({1e6 * med['motion'] / ticks:.2f} us/step) = {mot:.2f} x bare"
    )
    two = statistics.median(b / x for x, b in zip(res["two"], res["bare"], strict=True))
    print(f"  ... at rest on two threads    {med['two']:7.2f} s  = a speed-up of {two:.2f}")
    for k, label in (("none", "sweep batch --logs none"), ("none1", "  ... --jobs 1 (one thread)"),
                     ("all", "sweep batch --logs all")):  # fmt: skip
        ratio = statistics.median(x / b for x, b in zip(res[k], res["bare"], strict=True))
        rm = statistics.median(x / b for x, b in zip(res[k], res["motion"], strict=True))
        print(f"  {label:28s}  {med[k]:7.2f} s  = {ratio:.2f} x bare ({rm:.2f} x in motion)")
    print(
        f"  loop, {n} in one model         {med['batch']:7.2f} s  "
        f"({1e6 * med['batch'] / ticks:.2f} us per carry-tick)"
    )
    print(
        f"  loop, {n} alone (compiled)     {med['alone']:7.2f} s  "
        f"({1e6 * med['alone'] / ticks:.2f} us per carry-tick); batch/alone "
        f"{med['batch'] / med['alone']:.2f}"
    )
    par = statistics.median(s / p for s, p in zip(res["seq"], res["par"], strict=True))
    print(
        f"  loop, 2 x {n // 2} on two threads      {med['par']:7.2f} s  = a speed-up of {par:.2f} "
        f"over one after the other ({med['seq']:.2f} s)"
    )
    eff = med["jobs1"] / (2 * med["jobs2"])
    r2 = statistics.median(x / b for x, b in zip(res["jobs2"], res["bare"], strict=True))
    print(
        f"  process --jobs 1 / 2           {med['jobs1']:7.2f} s / {med['jobs2']:.2f} s: "
        f"parallel efficiency {100 * eff:.0f} %; --jobs 2 = {r2:.2f} x bare"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
