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

import math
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
    # The forces and the torques in their own panels, red / green / blue for x / y / z in each.
    "signals/force/sensor": (
        ["fx", "fy", "fz", "tx", "ty", "tz"],
        [[214, 39, 40], [44, 160, 44], [31, 119, 180]] * 2,
    ),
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


#: The blueprint's time-series panels with a y range from the data, and the record columns
#: each one shows when the human leads.
PANEL_COLUMNS: dict[str, tuple[int, ...]] = {
    "position": (ch.OBJ_X, ch.REF_X, ch.HAND_X),
    "velocity": (ch.OBJ_V, ch.REF_V),
    "force": (ch.F_HUMAN, ch.F_HUMAN_TRUE, ch.MOTOR_F),
    "damping": (ch.IMP_C,),
    "stiffness": (ch.IMP_K,),
    "ft_force": (ch.FT0, ch.FT0 + 1, ch.FT0 + 2),
    "ft_torque": (ch.FT0 + 3, ch.FT0 + 4, ch.FT0 + 5),
}


def panel_columns(*, human_leads: bool) -> dict[str, tuple[int, ...]]:
    """:data:`PANEL_COLUMNS` of a run: when the robot leads, the impedance panels show the
    follower arm's ground truth (the robot's columns then hold its servo gains)."""
    if human_leads:
        return dict(PANEL_COLUMNS)
    return {**PANEL_COLUMNS, "damping": (ch.TRUTH_C,), "stiffness": (ch.TRUTH_K,)}


#: y range of the controller-state panel: every state code (0 rest ... 5 hold) on the axis.
STATE_RANGE = (-0.5, 5.5)


def nice_range(lo: float, hi: float) -> tuple[float, float] | None:
    """A y range holding ``[lo, hi]`` whose ends are multiples of the power of ten below the
    span (one to ten steps) with 5 % to spare, or ``None`` (no finite data: the viewer's own).

    The viewer labels its y axis only at multiples of powers of ten with room between them: a
    range fitted tight to a +-6 N signal in a short panel is labelled 0 alone (its 1 N lines
    are too close, +-10 N lies outside).  Rounding the ends out to the tens puts labelled
    values inside it.
    """
    if not (math.isfinite(lo) and math.isfinite(hi)) or hi < lo:
        return None
    span = hi - lo
    if span <= 1e-9 * max(1.0, abs(lo), abs(hi)):  # a constant: one step around it
        mag = 10.0 ** math.floor(math.log10(abs(lo))) if lo != 0.0 else 1.0
        lo, hi, span = lo - mag, hi + mag, 2.0 * mag
    step = 10.0 ** math.floor(math.log10(span))
    lo_n, hi_n = math.floor(lo / step) * step, math.ceil(hi / step) * step
    margin = 0.05 * (hi_n - lo_n)
    return lo_n - margin, hi_n + margin


def default_blueprint(
    *, human_leads: bool = True, ranges: dict[str, tuple[float, float]] | None = None
) -> rrb.Blueprint:
    """Three columns: the 3D scene, the F/T sensor and the events; the object's motion and the
    forces; the impedance and the controller state.

    Every panel has its unit in its title and one unit on its axis (the F/T sensor's forces [N]
    and torques [N m] apart, damping and stiffness apart).  Legends are off, so they hide no
    data: each title names its series and their colours.  ``ranges`` gives the y range of the
    panels of :data:`PANEL_COLUMNS` (the recorder passes the data's, :func:`nice_range`, so the
    axis is labelled); the state panel shows every state.  The impedance panels show the
    robot's impedance when the human leads (Experiment 2) and the follower arm's ground truth
    when the robot leads (Experiment 1).
    """
    ranges = ranges or {}
    hidden = rrb.PlotLegend(visible=False)

    def plot(
        name: str, contents: list[str], y: tuple[float, float] | None = None,
        overrides: dict[str, Any] | None = None,
    ) -> Any:  # fmt: skip
        axis = rrb.ScalarAxis(range=y, zoom_lock=False) if y is not None else None
        return rrb.TimeSeriesView(
            name=name,
            contents=contents,
            plot_legend=hidden,
            axis_y=axis,
            overrides=overrides,  # type: ignore[arg-type]
        )

    def ft_axes(forces: bool) -> dict[str, Any]:
        """The F/T entity's three forces or its three torques (one entity of six series)."""
        show = [forces] * 3 + [not forces] * 3
        return {"signals/force/sensor": rr.SeriesLines(visible_series=show).visualizer()}

    if human_leads:
        damping = plot("robot damping [N s/m]", ["signals/impedance/damping"],
                       ranges.get("damping"))  # fmt: skip
        stiffness = plot("robot stiffness [N/m]", ["signals/impedance/stiffness"],
                         ranges.get("stiffness"))  # fmt: skip
    else:
        damping = plot("arm damping, ground truth [N s/m]",
                       ["signals/human/truth/damping"], ranges.get("damping"))  # fmt: skip
        stiffness = plot("arm stiffness, ground truth [N/m]",
                         ["signals/human/truth/stiffness"], ranges.get("stiffness"))  # fmt: skip
    motion = rrb.Vertical(
        plot(
            "position [m]: object blue, leader's plan white, hand red",
            ["signals/object/position", "signals/reference/position", "signals/human/position"],
            ranges.get("position"),
        ),
        plot(
            "velocity [m/s]: object blue, leader's plan white",
            ["signals/object/velocity", "signals/reference/velocity"],
            ranges.get("velocity"),
        ),
        plot(
            "force [N]: human estimate red, true purple; motor brown",
            ["signals/force/human", "signals/force/human_true", "signals/robot/motor_force"],
            ranges.get("force"),
        ),
    )
    impedance = rrb.Vertical(
        damping,
        stiffness,
        plot(
            "state: 0 rest, 1 move, 2 robot leads, 3 alone, 4 partner, 5 hold",
            ["signals/controller/state"],
            STATE_RANGE,
        ),
    )
    left = rrb.Vertical(
        rrb.Spatial3DView(origin="world", name="scene"),
        plot(
            "F/T forces [N], site frame: fx red, fy green, fz blue",
            ["signals/force/sensor"],
            ranges.get("ft_force"),
            ft_axes(True),
        ),
        plot(
            "F/T torques [N m], site frame: tx red, ty green, tz blue",
            ["signals/force/sensor"],
            ranges.get("ft_torque"),
            ft_axes(False),
        ),
        rrb.TextLogView(origin="events", name="events"),
        row_shares=[3, 3.4, 3.4, 2.6],
    )
    return rrb.Blueprint(
        rrb.Horizontal(left, motion, impedance, column_shares=[2.2, 3, 2.4]),
        collapse_panels=True,
    )


