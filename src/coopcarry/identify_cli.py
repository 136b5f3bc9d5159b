"""``coopcarry identify``: impedance identification from CSV files or testbed runs (stub)."""

from __future__ import annotations

import argparse


def add_parser(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    """Register the ``identify`` sub-command (to be implemented)."""
