"""Locate the bundled MJCF models and scenarios, installed (inside the wheel) or in a checkout."""

from __future__ import annotations

from pathlib import Path

_PKG = Path(__file__).resolve().parent


def _data_dir(name: str) -> Path:
    installed = _PKG / "_data" / name
    if installed.is_dir():
        return installed
    # Source checkout (editable install or PYTHONPATH=src): models/ and scenarios/ at the top.
    checkout = _PKG.parent.parent / name
    if checkout.is_dir():
        return checkout
    raise FileNotFoundError(f"coopcarry data folder {name!r} not found (looked in {installed})")


def models_dir() -> Path:
    """Folder holding ``carry.xml``."""
    return _data_dir("models")


def scenarios_dir() -> Path:
    """Folder holding the bundled ``*.toml`` scenarios."""
    return _data_dir("scenarios")


DEFAULT_SCENARIO = "exp2_proposed"


def bundled_scenarios() -> dict[str, Path]:
    """Bundled scenario names (file stem) mapped to their paths, sorted by name."""
    return {p.stem: p for p in sorted(scenarios_dir().glob("*.toml"))}
