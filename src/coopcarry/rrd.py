"""Read a coopcarry ``run.rrd`` back (rerun-sdk 0.41: ``rerun.chunk.RrdReader``).

``rerun.dataframe`` no longer exists; chunks are streamed and converted to pyarrow record
batches (``sim_time`` as duration[ns], ``Scalars:scalars`` as list<double>).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from . import channels as ch


def read_signals(path: str | Path) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Every ``signals/...`` entity as ``(time_s, values)``, sorted by time.

    ``values`` has shape ``(n,)`` for a scalar series and ``(n, k)`` for a k-axis one.
    """
    from rerun.chunk import RrdReader

    parts: dict[str, list[tuple[np.ndarray, np.ndarray]]] = {}
    for chunk in RrdReader(str(path)).stream():
        entity = chunk.entity_path.lstrip("/")
        if not entity.startswith("signals/"):
            continue
        rb = chunk.to_record_batch()
        names = rb.schema.names
        if ch.TIMELINE not in names or "Scalars:scalars" not in names:
            continue
        t = rb.column(ch.TIMELINE).cast("int64").to_numpy() * 1e-9
        col = rb.column("Scalars:scalars")
        flat = col.flatten().to_numpy(zero_copy_only=False)
        width = flat.size // max(len(col), 1)
        vals = flat.reshape(len(col), width) if width > 1 else flat
        parts.setdefault(entity, []).append((t, vals))
    out = {}
    for entity, pieces in parts.items():
        t = np.concatenate([p[0] for p in pieces])
        v = np.concatenate([p[1] for p in pieces])
        order = np.argsort(t, kind="stable")
        out[entity] = (t[order], v[order])
    return out


def read_properties(path: str | Path) -> dict[str, dict[str, Any]]:
    """Recording properties (``/__properties/<name>``) as plain dicts of their first values."""
    from rerun.chunk import RrdReader

    props: dict[str, dict[str, Any]] = {}
    for chunk in RrdReader(str(path)).stream():
        entity = chunk.entity_path
        if not entity.startswith("/__properties/"):
            continue
        rows = chunk.to_record_batch().to_pylist()
        name = entity.rsplit("/", 1)[-1]
        for row in rows:
            for k, v in row.items():
                if k.startswith("rerun."):
                    continue
                props.setdefault(name, {})[k] = v[0] if isinstance(v, list) and len(v) == 1 else v
    return props
