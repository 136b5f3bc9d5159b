"""Local worker processes (``coopcarry._pool``): forked from a fork server that imported
coopcarry once, yet as independent of the sweeping process as spawned ones."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

import coopcarry
from coopcarry import _pool

LINUX = sys.platform == "linux"


def _python(code: str, *, env: dict[str, str] | None = None) -> str:
    """Run ``code`` in a new interpreter; its standard output, stripped."""
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         env=env, check=True, timeout=120)  # fmt: skip
    return out.stdout.strip()


def _reports_worker(tasks):
    from coopcarry.sweep import PointResult

    seen = {"env": dict(os.environ), "preloaded": "coopcarry._preload" in sys.modules,
            "package": coopcarry.__file__}  # fmt: skip
    return [PointResult(t.point.id, "complete", json.dumps(seen)) for t in tasks]


def test_workers_run_in_the_environment_of_the_sweep_not_of_their_fork_server(monkeypatch):
    """The fork server keeps the environment it started with; a variable set (or removed) since
    reaches the workers as it reaches spawned ones (COOPCARRY_KERNEL chooses the loop).  The
    workers are forks of coopcarry's server (the preload is there) running this coopcarry."""
    from multiprocessing import forkserver

    from coopcarry.sweep import Point, Task, run_process

    if _pool._server_pid() is not None:  # a fresh server, whatever ran before in this session
        forkserver._forkserver._stop()
    monkeypatch.setenv("COOPCARRY_TEST_SERVER_ONLY", "1")
    _pool.start_workers_early()
    monkeypatch.delenv("COOPCARRY_TEST_SERVER_ONLY")
    monkeypatch.setenv("COOPCARRY_KERNEL", "python")
    tasks = [Task("x.toml", {}, Point(f"p{s}", {}, s), "/nonexistent", False) for s in (1, 2)]
    got = {}
    run_process([[t] for t in tasks], 2, lambda r: got.__setitem__(r.id, r),
                work=_reports_worker)  # fmt: skip
    with _pool.one_blas_thread_per_worker():
        expected = dict(os.environ)
    assert len(got) == 2
    for r in got.values():
        seen = json.loads(r.reason)
        assert seen["env"]["COOPCARRY_KERNEL"] == "python"
        assert "COOPCARRY_TEST_SERVER_ONLY" not in seen["env"]
        assert seen["env"] == expected
        assert seen["package"] == coopcarry.__file__
        assert seen["preloaded"] is LINUX  # forked from the preloaded server on Linux only


def _threads_after_a_matrix_product() -> int:
    import numpy as np

    a = np.ones((400, 400))
    float((a @ a).sum())  # BLAS starts its thread pool, as wide as the environment allows
    return int(open("/proc/self/status").read().split("Threads:")[1].split()[0])


@pytest.mark.skipif(not LINUX, reason="reads /proc; the fork server is used on Linux only")
def test_workers_get_one_blas_thread_even_when_blas_would_start_more(monkeypatch):
    """Workers inherit the BLAS thread count the fork server's numpy read when it started: the
    server must start with one BLAS thread each, or N workers run N x cores threads (here:
    2 BLAS threads in each of 2 workers without it)."""
    from concurrent.futures import ProcessPoolExecutor
    from multiprocessing import forkserver

    for k in _pool.BLAS_THREAD_VARIABLES:
        monkeypatch.delenv(k, raising=False)
    if _pool._server_pid() is not None:
        forkserver._forkserver._stop()
    ctx = _pool.worker_context()
    with ProcessPoolExecutor(1, mp_context=ctx) as ex:
        threads = ex.submit(_threads_after_a_matrix_product).result()
    assert ctx.get_start_method() == "forkserver"
    assert threads == 1


@pytest.mark.skipif(not LINUX, reason="the fork server is used on Linux only")
def test_the_preload_keeps_only_the_senders_coopcarry():
    """The server imports coopcarry from its own sys.path; when that is not the package the
    sweeping process runs, it keeps no coopcarry module (the workers import the sender's),
    and it never imports rerun (whose recorder starts threads)."""
    code = (
        "import sys\n"
        "try:\n"
        "    import coopcarry._preload\n"
        "except ImportError:  # as the fork server does\n"
        "    pass\n"
        "print('coopcarry.batch' in sys.modules, 'coopcarry' in sys.modules, "
        "'rerun' in sys.modules)\n"
    )
    here = os.path.dirname(os.path.abspath(coopcarry.__file__))  # the package this test runs
    for package, expected in ((here, "True True False"), ("/nonexistent", "False False False")):
        env = {**os.environ, _pool.PACKAGE_VARIABLE: package}
        assert _python(code, env=env) == expected, package
    env = {k: v for k, v in os.environ.items() if k != _pool.PACKAGE_VARIABLE}
    assert _python(code, env=env) == "False False False"  # unknown sender: keep nothing


@pytest.mark.skipif(not LINUX, reason="the fork server is used on Linux only")
def test_forks_of_the_server_draw_different_global_random_numbers():
    """Spawned workers seed numpy's global random state each on import; forks of one server
    would share its sequence unless reseeded."""
    code = (
        "import os, coopcarry._preload, numpy as np\n"
        "draws = []\n"
        "for _ in range(2):\n"
        "    r, w = os.pipe()\n"
        "    if os.fork() == 0:\n"
        "        os.write(w, repr(np.random.random()).encode()); os._exit(0)\n"
        "    os.close(w); draws.append(os.read(r, 64).decode()); os.wait()\n"
        "print(draws[0] != draws[1])\n"
    )
    assert _python(code, env={**os.environ, _pool.PACKAGE_VARIABLE: _pool.package_dir()}) == "True"


@pytest.mark.skipif(not LINUX, reason="the fork server is used on Linux only")
def test_a_fork_server_started_by_someone_else_is_not_used():
    """One fork server per process: one its owner started (without coopcarry's preload and
    one-BLAS-thread environment) is left to its owner, and coopcarry's workers are spawned."""
    code = (
        "import os, multiprocessing as mp\n"
        "from concurrent.futures import ProcessPoolExecutor\n"
        "from coopcarry import _pool\n"
        "first = _pool.worker_context().get_start_method()\n"
        "print(first, _pool.worker_context().get_start_method())\n"
    )
    assert _python(code) == "forkserver forkserver"  # its own server, used again
    foreign = (
        "import os, multiprocessing as mp\n"
        "from concurrent.futures import ProcessPoolExecutor\n"
        "with ProcessPoolExecutor(1, mp_context=mp.get_context('forkserver')) as ex:\n"
        "    ex.submit(os.getpid).result()\n"
        "from coopcarry import _pool\n"
        "print(_pool.worker_context().get_start_method())\n"
    )
    assert _python(foreign) == "spawn"