def check_viewer_url(url: str) -> None:
    """Raise :class:`~coopcarry.errors.ScenarioError` (``--connect``) unless ``url`` is a Rerun
    gRPC URL with a valid port (before anything of a run is written)."""
    from .errors import ScenarioError

    parts = urlsplit(url)
    try:
        port = parts.port
    except ValueError:
        port = -1
    if not parts.scheme.startswith("rerun") or port == -1 or port == 0:
        raise ScenarioError(
            "--connect", url, "must be a Rerun viewer URL, rerun+http://HOST:PORT/proxy, with "
            "a port of 1-65535",
        )  # fmt: skip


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

    The blueprint goes into the file when the recorder closes, with y ranges from the data it
    sent (:func:`nice_range`): one blueprint per file.  A live viewer gets the layout at the
    start as well (with its own ranges), and the final one at the end.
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
        self.human_leads = human_leads
        first = default_blueprint(human_leads=human_leads) if self.live else None
        self.rec.set_sinks(*sinks, default_blueprint=first)
        #: ``panel -> [low, high]`` of the data sent so far (:data:`PANEL_COLUMNS`).
        self._panels = panel_columns(human_leads=human_leads)
        self.data_range = {p: [math.inf, -math.inf] for p in self._panels}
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
                kw["colors"] = color if isinstance(color[0], list) else [color]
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
        for panel, cols in self._panels.items():
            vals = block[:, cols]
            if np.isfinite(vals).any():
                r = self.data_range[panel]
                r[0] = min(r[0], float(np.nanmin(vals)))
                r[1] = max(r[1], float(np.nanmax(vals)))

    def ranges(self) -> dict[str, tuple[float, float]]:
        """The blueprint's y ranges from the data sent so far (panels without data: none)."""
        out = {}
        for panel, (lo, hi) in self.data_range.items():
            r = nice_range(lo, hi)
            if r is not None:
                out[panel] = r
        return out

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
        """Write everything logged so far (blocking).

        A live viewer that went away (its port still open, or closed mid-stream) makes Rerun's
        flush raise for the gRPC sink (``gRPC ...`` in the message); the file sink has
        everything all the same, so the run goes on to a whole log, with :attr:`live_complete`
        False.  Any other failure raises.
        """
        try:
            self.rec.flush(timeout_sec=60.0)
        except RuntimeError as exc:
            if not (self.live and "grpc" in str(exc).lower()):
                raise  # the file sink's own failure (a full disk) ends the run as a fault
            self.live_complete = False

    def close(self, *, live_timeout_s: float = 2.0) -> None:
        """Flush and finalise the file (footer included, so ``rerun rrd verify`` accepts it).

        The file is finalised first; a live viewer gets at most ``live_timeout_s`` more to take
        what is left, so a viewer that went away cannot hold up the end of the run.
        """
        rec = self.rec
        final = default_blueprint(human_leads=self.human_leads, ranges=self.ranges())
        rec.send_blueprint(final, make_active=True, make_default=True)
        try:
            rec.flush(timeout_sec=live_timeout_s if self.live else 600.0)
        except Exception:
            self.live_complete = False
        rec.disconnect()
