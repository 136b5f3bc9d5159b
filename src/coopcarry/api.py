"""The Python API: load a scenario, run it, read what it produced.

.. code-block:: python

    import coopcarry

    r = coopcarry.run("exp2_proposed", overrides={"robot.impedance.law": "constant"}, seed=3)
    print(r.metrics["summary"]["velocity_error_fitted_mean"])
    t, v = r.signals["signals/object/velocity"]

The command line (``coopcarry run``) is a thin wrapper over :func:`run`: the same scenario and
seed give the same ``metrics.json`` from both.
"""

from __future__ import annotations

import tempfile
import weakref
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ._resources import DEFAULT_SCENARIO, bundled_scenarios
from .errors import ScenarioError
from .scenario import LoadedScenario, as_loaded, from_data, load, read_toml

if TYPE_CHECKING:
    from .stability import StabilityReport

Overrides = Mapping[str, Any] | Sequence[str] | None
"""``{"dotted.key": value}`` (Python values) or ``["dotted.key=TOML_VALUE", ...]`` (``--set``)."""


def resolve_scenario_path(name_or_path: str | Path | None) -> Path:
    """A scenario file: a path, or the name of a bundled scenario (``None``: the default).

    Raises:
        ScenarioError: Neither a file nor a bundled name (the message lists the bundled names).
    """
    if name_or_path is None:
        return bundled_scenarios()[DEFAULT_SCENARIO]
    p = Path(name_or_path)
    text = str(name_or_path)
    bundled = bundled_scenarios()
    if p.is_dir() and text in bundled:  # a run folder named after its scenario: the scenario
        return bundled[text]
    if p.exists() or p.suffix == ".toml" or "/" in text or "\\" in text:
        return p
    if text in bundled:
        return bundled[text]
    raise ScenarioError(
        text, "", f"no such file or bundled scenario (bundled: {', '.join(bundled)})"
    )


def load_scenario(
    scenario: str | Path | Mapping[str, Any] | Any | None = None,
    *,
    overrides: Overrides = None,
    seed: int | None = None,
) -> LoadedScenario:
    """Load and validate a scenario.

    Args:
        scenario: A bundled name (``"exp2_proposed"``), a TOML path, a raw mapping in TOML layout,
            an already loaded scenario, or ``None`` for the bundled default.
        overrides: Keys to replace, as ``{"robot.impedance.law": "constant"}`` or ``--set``
            strings; validated like the file.
        seed: Replaces the scenario's seed.

    Returns:
        The resolved scenario (``.scenario``, typed and frozen) with its source.

    Raises:
        ScenarioError: One line ``SOURCE: key.path: rule``.
    """
    if scenario is not None and not isinstance(scenario, str | Path | Mapping):
        loaded = as_loaded(scenario)  # a Scenario or LoadedScenario object
        if not overrides and seed is None:
            return loaded
        # Keep where it came from: relative MJCF paths resolve next to its file.
        again = from_data(
            loaded.scenario.as_dict(), path=loaded.path, overrides=overrides, seed=seed
        )
        return LoadedScenario(again.scenario, loaded.path, (*loaded.overrides, *again.overrides))
    if isinstance(scenario, Mapping):
        return from_data(scenario, overrides=overrides, seed=seed)
    path = resolve_scenario_path(scenario)
    if overrides or seed is not None:
        return from_data(read_toml(path), path=path, overrides=overrides, seed=seed)
    return load(path)


