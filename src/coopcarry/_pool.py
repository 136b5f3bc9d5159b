"""Local worker processes that share the machine's cores instead of fighting over them."""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator

#: The thread-count variables of the BLAS libraries numpy and scipy may be built with.
BLAS_THREAD_VARIABLES = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")


@contextlib.contextmanager
def one_blas_thread_per_worker() -> Iterator[None]:
    """Inside the block, processes started (spawned) get one BLAS thread each, unless the user
    set the count: ``N`` workers on ``N`` cores, each with a BLAS pool as wide as the machine,
    run ``N^2`` threads on ``N`` cores (measured: the reproduction's identification stage took
    94 s on 2 workers of 2 cores, 49 s with one BLAS thread each).  This process's own BLAS,
    started already, is not affected."""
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
