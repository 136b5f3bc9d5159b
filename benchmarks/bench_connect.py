"""Benchmark: cost of ``--connect`` when no viewer listens (and when a loopback receiver does).

Runs the default scenario in-process, interleaved: file only, ``--connect`` to a closed loopback
port, and (with ``--receiver``) ``--connect`` to a headless ``rerun --save`` receiver.
Not a test: nothing here asserts.

Usage::

    python benchmarks/bench_connect.py [--repeats 5] [--receiver]
"""

from __future__ import annotations

import argparse
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from coopcarry._resources import bundled_scenarios
from coopcarry.recording import viewer_listening
from coopcarry.runner import execute
from coopcarry.scenario import load


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--receiver", action="store_true", help="also stream to a loopback receiver")
    args = ap.parse_args()
    loaded = load(bundled_scenarios()["exp2_proposed"])
    closed = f"rerun+http://127.0.0.1:{_free_port()}/proxy"
    modes: dict[str, str | None] = {"file only": None, "--connect, no viewer": closed}
    proc = None
    with tempfile.TemporaryDirectory() as tmp:
        if args.receiver:
            port = _free_port()
            rerun = Path(sys.executable).with_name("rerun")
            proc = subprocess.Popen(
                [
                    str(rerun),
                    "--bind",
                    "127.0.0.1",
                    "--port",
                    str(port),
                    "--save",
                    str(Path(tmp) / "copy.rrd"),
                ],
                stdout=subprocess.DEVNULL,
                stderr=subprocess.DEVNULL,
            )
            url = f"rerun+http://127.0.0.1:{port}/proxy"
            while not viewer_listening(url):
                time.sleep(0.05)
            modes["--connect, loopback receiver"] = url
        times: dict[str, list[float]] = {m: [] for m in modes}
        try:
            for r in range(args.repeats):
                for mode, url in modes.items():
                    t0 = time.perf_counter()
                    execute(loaded, Path(tmp) / f"{r}-{len(times[mode])}", connect_url=url)
                    times[mode].append(time.perf_counter() - t0)
        finally:
            if proc is not None:
                proc.terminate()
    base = statistics.median(times["file only"])
    for mode, ts in times.items():
        med = statistics.median(ts)
        print(f"{mode:30s} {med * 1e3:7.1f} ms  ({(med - base) * 1e3:+6.1f} ms vs file only)")


if __name__ == "__main__":
    main()
