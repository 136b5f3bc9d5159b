"""Test doubles that record what the controller hands to its parts (no behaviour of their own)."""

from __future__ import annotations

from coopcarry.admittance import Admittance


class SpyAdmittance(Admittance):
    """An admittance that records the stage impedances ``(c0, k0, c1, k1, c2, k2)`` of each RK4
    period the controller asks for."""

    def __init__(self, **kw: float) -> None:
        super().__init__(**kw)
        self.stages: list[tuple[float, ...]] = []

    def integrate(
        self, f: float, c0: float, k0: float, c1: float, k1: float, c2: float, k2: float
    ) -> None:
        self.stages.append((c0, k0, c1, k1, c2, k2))
        super().integrate(f, c0, k0, c1, k1, c2, k2)
