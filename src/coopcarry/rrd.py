"""Read a coopcarry ``run.rrd`` back (rerun-sdk 0.41: ``rerun.chunk.RrdReader``).

``rerun.dataframe`` no longer exists; chunks are streamed and converted to pyarrow record
batches (``sim_time`` as duration[ns], ``Scalars:scalars`` as list<double>).  Everything here
works on the log alone: a run received from a colleague or a CI artifact, with nothing beside it.
"""

from __future__ import annotations

import json
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from . import channels as ch
from .errors import InputFileError


def _chunks(path: Path, *, require_footer: bool = True) -> list[Any]:
    """All chunks of an .rrd, or :class:`InputFileError` for a missing/corrupt/truncated file."""
    if not path.is_file():
        raise InputFileError(str(path), "file not found")
    from rerun.chunk import RrdReader

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            chunks = list(RrdReader(str(path)).stream())
        except (RuntimeError, ValueError, OSError) as exc:
            reason = str(exc).split(": ", 1)[-1].splitlines()[0]
            raise InputFileError(str(path), f"not a readable .rrd file ({reason})") from None
    if require_footer and any("no footer" in str(w.message) for w in caught):
        raise InputFileError(
            str(path), "truncated .rrd file (no footer: the writer did not finish)"
        )
    return chunks


@dataclass
class RunLog:
    """What a coopcarry ``run.rrd`` holds.

    Attributes:
        path: The file.
        signals: ``entity -> (time_s, values)`` for every ``signals/...`` entity, time-sorted;
            ``values`` is ``(n,)`` or ``(n, k)``.
        properties: ``name -> {field: value}`` of the recording properties.
        events: ``(time_s, level, text)`` entries of ``events``.
    """

    path: Path
    signals: dict[str, tuple[np.ndarray, np.ndarray]]
    properties: dict[str, dict[str, Any]]
    events: list[tuple[float, str, str]] = field(default_factory=list)

    @property
    def scenario_toml(self) -> str:
        """The resolved scenario the run was made from (TOML text)."""
        return str(self.properties["scenario"]["toml"])

    @property
    def recorded_metrics(self) -> dict[str, Any] | None:
        """The metrics stored at the end of the run, or ``None`` for a run that faulted."""
        text = self.properties.get("metrics", {}).get("json")
        return json.loads(text) if text else None


def read_run(path: str | Path, *, require_footer: bool = True) -> RunLog:
    """Read a coopcarry run log.

    Args:
        path: The ``.rrd`` file.
        require_footer: Reject files without the footer a finished writer leaves (truncated
            files). A live receiver's ``--save`` copy has none: pass ``False`` for those.

    Raises:
        InputFileError: Missing, corrupt or truncated file, or an .rrd not written by coopcarry.
    """
    p = Path(path)
    parts: dict[str, list[tuple[np.ndarray, np.ndarray]]] = {}
    props: dict[str, dict[str, Any]] = {}
    events: list[tuple[float, str, str]] = []
    for chunk in _chunks(p, require_footer=require_footer):
        entity = chunk.entity_path.lstrip("/")
        rb = chunk.to_record_batch()
        names = rb.schema.names
        if entity.startswith("__properties/"):
            prop = entity.split("/", 1)[1]
            for row in rb.to_pylist():
                for k, v in row.items():
                    if not k.startswith("rerun."):
                        props.setdefault(prop, {})[k] = (
                            v[0] if isinstance(v, list) and len(v) == 1 else v
                        )
            continue
        if ch.TIMELINE not in names:
            continue
        t = ch.seconds(rb.column(ch.TIMELINE).cast("int64").to_numpy())
        if entity == ch.EVENTS and "TextLog:text" in names:
            texts = [x[0] for x in rb.column("TextLog:text").to_pylist()]
            levels = [x[0] if x else "" for x in rb.column("TextLog:level").to_pylist()]
            events += list(zip(t.tolist(), levels, texts, strict=True))
            continue
        if not entity.startswith("signals/") or "Scalars:scalars" not in names:
            continue
        col = rb.column("Scalars:scalars")
        flat = col.flatten().to_numpy(zero_copy_only=False)
        width = flat.size // max(len(col), 1)
        vals = flat.reshape(len(col), width) if width > 1 else flat
        parts.setdefault(entity, []).append((t, vals))
    if "scenario" not in props or "toml" not in props["scenario"]:
        raise InputFileError(str(p), "not a coopcarry run log (no 'scenario' recording property)")
    signals = {}
    for entity, pieces in parts.items():
        t = np.concatenate([q[0] for q in pieces])
        v = np.concatenate([q[1] for q in pieces])
        order = np.argsort(t, kind="stable")
        signals[entity] = (t[order], v[order])
    missing = [e for e in ch.CONTRACT_SIGNALS if e not in signals]
    if missing:
        raise InputFileError(str(p), f"coopcarry log without signal {missing[0]!r}")
    return RunLog(p, signals, props, sorted(events))


def read_signals(path: str | Path) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Every ``signals/...`` entity of a run log as ``(time_s, values)``, sorted by time."""
    return read_run(path).signals


def read_properties(path: str | Path) -> dict[str, dict[str, Any]]:
    """Recording properties (``/__properties/<name>``) of a run log as plain dicts."""
    return read_run(path).properties
