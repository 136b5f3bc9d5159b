"""Run one scenario into a run folder: ``run.rrd``, ``metrics.json``, ``scenario.toml``.

``metrics.json`` is written last and atomically, only for a run that completed: a folder with a
``run.rrd`` but no ``metrics.json`` is a run that faulted (its ``.rrd`` holds everything up to the
fault and the fault as an ``events`` entry).
"""

from __future__ import annotations

import json
import os
import platform
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from . import channels as ch
from .metrics import compute_metrics, metrics_document
from .scenario import LoadedScenario, to_toml


def versions() -> dict[str, str]:
    """Versions of coopcarry and the libraries that shape its numbers."""
    import mujoco
    import numpy
    import rerun

    from . import __version__

    return {
        "coopcarry": __version__,
        "mujoco": mujoco.__version__,
        "rerun_sdk": rerun.__version__,
        "numpy": numpy.__version__,
        "python": platform.python_version(),
    }


@dataclass
class RunOutcome:
    """Where a run went and how it ended."""

    out_dir: Path
    metrics: dict[str, Any] | None
    fault: str | None
    wall_time_s: float
    streamed: bool = False
    stream_complete: bool = False


def execute(loaded: LoadedScenario, out_dir: Path, *, connect_url: str | None = None) -> RunOutcome:
    """Simulate ``loaded`` and write the run folder ``out_dir`` (created if missing).

    Args:
        loaded: The validated scenario.
        out_dir: Run folder.
        connect_url: Also stream to the Rerun viewer at this gRPC URL, if one listens there.
    """
    import time

    from .recording import Recorder
    from .simulation import Simulation

    sc = loaded.scenario
    source = str(loaded.path) + (" (with --set)" if loaded.overrides else "")
    sim = Simulation(sc, scenario_dir=loaded.path.parent, source=source)  # may raise
    out_dir.mkdir(parents=True, exist_ok=True)
    metrics_path = out_dir / "metrics.json"
    metrics_path.unlink(missing_ok=True)  # never leave an older run's metrics beside a new log
    (out_dir / "scenario.toml").write_text(
        f"# Resolved scenario of this run (source: {loaded.path}"
        + (f"; --set {' '.join(loaded.overrides)}" if loaded.overrides else "")
        + ")\n"
        + to_toml(sc)
    )
    vers = versions()
    digest = loaded.sha256
    recorder = Recorder(
        out_dir / "run.rrd",
        recording_name=f"{sc['name']} (seed {sc['seed']})",
        recording_id=f"{digest}:{sc['seed']}",
        world_every=round(1.0 / (sc["log"]["world_rate_hz"] * sim.dt_s)),
        connect_url=connect_url,
        human_leads=sc["plan"]["leader"] == "human",
    )
    recorder.property(
        "scenario",
        name=sc["name"],
        seed=sc["seed"],
        sha256=digest,
        toml=to_toml(sc),
        source=str(loaded.path),
    )
    recorder.property("versions", **vers)
    recorder.property("subject", **sim.subject.as_dict())
    recorder.property(
        "run",
        control_period_s=sim.dt_s,
        leader=sc["plan"]["leader"],
        law=sc["robot"]["impedance"]["law"],
    )
    t0 = time.perf_counter()
    try:
        result = sim.run(recorder)
    finally:
        wall = time.perf_counter() - t0
    recorder.events(result.events)
    if result.fault is not None:
        recorder.close()
        return RunOutcome(
            out_dir, None, str(result.fault), wall, recorder.live, recorder.live_complete
        )
    rec = result.record
    body = compute_metrics(
        time_s=ch.seconds(ch.time_ns(rec[:, ch.T])),  # exactly the times stored in run.rrd
        object_x_m=rec[:, ch.OBJ_X],
        object_v_mps=rec[:, ch.OBJ_V],
        ref_x_m=rec[:, ch.REF_X],
        ref_v_mps=rec[:, ch.REF_V],
        human_force_n=rec[:, ch.F_HUMAN_TRUE],
        plan=result.plan,
    )
    metrics = metrics_document(
        scenario=sc, scenario_sha256=digest, subject=sim.subject.name, versions=vers, body=body
    )
    text = json.dumps(metrics, indent=2, sort_keys=False)
    recorder.property("metrics", json=text)
    recorder.close()
    tmp = metrics_path.with_suffix(".json.tmp")
    tmp.write_text(text + "\n")
    os.replace(tmp, metrics_path)
    return RunOutcome(out_dir, metrics, None, wall, recorder.live, recorder.live_complete)
