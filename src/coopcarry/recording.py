"""Rerun logging: column-wise chunks of the per-tick record, properties, events, 3D scene.

Per-step ``rr.log`` costs ~60x the physics (DESIGN.md section 5), so the loop fills a
preallocated array and :class:`Recorder` sends it every ``chunk_steps`` ticks with
``send_columns``.  A fault therefore leaves a valid ``.rrd`` of everything up to it.
"""

from __future__ import annotations

import uuid
from pathlib import Path
from typing import Any

import numpy as np
import rerun as rr

from . import channels as ch

APPLICATION_ID = "coopcarry"


class Recorder:
    """Write one run to ``run.rrd``.

    Args:
        path: Output ``.rrd`` file.
        recording_name: Human-readable name shown by the viewer.
        recording_id: Stable id (derived from the scenario hash and seed by the caller).
        world_every: Send 3D poses every ``world_every``-th tick.
    """

    def __init__(
        self, path: Path, *, recording_name: str, recording_id: str, world_every: int
    ) -> None:
        self.rec = rr.RecordingStream(
            APPLICATION_ID, recording_id=str(uuid.uuid5(uuid.NAMESPACE_URL, recording_id))
        )
        self.rec.save(str(path))
        self.rec.send_recording_name(recording_name)
        self.world_every = max(1, int(world_every))
        self.sent = 0
        self._log_static_world()

    def property(self, prop: str, **values: Any) -> None:
        """Store run metadata under ``/__properties/<name>``."""
        self.rec.send_property(prop, rr.AnyValues(**values))

    def _log_static_world(self) -> None:
        # Geometry mirrors models/carry.xml (visual only; poses come from the simulation).
        log = self.rec.log
        log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        log(
            "world/rail",
            rr.Boxes3D(
                centers=[[0, 0, 0.38]],
                half_sizes=[[0.45, 0.03, 0.01]],
                colors=[[100, 100, 115]],
                fill_mode="solid",
            ),
            static=True,
        )
        log(
            "world/carriage/body",
            rr.Boxes3D(half_sizes=[[0.06, 0.05, 0.02]], colors=[[50, 75, 150]], fill_mode="solid"),
            static=True,
        )
        log(
            "world/carriage/object",
            rr.Boxes3D(
                centers=[[0, 0.12, 0.04]],
                half_sizes=[[0.08, 0.06, 0.04]],
                colors=[[205, 155, 75]],
                fill_mode="solid",
            ),
            static=True,
        )
        log(
            "world/carriage/handle",
            rr.Capsules3D(
                lengths=[0.18], radii=[0.015], translations=[[0, 0, 0.03]], colors=[[50, 50, 50]]
            ),
            static=True,
        )
        log(
            "world/carriage/ft_site",
            rr.Points3D([[0, 0, 0.02]], radii=[0.012], colors=[[255, 0, 0]]),
            static=True,
        )
        log(
            "world/hand/sphere",
            rr.Ellipsoids3D(
                half_sizes=[[0.035, 0.035, 0.035]], colors=[[230, 180, 150]], fill_mode="solid"
            ),
            static=True,
        )

    def send(self, buf: np.ndarray, end: int) -> None:
        """Send rows ``[sent, end)`` of the per-tick record ``buf``."""
        start = self.sent
        if end <= start:
            return
        block = buf[start:end]
        times = rr.TimeColumn(ch.TIMELINE, duration=block[:, ch.T])
        for path, (col, n) in ch.SIGNALS.items():
            data = block[:, col] if n == 1 else block[:, col : col + n]
            self.rec.send_columns(path, indexes=[times], columns=rr.Scalars.columns(scalars=data))
        # 3D poses at a reduced rate, on the global tick grid so chunks join seamlessly.
        first = start + (-start) % self.world_every
        rows = np.arange(first, end, self.world_every)
        if rows.size:
            sub = buf[rows]
            t_world = rr.TimeColumn(ch.TIMELINE, duration=sub[:, ch.T])
            zeros = np.zeros(rows.size)
            carriage = np.column_stack([sub[:, ch.OBJ_X], zeros, np.full(rows.size, 0.4)])
            hand = np.column_stack([sub[:, ch.HAND_X], zeros, np.full(rows.size, 0.57)])
            self.rec.send_columns(
                "world/carriage",
                indexes=[t_world],
                columns=rr.Transform3D.columns(translation=carriage),
            )
            self.rec.send_columns(
                "world/hand", indexes=[t_world], columns=rr.Transform3D.columns(translation=hand)
            )
        self.sent = end

    def events(self, events: list[tuple[float, str, str]]) -> None:
        """Log ``(time_s, level, text)`` controller/run events as text entries on the timeline."""
        if not events:
            return
        events = sorted(events)
        self.rec.send_columns(
            ch.EVENTS,
            indexes=[rr.TimeColumn(ch.TIMELINE, duration=[e[0] for e in events])],
            columns=rr.TextLog.columns(text=[e[2] for e in events], level=[e[1] for e in events]),
        )

    def close(self) -> None:
        """Flush and finalise the file (footer included, so ``rerun rrd verify`` accepts it)."""
        self.rec.flush()
        self.rec.disconnect()
