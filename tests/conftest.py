"""Shared fixtures: paths of the repository's bundled data and a CLI runner."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
from hypothesis import settings

# One BLAS thread per process, set before numpy loads (pytest and hypothesis do not load it),
# here and in the CLI subprocesses, which inherit it. The suite's linear algebra is small (least
# squares of a few columns), where OpenBLAS's threads cost more than they give on a busy
# machine, and pytest-xdist already runs one worker per core. Measured on 2 loaded cores: an
# 18-trial identification 35 s, against 51 s with OpenBLAS's default threads.
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

# Property tests (tests/unit/test_properties.py): the same generated inputs on every run, no
# example database on disk, no per-example deadline (a shared CI machine is noisy).
settings.register_profile("coopcarry", derandomize=True, database=None, deadline=None)
settings.load_profile("coopcarry")

ROOT = Path(__file__).resolve().parent.parent
SCENARIOS = ROOT / "scenarios"
MODELS = ROOT / "models"


def run_cli(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess[str]:
    """Run ``python -m coopcarry ARGS`` in a subprocess (the installed or src package).

    With ``COOPCARRY_TEST_CLI_IN_PROCESS=1`` (set by ``scripts/mutation.sh``) the same
    ``coopcarry.cli.main`` runs in this process instead, its output captured and an uncaught
    exception printed as a traceback with exit code 1, as the interpreter would: mutmut's
    mutants live in this process, and a subprocess would neither see them nor be counted.
    """
    if os.environ.get("COOPCARRY_TEST_CLI_IN_PROCESS") == "1":
        return _run_cli_in_process(list(args), cwd)
    return subprocess.run(
        [sys.executable, "-m", "coopcarry", *args],
        capture_output=True,
        text=True,
        cwd=cwd,
        env=_src_env(),
        timeout=300,
        check=False,
    )


def run_python(code: str, *args: str) -> subprocess.CompletedProcess[str]:
    """Run ``python -c CODE ARGS`` in a fresh interpreter that imports the src package (what a
    new process imports: the tests of which modules a command loads)."""
    return subprocess.run(
        [sys.executable, "-c", code, *args],
        capture_output=True,
        text=True,
        env=_src_env(),
        timeout=300,
        check=False,
    )


def _src_env() -> dict[str, str]:
    """This environment with ``src`` first on ``PYTHONPATH``."""
    env = dict(os.environ)
    src = str(ROOT / "src")
    env["PYTHONPATH"] = src + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    return env


def _run_cli_in_process(args: list[str], cwd: Path | None) -> subprocess.CompletedProcess[str]:
    """``coopcarry.cli.main(args)`` in this process, as :func:`run_cli` reports a subprocess."""
    import contextlib
    import io
    import traceback

    from coopcarry.cli import main

    out, err = io.StringIO(), io.StringIO()
    here = os.getcwd()
    try:
        if cwd is not None:
            os.chdir(cwd)
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            try:
                code = main(args)
            except SystemExit as exc:  # argparse's usage errors, --help
                code = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
            except Exception:
                traceback.print_exc()
                code = 1
    finally:
        os.chdir(here)
    return subprocess.CompletedProcess(["coopcarry", *args], code, out.getvalue(), err.getvalue())


@pytest.fixture
def cli():
    return run_cli
