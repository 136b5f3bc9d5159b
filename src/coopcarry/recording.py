"""Rerun logging: column-wise chunks of the per-tick record, properties, events, 3D scene,
embedded blueprint and an optional live stream to a viewer.

Per-step ``rr.log`` costs ~60x the physics (``docs/design.md``, section 5), so the loop fills a
preallocated array and :class:`Recorder` sends it every ``chunk_steps`` ticks with
``send_columns``.  A fault therefore leaves a valid ``.rrd`` of everything up to it.

Live streaming (``--connect``): a gRPC sink with no viewer listening blocks for seconds and then
raises, so the viewer's port is probed first (~1 ms on loopback) and the live sink is added only
if something listens.  The file sink is always there; the live sink never holds up the run.
"""

from __future__ import annotations

import socket
import uuid
from pathlib import Path
from typing import Any
from urllib.parse import urlsplit

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from . import channels as ch

APPLICATION_ID = "coopcarry"

#: Series names and colours (RGB) of the scalar entities, for the viewer's legends.
_SERIES: dict[str, tuple[str | list[str], Any]] = {
    "signals/object/position": ("object", [31, 119, 180]),
    "signals/object/velocity": ("object", [31, 119, 180]),
    "signals/object/acceleration": ("object", [31, 119, 180]),
    "signals/reference/position": ("minimum jerk (leader's plan)", [230, 230, 230]),
    "signals/reference/velocity": ("minimum jerk (leader's plan)", [230, 230, 230]),
    "signals/robot/command_position": ("motor set-point", [255, 127, 14]),
    "signals/robot/command_velocity": ("motor set-point", [255, 127, 14]),
    "signals/robot/encoder_position": ("encoder", [188, 189, 34]),
    "signals/robot/motor_force": ("motor force", [140, 86, 75]),
    "signals/force/sensor": (["fx", "fy", "fz", "tx", "ty", "tz"], None),
    "signals/force/human": ("human force (controller's estimate)", [214, 39, 40]),
    "signals/force/human_true": ("human force (true, through the grip)", [148, 103, 189]),
    "signals/impedance/mass": ("robot virtual mass [kg]", [127, 127, 127]),
    "signals/impedance/damping": ("robot damping [N s/m]", [44, 160, 44]),
    "signals/impedance/stiffness": ("robot stiffness [N/m]", [23, 190, 207]),
    "signals/controller/state": ("state (0 rest, 1 move, 2 robot leads)", [227, 119, 194]),
    "signals/human/position": ("hand", [214, 39, 40]),
    "signals/human/velocity": ("hand", [214, 39, 40]),
    "signals/human/muscle_force": ("muscle force", [255, 152, 150]),
    "signals/human/equilibrium_position": ("hand equilibrium (human's plan)", [255, 152, 150]),
    "signals/human/truth/mass": ("arm mass, truth [kg]", [90, 90, 90]),
    "signals/human/truth/damping": ("arm damping, truth [N s/m]", [152, 223, 138]),
    "signals/human/truth/stiffness": ("arm stiffness, truth [N/m]", [158, 218, 229]),
    "signals/human/truth/origin": ("arm stiffness origin, truth", [196, 156, 148]),
    "signals/human/truth/schedule_time": ("arm schedule clock, truth [s]", [247, 182, 210]),
}


def default_blueprint(*, human_leads: bool = True) -> rrb.Blueprint:
    """3D scene beside time series grouped as position / velocity / force / impedance / state.

    The impedance panel shows the robot's impedance when the human leads (Experiment 2) and the
    follower arm's ground truth when the robot leads (Experiment 1).
    """
    legend = rrb.PlotLegend(corner=rrb.Corner2D.RightTop)

    def plot(name: str, contents: list[str]) -> rrb.TimeSeriesView:
        return rrb.TimeSeriesView(name=name, contents=contents, plot_legend=legend)

    impedance = (
        plot(
            "robot impedance: damping [N s/m], stiffness [N/m]",
            ["signals/impedance/damping", "signals/impedance/stiffness"],
        )
        if human_leads
        else plot(
            "arm impedance, ground truth: damping [N s/m], stiffness [N/m]",
            ["signals/human/truth/damping", "signals/human/truth/stiffness"],
        )
    )
    plots = rrb.Vertical(
        plot(
            "position [m]",
            ["signals/object/position", "signals/reference/position", "signals/human/position"],
        ),
        plot(
            "velocity [m/s]: object against minimum jerk",
            ["signals/object/velocity", "signals/reference/velocity"],
        ),
        plot(
            "force [N]",
            ["signals/force/human", "signals/force/human_true", "signals/robot/motor_force"],
        ),
        impedance,
        plot("controller state (0 rest, 1 move, 2 robot leads)", ["signals/controller/state"]),
        row_shares=[3, 3, 3, 3, 1],
    )
    left = rrb.Vertical(
        rrb.Spatial3DView(origin="world", name="scene"),
        plot("F/T sensor, site frame [N, N m]", ["signals/force/sensor"]),
        rrb.TextLogView(origin="events", name="events"),
        row_shares=[3, 2, 2],
    )
    return rrb.Blueprint(rrb.Horizontal(left, plots, column_shares=[2, 3]), collapse_panels=True)


