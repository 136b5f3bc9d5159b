"""Local worker processes that share the machine's cores instead of fighting over them."""

from __future__ import annotations

import contextlib
import multiprocessing as mp
import os
import sys
from collections.abc import Callable, Iterator
from multiprocessing.context import BaseContext
from typing import Any, TypeVar

T = TypeVar("T")

#: The thread-count variables of the BLAS libraries numpy and scipy may be built with.
BLAS_THREAD_VARIABLES = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")


@contextlib.contextmanager
def one_blas_thread_per_worker() -> Iterator[None]:
    """Inside the block, processes started (spawned, or the fork server) get one BLAS thread
    each, unless the user set the count: ``N`` workers on ``N`` cores, each with a BLAS pool as
    wide as the machine, run ``N^2`` threads on ``N`` cores (measured: the reproduction's
    identification stage took 94 s on 2 workers of 2 cores, 49 s with one BLAS thread each).
    This process's own BLAS, started already, is not affected."""
    saved = {k: os.environ.get(k) for k in BLAS_THREAD_VARIABLES}
    for k in BLAS_THREAD_VARIABLES:
        os.environ.setdefault(k, "1")
    try:
        yield
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


#: The module the fork server imports before forking workers (:mod:`coopcarry._preload`).
PRELOAD_MODULE = "coopcarry._preload"
#: Set for the fork server only: the folder of this process's ``coopcarry`` package, which the
#: server's own must be for its preloaded modules to be kept (:mod:`coopcarry._preload`).
PACKAGE_VARIABLE = "COOPCARRY_PRELOAD_PACKAGE"

#: The process ids of the fork servers this module started (a server that is not one of them
#: belongs to someone else in this process: its workers are not made for coopcarry).
_OUR_SERVERS: set[int] = set()


def package_dir() -> str:
    """The folder of this ``coopcarry`` package, absolute (what the fork server's must be)."""
    return os.path.dirname(os.path.abspath(__file__))


def _server_pid() -> int | None:
    """The process id of this process's fork server, or ``None`` when none was started."""
    from multiprocessing import forkserver

    pid = getattr(getattr(forkserver, "_forkserver", None), "_forkserver_pid", None)
    return pid if isinstance(pid, int) else None


def worker_context() -> BaseContext:
    """The start method of local worker processes, with the fork server started when it is
    ``forkserver``: that on Linux, ``spawn`` elsewhere and where this process already runs a
    fork server that coopcarry did not start.

    The fork server is one plain process, started with one BLAS thread (see
    :func:`one_blas_thread_per_worker`) and no other thread, that imports coopcarry's run
    modules once (:mod:`coopcarry._preload`); each worker is a fork of it with them imported,
    where a spawned worker imports everything itself (0.6-1 s in every worker of every pool,
    after this process's own imports).  Workers share no state with this process either way:
    their work comes pickled, with this process's ``sys.path`` and working folder, and
    :func:`in_environment` gives each task this process's environment.  The server lives as
    long as this process, with the modules of the moment it started: code edited since
    reaches the workers of a new Python process.  It keeps its preloaded coopcarry only when it
    is this process's (the same package folder); otherwise its workers import coopcarry from
    this process's ``sys.path``, as spawned ones do.  macOS, where the system frameworks are
    not safe to fork, and Windows, which has no fork, spawn.
    """
    if sys.platform != "linux" or "forkserver" not in mp.get_all_start_methods():
        return mp.get_context("spawn")
    pid = _server_pid()
    if pid is not None and pid not in _OUR_SERVERS:
        return mp.get_context("spawn")
    from multiprocessing import forkserver

    ctx = mp.get_context("forkserver")
    ctx.set_forkserver_preload([PRELOAD_MODULE])
    saved = os.environ.get(PACKAGE_VARIABLE)
    os.environ[PACKAGE_VARIABLE] = package_dir()
    try:
        with one_blas_thread_per_worker():
            forkserver.ensure_running()  # returns at once when it runs already
    finally:
        if saved is None:
            os.environ.pop(PACKAGE_VARIABLE, None)
        else:
            os.environ[PACKAGE_VARIABLE] = saved
    pid = _server_pid()
    if pid is not None:
        _OUR_SERVERS.add(pid)
    return ctx


def start_workers_early() -> None:
    """Start the fork server now (:func:`worker_context`), so it imports coopcarry while this
    process parses its input; without this call the first pool starts it."""
    worker_context()


def in_environment(env: dict[str, str], fn: Callable[..., T], *args: Any) -> T:
    """``fn(*args)`` in a worker, with the environment ``env`` of the process that sent it.

    A worker forked from the fork server has the server's environment, which is the sending
    process's of the moment the server started: a variable set since (``COOPCARRY_KERNEL``,
    say) would not reach it.  A spawned worker has it already; this makes both the same for
    what is read while the task runs.  What a library read when the server imported it (BLAS
    thread counts, ``NUMBA_*``) keeps the server's value."""
    if os.environ != env:
        os.environ.clear()
        os.environ.update(env)
    return fn(*args)
