"""What the local worker processes' fork server imports once, before it forks any worker.

Imported by the fork server (:func:`coopcarry._pool.worker_context`), never by a run: the
modules a sweep's or a study's worker needs (scenario schema, assembly, scene, the batched
loop and numba, metrics, identification), so every worker forked from the server starts with
them imported instead of paying 0.6-1 s of imports each, after this process's own.  Imports
only: nothing runs here (no MuJoCo model, no compiled code loaded), so the server stays a
plain process with one thread to fork from; each worker loads the compiled loop it uses
(0.4 s, in parallel on the workers).  An import failing here fails again, with its message,
in the worker that needs it.
"""

from __future__ import annotations

import contextlib

with contextlib.suppress(ImportError):
    from . import assembly, batch, metrics, runner, sweep  # noqa: F401
    from .identification import ensemble, pipeline, scoring  # noqa: F401
with contextlib.suppress(ImportError):  # numba is optional for a run, not for the batch
    from . import _jit  # noqa: F401
