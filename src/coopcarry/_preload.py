"""What the local worker processes' fork server imports once, before it forks any worker.

Imported by the fork server (:func:`coopcarry._pool.worker_context`), never by a run: the
modules a sweep's or a study's worker needs (scenario schema, assembly, scene, the batched
loop and numba, metrics, identification), so every worker forked from the server starts with
them imported instead of paying 0.6-1 s of imports each, after the sending process's own.

Imports only: nothing runs here (no MuJoCo model, no compiled code loaded), so the server
stays a plain process with one thread to fork from; each worker loads the compiled loop it
uses.  The server keeps these modules only when its ``coopcarry`` is the sending process's
(the package folder in ``COOPCARRY_PRELOAD_PACKAGE``): a server that found another copy on
its own ``sys.path``, or was started without the variable, drops every coopcarry module (and
raises ImportError, which the server passes over), and its workers import coopcarry from the
sending process's ``sys.path``, as spawned workers do.  Each fork reseeds numpy's global
random state from the operating system, as a spawned worker's import of numpy would (forks
would otherwise share one sequence; coopcarry draws only from seeded generators, a plug-in
might not).  An import failing here fails again, with its message, in the worker that needs
it; a Ctrl-C while the server imports ends it quietly (the command reports the interrupt).
"""

from __future__ import annotations

import contextlib
import os
import sys

from ._pool import PACKAGE_VARIABLE, package_dir


def _same_package() -> bool:
    """Whether this process's ``coopcarry`` is the package the sending process runs."""
    want = os.environ.get(PACKAGE_VARIABLE)
    try:
        return want is not None and os.path.samefile(package_dir(), want)
    except OSError:
        return False


def _reseed_numpy() -> None:
    import numpy as np

    np.random.seed()  # noqa: NPY002  (the legacy global state, from the system's entropy)


def _drop_coopcarry() -> None:
    for name in [m for m in sys.modules if m == "coopcarry" or m.startswith("coopcarry.")]:
        del sys.modules[name]


try:
    if _same_package():
        with contextlib.suppress(ImportError):
            from . import assembly, batch, metrics, runner, sweep  # noqa: F401
            from .identification import ensemble, pipeline, scoring  # noqa: F401
        with contextlib.suppress(ImportError):  # numba is optional for a run, not for a batch
            from . import _jit  # noqa: F401
        if "numpy" in sys.modules:
            os.register_at_fork(after_in_child=_reseed_numpy)
    else:
        _drop_coopcarry()
        # The fork server passes over a preload that raises ImportError (and nothing else).
        raise ImportError("not the sending process's coopcarry: nothing preloaded")
except KeyboardInterrupt:
    pass
