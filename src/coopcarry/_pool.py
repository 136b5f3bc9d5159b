"""Local worker processes that share the machine's cores instead of fighting over them."""

from __future__ import annotations

import contextlib
import multiprocessing as mp
import os
from collections.abc import Iterator
from multiprocessing.context import BaseContext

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


def worker_context() -> BaseContext:
    """The start method of local worker processes: ``forkserver`` where the platform has it,
    ``spawn`` elsewhere (Windows).

    The fork server is one plain process (one thread: started with one BLAS thread, see
    :func:`one_blas_thread_per_worker`) that imports coopcarry's run modules once
    (:mod:`coopcarry._preload`); each worker is a fork of it with them imported, where a
    spawned worker imports everything itself (0.6-1 s in every worker of every pool, after
    this process's own imports).  Workers share no state with this process either way: their
    work comes pickled, with this process's ``sys.path``, working folder and (see
    :func:`coopcarry.sweep.run_process`) environment, as spawned workers get them.  The server
    lives as long as this process, with the modules of the moment it started: code edited
    since reaches the workers of a new Python process.
    """
    if "forkserver" not in mp.get_all_start_methods():
        return mp.get_context("spawn")
    ctx = mp.get_context("forkserver")
    ctx.set_forkserver_preload([PRELOAD_MODULE])
    return ctx


def start_workers_early() -> None:
    """Start the fork server now, so it imports coopcarry while this process parses its input.

    Without this call the first pool starts it.  Either way it is started inside
    :func:`one_blas_thread_per_worker` (its workers inherit its environment)."""
    if worker_context().get_start_method() != "forkserver":
        return
    from multiprocessing import forkserver

    with one_blas_thread_per_worker():
        forkserver.ensure_running()
