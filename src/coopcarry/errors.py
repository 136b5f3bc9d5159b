"""Exception family of coopcarry: every error raised where input enters the package."""

from __future__ import annotations


class CoopCarryError(Exception):
    """Base class of all coopcarry errors."""


class ScenarioError(CoopCarryError):
    """A scenario file or override is invalid.

    The message is one line: ``FILE: KEY.PATH: rule that was broken``.
    """

    def __init__(self, source: str, key: str, rule: str) -> None:
        self.source = source
        self.key = key
        self.rule = rule
        super().__init__(f"{source}: {key or '<top level>'}: {rule}")


class InputFileError(CoopCarryError):
    """A file given on the command line is missing, corrupt, truncated or of the wrong kind.

    The message is one line: ``FILE: what is wrong``.
    """

    def __init__(self, path: str, rule: str) -> None:
        self.path = path
        self.rule = rule
        super().__init__(f"{path}: {rule}")


class SceneError(CoopCarryError):
    """The MJCF scene is missing a name the testbed relies on, or does not compile."""


class RunFault(CoopCarryError):
    """A run stopped before its end (instability, limit, non-finite value)."""

    def __init__(self, message: str, sim_time_s: float) -> None:
        self.sim_time_s = sim_time_s
        super().__init__(f"run fault at sim_time {sim_time_s:.3f} s: {message}")


class IncompleteRun(CoopCarryError):
    """A run log or folder of a run that faulted: there are no complete metrics to use."""


class NoDisplay(CoopCarryError):
    """An interactive window was asked for where there is no display to open it on."""
