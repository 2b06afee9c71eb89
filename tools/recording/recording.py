"""The Rerun logging layer shared by the in-process simulation and the networked monitor.

Both write through :class:`TeamRecorder`, so a recording of a simulated run and one of a networked
run have the same entities, series names, timelines and default layout, and can be compared (or
merged with ``rerun rrd merge``) directly.

Entity layout (units in the series names; ``<id>`` is a robot id, ``<s>-<r>`` a directed link)::

    world/robots                 Points2D, every robot's head point (m), labelled with its id
    world/headings               Arrows2D, heading of every robot
    world/trails                 LineStrips2D, newest trail segment of every follower
    world/leader_path            LineStrips2D, newest segment of the leader's path
    world/formation/slots        Points2D, desired formation = leader position + offset_m
    world/formation/deviation    LineStrips2D, each follower to its slot
    world/links                  LineStrips2D, graph edges coloured by link health
    errors/<id>                  e_x, e_y (m)          errors/E   E(t) = sum_i |e_xi| + |e_yi| (m)
    torques/<id>                 tau_left, tau_right (N m)
    control/u|S|rho/<id>         u (m/s^2), sliding variable S, adaptive gain rho
    network/<s>-<r>/latency_ms   one-way latency (ms)   network/<s>-<r>/loss   loss fraction (0..1)
    plant/lateness_ms, plant/overruns
    input_ages/<robot>/<source>  age of the newest input from <source> when <robot> used it (s)
    events                       TextLog
    setup/...                    static: formation offsets, communication graph, scenario TOML

Timelines: ``sim_time`` (duration, s) on every temporal row; ``wall_time`` (timestamp) as well
when the recorder is built with ``wall_time=True``.

Rates: the time series keep the full rate they are given (the sensor rate for errors and E, the
control rate for torques and control). The 2D scene is decimated to ``scene_hz`` (20 Hz by
default): it is for looking at, and at 1 kHz it would be most of the file for no visible gain.
A scene frame is taken from the first ground-truth sample in each ``1/scene_hz`` slot of sim_time,
the same rule whether rows arrive one at a time or as a whole run, so both paths draw the same frames.

Trails are O(n): each scene frame logs only the newest segment, and the default blueprint gives the
trail entities a visible time range from -inf to the time cursor, so the viewer draws the history.

Everything temporal is sent with ``send_columns``: rows are buffered per stream and sent when
``flush_rows`` rows are waiting or ``flush_interval_s`` of wall time has passed since the last send,
and on :meth:`TeamRecorder.flush` / :meth:`TeamRecorder.close`. One ``rr.log`` call costs tens of
microseconds; a monitor that follows a team at 100 Hz or more cannot afford one per value.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import rerun as rr
import rerun.blueprint as rrb

from formation.metrics import total_error
from formation.results import RunRecord
from formation.scenario import Scenario

log = logging.getLogger(__name__)

APPLICATION_ID = "formation-hil"
SIM_TIME = "sim_time"
WALL_TIME = "wall_time"

SCENE_HZ = 20.0  # rate of the 2D scene (frames per simulated second)
FLUSH_ROWS = 100  # send a stream's buffered rows once this many are waiting
FLUSH_INTERVAL_S = 0.25  # ... or once this much wall time passed since the last send (live latency bound)
BATCH_ROWS = 1000  # rows per send_columns call when writing whole arrays (chunk size in the file)
CLOSE_FLUSH_TIMEOUT_S = 5.0  # close() waits at most this long for the sinks to take the data

HEADING_ARROW_M = 0.06  # length of the heading arrows
ROBOT_RADIUS_M = 0.02
SLOT_RADIUS_M = 0.012
TRAIL_RADIUS_M = 0.004
LINK_RADIUS_M = 0.003

# Robot colours avoid pure green / orange / red, which mean link health in the same view.
_FOLLOWER_COLOURS = np.array(
    [
        (31, 119, 180, 255),
        (148, 103, 189, 255),
        (23, 190, 207, 255),
        (227, 119, 194, 255),
        (140, 86, 75, 255),
        (188, 189, 34, 255),
        (127, 127, 127, 255),
        (100, 140, 255, 255),
    ],
    dtype=np.uint8,
)
_LEADER_COLOUR = np.array((235, 235, 235, 255), dtype=np.uint8)
HEALTH_COLOURS: dict[str, tuple[int, int, int, int]] = {
    "fresh": (40, 200, 60, 255),
    "late": (255, 150, 0, 255),
    "lost": (230, 30, 30, 255),
    "unknown": (110, 110, 110, 255),
}


def _ns(t_s: np.ndarray) -> np.ndarray:
    """Seconds -> timedelta64[ns], rounded.

    Why not pass float seconds to ``rr.TimeColumn(duration=...)``: for float arrays rerun 0.41 does
    ``(t * 1e9).astype("timedelta64[ns]")``, which truncates (0.003 s -> 2 999 999 ns), while
    ``rr.set_time(duration=0.003)`` rounds. Rounding ourselves makes every path agree.
    """
    return np.round(np.asarray(t_s, dtype=float) * 1e9).astype(np.int64).astype("timedelta64[ns]")


def _link_name(sender: int, receiver: int) -> str:
    return f"{sender}-{receiver}"


class _Rows:
    """Buffered rows of one stream: sim time, optional wall time (ns since epoch), payload."""

    __slots__ = ("t", "wall", "payload")

    def __init__(self) -> None:
        self.t: list[float] = []
        self.wall: list[int] = []
        self.payload: list[Any] = []

    def __len__(self) -> int:
        return len(self.t)


class TeamRecorder:
    """One long-lived Rerun recording of a team run (application id ``formation-hil``).

    Sinks: a file when ``path`` is given, a gRPC server on 127.0.0.1:``serve_grpc_port`` that viewers
    connect to (``rerun rerun+http://127.0.0.1:PORT/proxy``) when asked, and a connection to a running
    viewer or proxy at ``connect_url`` (e.g. ``rerun+http://127.0.0.1:9876/proxy``). A viewer is never
    spawned (headless machines). Several processes sharing a ``recording_id`` write one recording.

    Robot arrays are in scenario order (``scenario.robot_ids``: followers, then the leader); follower
    arrays in ``scenario.followers`` order. Call :meth:`close` on every exit path (it is idempotent);
    the recorder is also a context manager. Logging after close is silently ignored, so a late
    callback in a monitor thread cannot raise.
    """

    def __init__(
        self,
        scenario: Scenario,
        path: Path | None = None,
        serve_grpc_port: int | None = None,
        connect_url: str | None = None,
        recording_id: str | None = None,
        wall_time: bool = False,
        *,
        scene_hz: float = SCENE_HZ,
        flush_rows: int = FLUSH_ROWS,
        flush_interval_s: float = FLUSH_INTERVAL_S,
        write_footer: bool = True,
    ) -> None:
        """``write_footer=False`` keeps the file sink's memory flat on long runs (no manifest;
        ``rerun rrd optimize`` adds one later). A ``connect_url`` nobody listens on makes this
        constructor and :meth:`close` wait ~5 s each (rerun's connection timeout), then carry on."""
        if path is None and serve_grpc_port is None and connect_url is None:
            raise ValueError("TeamRecorder needs a sink: a path, serve_grpc_port or connect_url")
        if scene_hz <= 0:
            raise ValueError(f"scene_hz must be > 0, got {scene_hz}")
        self.scenario = scenario
        self.path = Path(path) if path is not None else None
        self.wall_time = wall_time
        self.scene_hz = float(scene_hz)
        self.flush_rows = max(1, int(flush_rows))
        self.flush_interval_s = float(flush_interval_s)

        self.robot_ids: tuple[int, ...] = scenario.robot_ids
        self.follower_ids: tuple[int, ...] = tuple(f.id for f in scenario.followers)
        self.leader_id: int = scenario.leader.id
        self.edges: list[tuple[int, int]] = scenario.graph.edges()
        self._row = {r: i for i, r in enumerate(self.robot_ids)}
        self._offsets = np.array([f.offset_m for f in scenario.followers], dtype=float).reshape(-1, 2)
        self._edge_rows = np.array([(self._row[s], self._row[r]) for s, r in self.edges], dtype=int).reshape(-1, 2)
        self._edge_index = {e: i for i, e in enumerate(self.edges)}
        self._link_colours = np.tile(np.array(HEALTH_COLOURS["unknown"], np.uint8), (len(self.edges), 1))
        self._links_known = False  # draw links only once some health was reported

        # RLock, not Lock: close() may run from a signal handler that interrupted a flush in this thread.
        self._lock = threading.RLock()
        self._closed = False
        self._rows: dict[str, _Rows] = {}
        self._named: set[str] = set()  # entities whose SeriesLines names were sent
        self._last_send = time.monotonic()
        self._last_scene_slot = -1
        self._last_scene_xy: np.ndarray | None = None

        self._rec = rr.RecordingStream(APPLICATION_ID, recording_id=recording_id)
        self.recording_id: str = self._rec.get_recording_id() or ""
        sinks: list[Any] = []
        if self.path is not None:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            sinks.append(rr.FileSink(str(self.path), write_footer=write_footer))
        if serve_grpc_port is not None:
            # rr.serve_grpc binds 0.0.0.0; the sink lets us stay on loopback.
            sinks.append(rr.GrpcServerSink(bind_ip="127.0.0.1", port=int(serve_grpc_port)))
        if connect_url is not None:
            sinks.append(rr.GrpcSink(connect_url))
        self.serve_url = f"rerun+http://127.0.0.1:{serve_grpc_port}/proxy" if serve_grpc_port is not None else None
        self._rec.set_sinks(*sinks, default_blueprint=self.blueprint())
        self._rec.send_recording_name(f"{scenario.name} {scenario.controller}")
        self._log_static()

    # --- layout and static data -------------------------------------------------------------

    def blueprint(self) -> rrb.Blueprint:
        """Default layout: 2D scene (+ events, graph, scenario) beside a stack of time-series views."""
        # The trails log one segment per frame; showing (-inf, cursor] draws the whole history.
        history = rrb.VisibleTimeRanges(
            timeline=SIM_TIME,
            start=rrb.TimeRangeBoundary.infinite(),
            end=rrb.TimeRangeBoundary.cursor_relative(),
        )
        scene = rrb.Spatial2DView(
            name="Team (x right, y up; m)",
            origin="/",
            contents="/world/**",
            overrides={"/world/trails": history, "/world/leader_path": history},
        )
        latency = [f"/network/{_link_name(s, r)}/latency_ms" for s, r in self.edges]
        loss = [f"/network/{_link_name(s, r)}/loss" for s, r in self.edges]
        # Legends in the top-right corner: the transients the eye looks for are at the left.
        legend = rrb.PlotLegend(corner=rrb.Corner2D.RightTop)

        def ts(name: str, origin: str, contents: Any = "$origin/**") -> rrb.TimeSeriesView:
            return rrb.TimeSeriesView(name=name, origin=origin, contents=contents, plot_legend=legend)

        series = rrb.Vertical(
            ts("Formation errors e_i (m)", "/errors", ["$origin/**", "- /errors/E"]),
            ts("E(t) (m)", "/errors/E", "$origin"),
            ts("Wheel torques (N m)", "/torques"),
            # control internals and the network's health share one slot: only one is looked at at a time
            rrb.Tabs(
                ts("Adaptive gains rho", "/control/rho"),
                ts("Sliding variables S", "/control/S"),
                ts("Commanded u (m/s^2)", "/control/u"),
                ts("Link latency (ms)", "/network", latency or "$origin/**"),
                ts("Link loss (fraction)", "/network", loss or "$origin/**"),
                ts("Plant timing", "/plant"),
                ts("Input ages (s)", "/input_ages"),
            ),
            row_shares=[1, 1, 1, 1],
        )
        side = rrb.Vertical(
            scene,
            rrb.Tabs(
                rrb.TextLogView(name="Events", origin="/events"),
                rrb.GraphView(name="Communication graph", origin="/setup/graph"),
                rrb.TextDocumentView(name="Scenario", origin="/setup/scenario"),
            ),
            row_shares=[3, 1],
        )
        return rrb.Blueprint(rrb.Horizontal(side, series, column_shares=[3, 2]), collapse_panels=True)

    def _robot_colours(self) -> np.ndarray:
        colours = np.array([_FOLLOWER_COLOURS[i % len(_FOLLOWER_COLOURS)] for i in range(len(self.follower_ids))])
        return np.vstack([colours.reshape(-1, 4), _LEADER_COLOUR[None, :]]).astype(np.uint8)

    def _log_static(self) -> None:
        rec = self._rec
        labels = [str(r) for r in self.robot_ids]
        colours = self._robot_colours()
        follower_colours = colours[:-1]
        # 2D views draw y downwards; flip the whole world so the scene reads with y up.
        rec.log("world", rr.Transform3D(scale=[1.0, -1.0, 1.0]), static=True)
        rec.log(
            "world/robots",
            rr.Points2D.from_fields(labels=labels, radii=ROBOT_RADIUS_M, colors=colours, show_labels=True),
            static=True,
        )
        rec.log("world/headings", rr.Arrows2D.from_fields(colors=colours, radii=0.004), static=True)
        rec.log("world/trails", rr.LineStrips2D.from_fields(colors=follower_colours, radii=TRAIL_RADIUS_M), static=True)
        rec.log(
            "world/leader_path",
            rr.LineStrips2D.from_fields(colors=colours[-1:], radii=1.5 * TRAIL_RADIUS_M),
            static=True,
        )
        slot_colours = follower_colours.copy()
        slot_colours[:, 3] = 110  # translucent: where the robot should be, not where it is
        rec.log(
            "world/formation/slots",
            rr.Points2D.from_fields(radii=SLOT_RADIUS_M, colors=slot_colours, labels=labels[:-1], show_labels=False),
            static=True,
        )
        rec.log("world/formation/deviation", rr.LineStrips2D.from_fields(colors=slot_colours, radii=0.002), static=True)
        rec.log("world/links", rr.LineStrips2D.from_fields(radii=LINK_RADIUS_M), static=True)

        # The desired formation (offsets f_i relative to the leader) and the graph, for reference.
        rec.log(
            "setup/formation_offsets",
            rr.Points2D(np.vstack([self._offsets, [[0.0, 0.0]]]), labels=labels, colors=colours, radii=ROBOT_RADIUS_M),
            static=True,
        )
        rec.log("setup/graph", rr.GraphNodes(node_ids=labels, labels=labels, colors=colours), static=True)
        rec.log(
            "setup/graph",
            rr.GraphEdges([(str(s), str(r)) for s, r in self.edges], graph_type="directed"),
            static=True,
        )
        rec.log("setup/scenario", rr.TextDocument(self.scenario.to_toml(), media_type="text/plain"), static=True)

        names: dict[str, list[str]] = {"errors/E": ["E"]}
        for f in self.follower_ids:
            names[f"errors/{f}"] = [f"e_x {f}", f"e_y {f}"]
            names[f"control/u/{f}"] = [f"u_x {f}", f"u_y {f}"]
            names[f"control/S/{f}"] = [f"S_x {f}", f"S_y {f}"]
            names[f"control/rho/{f}"] = [f"rho_x {f}", f"rho_y {f}"]
        for r in self.robot_ids:
            names[f"torques/{r}"] = [f"tau_left {r}", f"tau_right {r}"]
        for s, r in self.edges:
            names[f"network/{_link_name(s, r)}/latency_ms"] = [f"{s}->{r} latency (ms)"]
            names[f"network/{_link_name(s, r)}/loss"] = [f"{s}->{r} loss"]
            names[f"input_ages/{r}/{s}"] = [f"{s}->{r} age (s)"]
        names["plant/lateness_ms"] = ["lateness (ms)"]
        names["plant/overruns"] = ["overruns"]
        for entity, n in names.items():
            self._name_series(entity, n)

    def _name_series(self, entity: str, names: list[str]) -> None:
        self._rec.log(entity, rr.SeriesLines(names=names), static=True)
        self._named.add(entity)

    # --- low-level sending ------------------------------------------------------------------

    def _indexes(self, t_s: np.ndarray, wall_ns: np.ndarray | None) -> list[rr.TimeColumn]:
        idx = [rr.TimeColumn(SIM_TIME, duration=_ns(t_s))]
        if wall_ns is not None:
            idx.append(rr.TimeColumn(WALL_TIME, timestamp=np.asarray(wall_ns, np.int64).astype("datetime64[ns]")))
        return idx

    def _send_scalars(self, entity: str, t_s: np.ndarray, wall_ns: np.ndarray | None, values: np.ndarray) -> None:
        """Rows of ``values`` (rows, k) as Scalars at ``entity``, one row per time."""
        values = np.asarray(values, dtype=np.float64)
        n = values.shape[0]
        if n == 0:
            return
        values = values.reshape(n, -1)
        k = values.shape[1]
        cols = rr.Scalars.columns(scalars=values.reshape(-1)).partition(np.full(n, k))
        self._rec.send_columns(entity, indexes=self._indexes(t_s, wall_ns), columns=cols)

    def _send_partitioned(
        self, entity: str, t_s: np.ndarray, wall_ns: np.ndarray | None, per_row: int, cols: rr.ComponentColumnList
    ) -> None:
        n = len(t_s)
        if n == 0 or per_row == 0:
            return
        self._rec.send_columns(entity, indexes=self._indexes(t_s, wall_ns), columns=cols.partition(np.full(n, per_row)))

    def _buffer(self, stream: str, t_s: float, payload: Any) -> None:
        rows = self._rows.get(stream)
        if rows is None:
            rows = self._rows[stream] = _Rows()
        rows.t.append(float(t_s))
        if self.wall_time:
            rows.wall.append(time.time_ns())
        rows.payload.append(payload)
        if len(rows) >= self.flush_rows or time.monotonic() - self._last_send >= self.flush_interval_s:
            self._flush_buffers()

    def _flush_buffers(self) -> None:
        # Detach the buffers first: a re-entrant flush (signal handler) then sees only newer rows.
        pending, self._rows = self._rows, {}
        self._last_send = time.monotonic()
        writers = {
            "ground_truth": self._write_ground_truth_rows,
            "control": self._write_control_rows,
            "links": self._write_link_rows,
            "plant": self._write_plant_rows,
            "input_ages": self._write_input_age_rows,
        }
        for stream, rows in pending.items():
            if len(rows):
                wall = np.array(rows.wall, np.int64) if self.wall_time else None
                writers[stream](np.array(rows.t), wall, rows.payload)

    # --- ground truth and scene -------------------------------------------------------------

    def log_ground_truth(self, t_s: float, states: np.ndarray, errors: np.ndarray) -> None:
        """One ground-truth sample at sim time ``t_s`` (s).

        ``states``: (robots, 5) = x_m, y_m (head point), theta_rad, v_mps, omega_radps, scenario order.
        ``errors``: (followers, 2) formation error e_i (m). Logs errors/<id>, errors/E at full rate and
        a scene frame when ``t_s`` enters a new 1/scene_hz slot.
        """
        with self._lock:
            if self._closed:
                return
            # Link colours captured now, so a frame shows the health known when it was sampled.
            payload = (np.array(states, dtype=float), np.array(errors, dtype=float), self._link_colours)
            self._buffer("ground_truth", t_s, payload)

    def log_ground_truth_batch(
        self, t_s: np.ndarray, states: np.ndarray, errors: np.ndarray, wall_ns: np.ndarray | None = None
    ) -> None:
        """Many ground-truth samples at once: ``t_s`` (n,) s, ``states`` (n, robots, 5), ``errors``
        (n, followers, 2) m. Same output as n calls of :meth:`log_ground_truth`, sent in batches of
        BATCH_ROWS rows. ``wall_ns`` (n,) ns since the epoch: the rows' wall_time when the recorder has
        ``wall_time=True`` (without it these rows get no wall_time; a time of the call would be a lie)."""
        with self._lock:
            if self._closed:
                return
            self._flush_buffers()  # keep rows in time order on each entity
            t_s = np.asarray(t_s, dtype=float)
            states = np.asarray(states, dtype=float).reshape(len(t_s), len(self.robot_ids), 5)
            errors = np.asarray(errors, dtype=float).reshape(len(t_s), len(self.follower_ids), 2)
            wall = np.asarray(wall_ns, np.int64) if (self.wall_time and wall_ns is not None) else None
            colours = np.broadcast_to(self._link_colours, (len(t_s), *self._link_colours.shape))
            for a in range(0, len(t_s), BATCH_ROWS):
                b = a + BATCH_ROWS
                self._write_ground_truth(
                    t_s[a:b], None if wall is None else wall[a:b], states[a:b], errors[a:b], colours[a:b]
                )

    def _write_ground_truth_rows(self, t_s: np.ndarray, wall: np.ndarray | None, payload: list) -> None:
        states = np.stack([p[0] for p in payload]).reshape(len(t_s), len(self.robot_ids), 5)
        errors = np.stack([p[1] for p in payload]).reshape(len(t_s), len(self.follower_ids), 2)
        colours = np.stack([p[2] for p in payload])
        self._write_ground_truth(t_s, wall, states, errors, colours)

    def _write_ground_truth(
        self, t_s: np.ndarray, wall: np.ndarray | None, states: np.ndarray, errors: np.ndarray, colours: np.ndarray
    ) -> None:
        for i, f in enumerate(self.follower_ids):
            self._send_scalars(f"errors/{f}", t_s, wall, errors[:, i, :])
        # The same function RunRecord.E uses, so the logged E(t) is bit-identical to the record's.
        self._send_scalars("errors/E", t_s, wall, total_error(errors))

        # Scene frames: the first sample in each 1/scene_hz slot (1e-9 guards t = k/hz landing just below).
        slots = np.floor(t_s * self.scene_hz + 1e-9).astype(np.int64)
        before = np.maximum.accumulate(np.concatenate([[self._last_scene_slot], slots]))[:-1]
        keep = np.nonzero(slots > before)[0]
        if keep.size == 0:
            return
        self._last_scene_slot = int(max(self._last_scene_slot, slots.max()))
        self._write_scene(t_s[keep], None if wall is None else wall[keep], states[keep], colours[keep])

    def _write_scene(self, t_s: np.ndarray, wall: np.ndarray | None, states: np.ndarray, colours: np.ndarray) -> None:
        n_r = states.shape[1]
        n_f = len(self.follower_ids)
        xy = states[:, :, :2]
        theta = states[:, :, 2]
        self._send_partitioned("world/robots", t_s, wall, n_r, rr.Points2D.columns(positions=xy.reshape(-1, 2)))
        vectors = HEADING_ARROW_M * np.stack([np.cos(theta), np.sin(theta)], axis=-1)
        self._send_partitioned(
            "world/headings",
            t_s,
            wall,
            n_r,
            rr.Arrows2D.columns(origins=xy.reshape(-1, 2), vectors=vectors.reshape(-1, 2)),
        )

        # Newest segment of every trail: from the previous frame's position to this one.
        first = self._last_scene_xy if self._last_scene_xy is not None else xy[0]
        prev = np.concatenate([first[None], xy[:-1]], axis=0)
        self._last_scene_xy = xy[-1].copy()
        segments = np.stack([prev, xy], axis=2)  # (frames, robots, 2 points, 2)
        self._send_partitioned(
            "world/trails", t_s, wall, n_f, rr.LineStrips2D.columns(strips=list(segments[:, :n_f].reshape(-1, 2, 2)))
        )
        self._send_partitioned(
            "world/leader_path", t_s, wall, 1, rr.LineStrips2D.columns(strips=list(segments[:, n_f].reshape(-1, 2, 2)))
        )

        # Desired formation drawn around the leader's current position (offsets are world-frame, eq. 16).
        follower_xy = xy[:, :n_f]
        slots = xy[:, n_f][:, None, :] + self._offsets[None]
        self._send_partitioned(
            "world/formation/slots", t_s, wall, n_f, rr.Points2D.columns(positions=slots.reshape(-1, 2))
        )
        deviation = np.stack([follower_xy, slots], axis=2)
        self._send_partitioned(
            "world/formation/deviation",
            t_s,
            wall,
            n_f,
            rr.LineStrips2D.columns(strips=list(deviation.reshape(-1, 2, 2))),
        )

        if self._links_known and len(self.edges):
            ends = np.stack([xy[:, self._edge_rows[:, 0]], xy[:, self._edge_rows[:, 1]]], axis=2)
            self._send_partitioned(
                "world/links",
                t_s,
                wall,
                len(self.edges),
                rr.LineStrips2D.columns(strips=list(ends.reshape(-1, 2, 2)), colors=colours.reshape(-1, 4)),
            )

    # --- control ----------------------------------------------------------------------------

    def log_control(self, t_s: float, torques: np.ndarray, u: np.ndarray, S: np.ndarray, rho: np.ndarray) -> None:
        """One control tick at sim time ``t_s`` (s): ``torques`` (robots, 2) applied wheel torques
        (tau_left, tau_right) N m; ``u`` (followers, 2) commanded head acceleration m/s^2; ``S``
        (followers, 2) sliding variables; ``rho`` (followers, 2) adaptive gains."""
        with self._lock:
            if self._closed:
                return
            payload = tuple(np.array(a, dtype=float) for a in (torques, u, S, rho))
            self._buffer("control", t_s, payload)

    def log_control_batch(
        self,
        t_s: np.ndarray,
        torques: np.ndarray,
        u: np.ndarray,
        S: np.ndarray,
        rho: np.ndarray,
        wall_ns: np.ndarray | None = None,
    ) -> None:
        """Many control ticks at once (arrays with a leading time axis, as in :meth:`log_control`;
        ``wall_ns`` as in :meth:`log_ground_truth_batch`)."""
        with self._lock:
            if self._closed:
                return
            self._flush_buffers()
            t_s = np.asarray(t_s, dtype=float)
            n, n_r, n_f = len(t_s), len(self.robot_ids), len(self.follower_ids)
            torques = np.asarray(torques, dtype=float).reshape(n, n_r, 2)
            u, S, rho = (np.asarray(a, dtype=float).reshape(n, n_f, 2) for a in (u, S, rho))
            wall = np.asarray(wall_ns, np.int64) if (self.wall_time and wall_ns is not None) else None
            for a in range(0, n, BATCH_ROWS):
                b = a + BATCH_ROWS
                w = None if wall is None else wall[a:b]
                self._write_control(t_s[a:b], w, torques[a:b], u[a:b], S[a:b], rho[a:b])

    def _write_control_rows(self, t_s: np.ndarray, wall: np.ndarray | None, payload: list) -> None:
        n, n_r, n_f = len(t_s), len(self.robot_ids), len(self.follower_ids)
        torques = np.stack([p[0] for p in payload]).reshape(n, n_r, 2)
        u, S, rho = (np.stack([p[k] for p in payload]).reshape(n, n_f, 2) for k in (1, 2, 3))
        self._write_control(t_s, wall, torques, u, S, rho)

    def _write_control(
        self,
        t_s: np.ndarray,
        wall: np.ndarray | None,
        torques: np.ndarray,
        u: np.ndarray,
        S: np.ndarray,
        rho: np.ndarray,
    ) -> None:
        for i, r in enumerate(self.robot_ids):
            self._send_scalars(f"torques/{r}", t_s, wall, torques[:, i, :])
        for i, f in enumerate(self.follower_ids):
            self._send_scalars(f"control/u/{f}", t_s, wall, u[:, i, :])
            self._send_scalars(f"control/S/{f}", t_s, wall, S[:, i, :])
            self._send_scalars(f"control/rho/{f}", t_s, wall, rho[:, i, :])

    # --- network, plant timing, input ages ---------------------------------------------------

    def set_link_health(self, health: Mapping[tuple[int, int], str]) -> None:
        """Set the health ("fresh", "late", "lost") the scene draws graph links with, without series."""
        with self._lock:
            colours = self._link_colours.copy()  # copy: buffered frames keep the colours they captured
            for edge, state in health.items():
                i = self._edge_index.get((int(edge[0]), int(edge[1])))
                if i is not None:
                    colours[i] = HEALTH_COLOURS.get(state, HEALTH_COLOURS["unknown"])
            self._link_colours = colours
            self._links_known = True

    def log_links(
        self,
        t_s: float,
        health: Mapping[tuple[int, int], str],
        latency_ms: Mapping[tuple[int, int], float] | None = None,
        loss: Mapping[tuple[int, int], float] | None = None,
    ) -> None:
        """Link state at sim time ``t_s`` (s), keyed by (sender, receiver).

        ``health`` in {"fresh", "late", "lost"} colours the links (green/orange/red) in the following
        scene frames (links are drawn with the robots, at the scene rate). ``latency_ms``: one-way
        latency (ms) -> network/<s>-<r>/latency_ms; ``loss``: loss fraction 0..1 -> network/<s>-<r>/loss.
        """
        with self._lock:
            if self._closed:
                return
            self.set_link_health(health)
            lat = {(int(k[0]), int(k[1])): float(v) for k, v in (latency_ms or {}).items()}
            los = {(int(k[0]), int(k[1])): float(v) for k, v in (loss or {}).items()}
            if lat or los:
                self._buffer("links", t_s, (lat, los))

    def _write_link_rows(self, t_s: np.ndarray, wall: np.ndarray | None, payload: list) -> None:
        for which, suffix in ((0, "latency_ms"), (1, "loss")):
            unit = "latency (ms)" if suffix == "latency_ms" else "loss"
            self._write_keyed(
                t_s,
                wall,
                [p[which] for p in payload],
                lambda k, s=suffix: f"network/{_link_name(*k)}/{s}",
                lambda k, u=unit: f"{k[0]}->{k[1]} {u}",
            )

    def log_plant_timing(self, t_s: float, lateness_ms: float, overruns: float) -> None:
        """Plant loop timing at sim time ``t_s`` (s): how late the step started (ms) and the overrun
        count as the plant reports it -> plant/lateness_ms, plant/overruns."""
        with self._lock:
            if self._closed:
                return
            self._buffer("plant", t_s, (float(lateness_ms), float(overruns)))

    def _write_plant_rows(self, t_s: np.ndarray, wall: np.ndarray | None, payload: list) -> None:
        values = np.array(payload, dtype=float).reshape(len(t_s), 2)
        self._send_scalars("plant/lateness_ms", t_s, wall, values[:, 0])
        self._send_scalars("plant/overruns", t_s, wall, values[:, 1])

    def log_input_ages(self, t_s: float, robot: int, ages_s: Mapping[int, float]) -> None:
        """Ages (s) of the newest input ``robot`` had from each source robot at sim time ``t_s`` (s)
        -> input_ages/<robot>/<source>."""
        with self._lock:
            if self._closed:
                return
            self._buffer("input_ages", t_s, {(int(src), int(robot)): float(a) for src, a in ages_s.items()})

    def _write_input_age_rows(self, t_s: np.ndarray, wall: np.ndarray | None, payload: list) -> None:
        self._write_keyed(
            t_s, wall, payload, lambda k: f"input_ages/{k[1]}/{k[0]}", lambda k: f"{k[0]}->{k[1]} age (s)"
        )

    def _write_keyed(
        self, t_s: np.ndarray, wall: np.ndarray | None, payload: list[dict], entity_of: Any, name_of: Any
    ) -> None:
        """Rows of {(sender, receiver): value} -> one scalar series per key (keys may come and go)."""
        per_key: dict[tuple[int, int], list[int]] = {}
        for row, values in enumerate(payload):
            for key in values:
                per_key.setdefault(key, []).append(row)
        for key, rows in per_key.items():
            entity = entity_of(key)
            if entity not in self._named:
                self._name_series(entity, [name_of(key)])  # a link or source not in the scenario's graph
            idx = np.array(rows)
            vals = np.array([payload[r][key] for r in rows], dtype=float)
            self._send_scalars(entity, t_s[idx], None if wall is None else wall[idx], vals)

    # --- events and lifecycle ----------------------------------------------------------------

    def log_event(self, t_s: float, text: str, level: str = "INFO") -> None:
        """A text event at sim time ``t_s`` (s) -> events (rerun levels: TRACE DEBUG INFO WARN ERROR CRITICAL).
        Sent at once: events are rare and should not wait behind a buffer."""
        with self._lock:
            if self._closed:
                return
            level = level.upper()
            level = "WARN" if level == "WARNING" else level
            t = np.array([float(t_s)])
            wall = np.array([time.time_ns()], np.int64) if self.wall_time else None
            self._rec.send_columns(
                "events", indexes=self._indexes(t, wall), columns=rr.TextLog.columns(text=[str(text)], level=[level])
            )

    def flush(self) -> None:
        """Send every buffered row to the sinks now (does not wait for the sinks to write them)."""
        with self._lock:
            if self._closed:
                return
            self._flush_buffers()
            self._rec.flush(timeout_sec=0.0)

    def close(self) -> None:
        """Send the buffered rows, flush and disconnect the sinks. Idempotent, never raises: safe in
        ``finally`` blocks and on a signal-handler path."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
            try:
                self._flush_buffers()
            except Exception:  # a failing send must not prevent the disconnect below
                log.exception("TeamRecorder: sending buffered rows failed")
            try:
                self._rec.flush(timeout_sec=CLOSE_FLUSH_TIMEOUT_S)
            except Exception as exc:  # e.g. a --connect viewer that never answered
                log.warning("TeamRecorder: flush did not complete: %s", exc)
            try:
                self._rec.disconnect()
            except Exception as exc:
                log.warning("TeamRecorder: disconnect failed: %s", exc)

    @property
    def closed(self) -> bool:
        return self._closed

    def __enter__(self) -> TeamRecorder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


# --- whole runs -----------------------------------------------------------------------------


def record_run(record: RunRecord, path: Path, recording_id: str | None = None, scene_hz: float = SCENE_HZ) -> Path:
    """Write a finished in-process run (``record.finish()`` done) to the .rrd file ``path``.

    Goes through :class:`TeamRecorder`'s batch methods, so the file has the same layout as a live
    recording. The in-process mailbox delivers every share one control period later, so every link
    is drawn "fresh"; no latency or loss series are written (there is no network). Returns ``path``.
    """
    path = Path(path)
    with TeamRecorder(record.scenario, path=path, recording_id=recording_id, scene_hz=scene_hz) as rec:
        rec.log_event(0.0, f"in-process simulation: {record.scenario.name}, controller {record.scenario.controller}")
        rec.set_link_health({e: "fresh" for e in rec.edges})
        rec.log_ground_truth_batch(record.t, record.states, record.errors)
        rec.log_control_batch(record.t_control, record.torques, record.u, record.S, record.rho)
        if len(record.t):
            summary = f"run finished: {len(record.t)} samples, final E = {float(record.E[-1]):.4g} m"
            rec.log_event(float(record.t[-1]), summary)
    return path


# --- reading back -------------------------------------------------------------------------


def _entity(entity: str) -> str:
    return "/" + entity.strip("/")


def read_scalars(path: Path, entity: str) -> tuple[np.ndarray, np.ndarray]:
    """Read the Scalars of ``entity`` (e.g. "errors/E") from the .rrd ``path`` with rerun's reader.

    Returns (sim_time in s, shape (rows,), values (rows, k)), sorted by sim_time. Rows without a
    sim_time index are ignored. Raises KeyError when the entity has no scalars in the file.
    """
    ent = _entity(entity)
    stream = (
        rr.chunk.RrdReader(Path(path))
        .stream()
        .filter(content=ent, is_static=False, has_timeline=SIM_TIME, components="Scalars:scalars")
    )
    batches = [c.to_record_batch() for c in stream if c.entity_path == ent]
    if not batches:
        raise KeyError(f"{path}: no scalars at {ent}")
    times: list[np.ndarray] = []
    values: list[np.ndarray] = []
    for b in batches:
        t = b.column(SIM_TIME).cast(pa.int64()).to_numpy(zero_copy_only=False)
        col = b.column("Scalars:scalars")
        lengths = col.value_lengths().to_numpy(zero_copy_only=False)
        if lengths.size and np.any(lengths != lengths[0]):
            raise ValueError(f"{path}: rows of {ent} have different numbers of scalars: {sorted(set(lengths))}")
        flat = col.flatten().to_numpy(zero_copy_only=False).astype(np.float64)
        k = int(lengths[0]) if lengths.size else 0
        times.append(t)
        values.append(flat.reshape(len(t), k))
    ks = {v.shape[1] for v in values}
    if len(ks) > 1:
        raise ValueError(f"{path}: rows of {ent} have different numbers of scalars: {sorted(ks)}")
    t_ns = np.concatenate(times)
    order = np.argsort(t_ns, kind="stable")
    return t_ns[order] / 1e9, np.concatenate(values)[order]


def entity_paths(path: Path, temporal_only: bool = False) -> set[str]:
    """Every entity path (leading "/") in the recording at ``path``."""
    stream = rr.chunk.RrdReader(Path(path)).stream()
    if temporal_only:
        stream = stream.filter(is_static=False)
    return {c.entity_path for c in stream}


def row_count(path: Path, entity: str, component: str | None = None) -> int:
    """Number of temporal rows logged at ``entity`` (optionally only rows holding ``component``,
    e.g. "Points2D:positions")."""
    ent = _entity(entity)
    kwargs: dict[str, Any] = {"content": ent, "is_static": False}
    if component is not None:
        kwargs["components"] = component
    return sum(c.num_rows for c in rr.chunk.RrdReader(Path(path)).stream().filter(**kwargs) if c.entity_path == ent)


__all__ = [
    "TeamRecorder",
    "record_run",
    "read_scalars",
    "entity_paths",
    "row_count",
    "APPLICATION_ID",
    "SCENE_HZ",
    "HEALTH_COLOURS",
]