def viewer_listening(url: str, *, timeout_s: float = 0.05) -> bool:
    """Whether something accepts TCP connections at the host and port of a Rerun gRPC URL."""
    parts = urlsplit(url)
    host, port = parts.hostname or "127.0.0.1", parts.port or 9876
    try:
        with socket.create_connection((host, port), timeout=timeout_s):
            return True
    except OSError:
        return False


class Recorder:
    """Write one run to ``run.rrd`` and, optionally, stream it to a viewer.

    Args:
        path: Output ``.rrd`` file.
        recording_name: Human-readable name shown by the viewer.
        recording_id: Stable id (derived from the scenario hash and seed by the caller).
        world_every: Send 3D poses every ``world_every``-th tick.
        connect_url: Rerun gRPC URL to stream to as well (``None``: file only).  Streaming is
            skipped, with :attr:`live` False, when nothing listens there.
        human_leads: Which experiment the embedded blueprint is laid out for.
    """

    def __init__(
        self,
        path: Path,
        *,
        recording_name: str,
        recording_id: str,
        world_every: int,
        connect_url: str | None = None,
        human_leads: bool = True,
    ) -> None:
        self.rec = rr.RecordingStream(
            APPLICATION_ID, recording_id=str(uuid.uuid5(uuid.NAMESPACE_URL, recording_id))
        )
        self.live = connect_url is not None and viewer_listening(connect_url)
        sinks: list[Any] = [rr.FileSink(str(path))]
        if self.live:
            sinks.append(rr.GrpcSink(connect_url))
        self.rec.set_sinks(*sinks, default_blueprint=default_blueprint(human_leads=human_leads))
        self.rec.send_recording_name(recording_name)
        self.world_every = max(1, int(world_every))
        self.signals = ch.signals_for(human_leads=human_leads)
        self.sent = 0
        #: False when a live viewer could not take everything before :meth:`close` returned.
        self.live_complete = self.live
        self._log_static()

    def property(self, prop: str, **values: Any) -> None:
        """Store run metadata under ``/__properties/<prop>``."""
        self.rec.send_property(prop, rr.AnyValues(**values))

    def _log_static(self) -> None:
        log = self.rec.log
        for path, (names, color) in _SERIES.items():
            if path not in self.signals:
                continue
            kw: dict[str, Any] = {"names": names}
            if color is not None:
                kw["colors"] = [color]
            log(path, rr.SeriesLines(**kw), static=True)
        # Geometry mirrors models/carry.xml (visual only; poses come from the simulation).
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

    def send(self, block: np.ndarray) -> None:
        """Send the next block of the per-tick record, shape ``(n, channels.NCHAN)``."""
        start = self.sent
        end = start + block.shape[0]
        if end <= start:
            return
        times = rr.TimeColumn(
            ch.TIMELINE, duration=ch.time_ns(block[:, ch.T]).astype("timedelta64[ns]")
        )
        for path, (col, n) in self.signals.items():
            data = block[:, col] if n == 1 else block[:, col : col + n]
            self.rec.send_columns(path, indexes=[times], columns=rr.Scalars.columns(scalars=data))
        # 3D poses at a reduced rate, on the global tick grid so blocks join seamlessly.
        first = (-start) % self.world_every
        rows = np.arange(first, end - start, self.world_every)
        if rows.size:
            sub = block[rows]
            t_world = rr.TimeColumn(
                ch.TIMELINE, duration=ch.time_ns(sub[:, ch.T]).astype("timedelta64[ns]")
            )
            zeros = np.zeros(rows.size)
            carriage = np.column_stack([sub[:, ch.OBJ_X], zeros, np.full(rows.size, 0.4)])
            hand = np.column_stack([sub[:, ch.HAND_X], zeros, np.full(rows.size, 0.57)])
            for entity, xyz in (("world/carriage", carriage), ("world/hand", hand)):
                self.rec.send_columns(
                    entity, indexes=[t_world], columns=rr.Transform3D.columns(translation=xyz)
                )
        self.sent = end

    def events(self, events: list[tuple[float, str, str]]) -> None:
        """Log ``(time_s, level, text)`` controller/run events as text entries on the timeline."""
        if not events:
            return
        events = sorted(events)
        t = ch.time_ns(np.array([e[0] for e in events])).astype("timedelta64[ns]")
        self.rec.send_columns(
            ch.EVENTS,
            indexes=[rr.TimeColumn(ch.TIMELINE, duration=t)],
            columns=rr.TextLog.columns(text=[e[2] for e in events], level=[e[1] for e in events]),
        )

    def flush(self) -> None:
        """Write everything logged so far (blocking)."""
        self.rec.flush(timeout_sec=60.0)

    def close(self, *, live_timeout_s: float = 2.0) -> None:
        """Flush and finalise the file (footer included, so ``rerun rrd verify`` accepts it).

        The file is finalised first; a live viewer gets at most ``live_timeout_s`` more to take
        what is left, so a viewer that went away cannot hold up the end of the run.
        """
        rec = self.rec
        try:
            rec.flush(timeout_sec=live_timeout_s if self.live else 600.0)
        except Exception:
            self.live_complete = False
        rec.disconnect()