@dataclass
class RunResult:
    """What :func:`run` returns.

    Attributes:
        metrics: The ``metrics.json`` document (``None`` when the run faulted).
        events: ``(time_s, level, text)`` events: onsets, rests, limits, faults.
        scenario: The resolved scenario (typed, frozen).
        fault: Why the run stopped early, ``None`` for a complete run.
        out_dir: The run folder (a temporary one, removed with the result, when ``out=None``).
        info: What the run was (:class:`coopcarry.assembly.RunInfo`: name, seed, leader, law,
            subject, scenario hash, control period).
        wall_time_s: Wall-clock time of the run [s].
        sim_wall_time_s: Wall-clock time of the simulation loop alone [s].
        streamed / stream_complete: Whether a live viewer got the run, and all of it.
    """

    metrics: dict[str, Any] | None
    events: list[tuple[float, str, str]]
    scenario: Any  # coopcarry.scenario.Scenario
    fault: str | None
    out_dir: Path
    wall_time_s: float
    info: Any = None  # coopcarry.assembly.RunInfo: name, seed, leader, law, subject, sha256, ...
    sim_wall_time_s: float = 0.0
    streamed: bool = False
    stream_complete: bool = False
    _signals: dict[str, Any] | None = field(default=None, repr=False)
    _tmp: Any = field(default=None, repr=False)

    @property
    def ok(self) -> bool:
        """Whether the run completed."""
        return self.fault is None

    @property
    def rrd_path(self) -> Path:
        """The run's log."""
        return self.out_dir / "run.rrd"

    @property
    def signals(self) -> dict[str, Any]:
        """``entity path -> (time_s, values)`` of every ``signals/...`` entity of the log.

        Read from ``run.rrd`` on first access (so a long run's result holds no signal until
        asked), exactly as :func:`coopcarry.rrd.read_signals` gives them.
        """
        if self._signals is None:
            from .rrd import read_run

            self._signals = read_run(self.rrd_path).signals
        return self._signals


def run(
    scenario: str | Path | Mapping[str, Any] | Any | None = None,
    overrides: Overrides = None,
    seed: int | None = None,
    out: str | Path | None = None,
    *,
    connect: str | None = None,
    progress: Any = None,
) -> RunResult:
    """Simulate a scenario.

    Args:
        scenario: See :func:`load_scenario` (``None``: the bundled default ``exp2_proposed``).
        overrides: Keys to replace (see :func:`load_scenario`).
        seed: Replaces the scenario's seed.
        out: Run folder to write exactly as ``coopcarry run --out`` does (``run.rrd``,
            ``metrics.json``, ``scenario.toml``); ``None`` keeps the log in a temporary folder
            that lives as long as the result.
        connect: Also stream live to the Rerun viewer at this URL when one listens there.
        progress: A text stream (``sys.stderr``) for a progress bar with ETA, shown when the
            stream is a terminal and the run takes longer than a few seconds of wall time.

    Returns:
        A :class:`RunResult`; a run that faulted has ``fault`` set and ``metrics = None`` (its
        log holds everything up to the fault).

    Raises:
        ScenarioError: Bad scenario or override (nothing is written).
        SceneError: The MJCF scene does not load.
    """
    from .runner import execute

    loaded = load_scenario(scenario, overrides=overrides, seed=seed)
    tmp = None
    if out is None:
        tmp = tempfile.TemporaryDirectory(prefix="coopcarry-run-")
        out_dir = Path(tmp.name)
    else:
        out_dir = Path(out)
    try:
        outcome = execute(loaded, out_dir, connect_url=connect, progress=progress)
    except BaseException:
        if tmp is not None:  # nothing of a run that could not start stays behind
            tmp.cleanup()
        raise
    result = RunResult(
        metrics=outcome.metrics,
        events=outcome.events,
        scenario=loaded.scenario,
        fault=outcome.fault,
        out_dir=outcome.out_dir,
        wall_time_s=outcome.wall_time_s,
        info=outcome.info,
        sim_wall_time_s=outcome.sim_wall_time_s,
        streamed=outcome.streamed,
        stream_complete=outcome.stream_complete,
        _tmp=tmp,
    )
    if tmp is not None:
        weakref.finalize(result, tmp.cleanup)
    return result


def predict_stability(
    scenario: str | Path | Mapping[str, Any] | Any | None = None,
    overrides: Overrides = None,
    seed: int | None = None,
) -> StabilityReport:
    """The coupled loop's stability predicted from the carry linearised at rest, without
    simulating (:mod:`coopcarry.stability`; ``coopcarry stability``).

    Args:
        scenario / overrides / seed: As for :func:`run`.

    Returns:
        A :class:`~coopcarry.stability.StabilityReport`: ``verdict`` (``stable``, ``marginal``
        or ``unstable``), ``worst`` (the frozen impedance of largest spectral radius) and every
        frozen impedance with its dominant mode (``spectral_radius``, ``growth_per_s``,
        ``frequency_hz``).

    Raises:
        ScenarioError: Bad scenario or override.
        NotCovered: No admittance loop to analyse (the robot leads, no robot, a second human),
            or a part the linear loop does not have (``key`` names the scenario key).
    """
    from .assembly import assemble
    from .stability import coupled_stability

    return coupled_stability(assemble(load_scenario(scenario, overrides=overrides, seed=seed)))
