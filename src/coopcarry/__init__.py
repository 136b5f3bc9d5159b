"""coopcarry: a MuJoCo testbed for one-degree-of-freedom human-robot cooperative carrying.

Python API (``docs/api.md``): :func:`run`, :func:`load_scenario`, :func:`register_law`,
:func:`predict_stability`.

Pure cores (no MuJoCo): :mod:`~coopcarry.trajectory`, :mod:`~coopcarry.impedance`,
:mod:`~coopcarry.admittance`, :mod:`~coopcarry.controller`, :mod:`~coopcarry.human`,
:mod:`~coopcarry.roles`, :mod:`~coopcarry.sensor`, :mod:`~coopcarry.filters`,
:mod:`~coopcarry.metrics`, :mod:`~coopcarry.scenario`.  The one assembly step:
:mod:`~coopcarry.assembly`.  MuJoCo/Rerun shell: :mod:`~coopcarry.scene`,
:mod:`~coopcarry.simulation`, :mod:`~coopcarry.recording`, :mod:`~coopcarry.rrd`,
:mod:`~coopcarry.runner`.

The API names are imported on first use, so ``coopcarry --help`` and ``validate`` stay fast.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from .api import RunResult as RunResult
    from .api import load_scenario as load_scenario
    from .api import predict_stability as predict_stability
    from .api import run as run
    from .impedance import register_law as register_law

_LAZY = {
    "run": "api",
    "load_scenario": "api",
    "RunResult": "api",
    "predict_stability": "api",
    "register_law": "impedance",
}


def _version() -> str:
    # importlib.metadata costs ~35 ms: read it only when asked (not for --help or validate).
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("coopcarry")
    except PackageNotFoundError:  # running from a source tree without installation
        return "0.3.0+src"


def __getattr__(name: str) -> Any:
    if name == "__version__":
        return _version()
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(f".{_LAZY[name]}", __name__), name)
    raise AttributeError(f"module 'coopcarry' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted([*globals(), *_LAZY, "__version__"])
