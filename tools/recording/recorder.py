"""The Rerun recorder shared by the in-process simulation and the networked monitor.

Both write through :class:`TeamRecorder`, so a recording of a simulated run and one of a networked
run have the same entities, series names, timelines and default layout (see
:mod:`formation.tools.recording.layout`), and can be compared (or merged with ``rerun rrd merge``).

Rates: the time series keep the full rate they are given (the sensor rate for errors and E, the
control rate for torques and control); the 2D scene is decimated to ``scene_hz`` (20 Hz by default,
:mod:`~formation.tools.recording.scene`): it is for looking at, and at 1 kHz it would be most of the
file for no visible gain.

Each kind of row (ground truth, control, links, plant timing, input ages) is a buffered
:class:`~formation.tools.recording.sending.Stream`: rows are sent when ``flush_rows`` are waiting or
``flush_interval_s`` of wall time has passed since the last send, and on :meth:`TeamRecorder.flush` /
:meth:`TeamRecorder.close`. Each send is one chunk in the file: a recorder with a live viewer sends
often (a latency bound), one that only writes a file sends large chunks, because the viewer takes
long to assemble a view from thousands of small chunks (a wall-clock run once made 2 200 of ~25 rows).
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np
import rerun as rr

from formation.metrics import total_error
from formation.results import RunRecord
from formation.scenario import Scenario
from formation.tools.recording import layout as L
from formation.tools.recording.layout import APPLICATION_ID, HEALTH_COLOURS
from formation.tools.recording.scene import SceneFrames
from formation.tools.recording.sending import Sender, Stream

log = logging.getLogger(__name__)

SCENE_HZ = 20.0  # rate of the 2D scene (frames per simulated second)
FLUSH_ROWS = 100  # with a live sink: send a stream's rows once this many are waiting
FLUSH_INTERVAL_S = 0.25  # ... or once this much wall time passed since the last send (live latency bound)
FILE_FLUSH_ROWS = 1000  # file only: rows per chunk
FILE_FLUSH_INTERVAL_S = 10.0  # file only: bounds what a killed process loses
BATCH_ROWS = 1000  # rows per send_columns call when writing whole arrays (chunk size in the file)
CLOSE_FLUSH_TIMEOUT_S = 5.0  # close() waits at most this long for the sinks to take the data


class TeamRecorder:
    """One long-lived Rerun recording of a team run (application id ``formation-hil``).

    Sinks: a file when ``path`` is given, a gRPC server on 127.0.0.1:``serve_grpc_port`` that viewers
    connect to (``rerun rerun+http://127.0.0.1:PORT/proxy``) when asked, and a connection to a running
    viewer or proxy at ``connect_url`` (e.g. ``rerun+http://127.0.0.1:9876/proxy``). A viewer is never
    spawned (headless machines). Several processes sharing a ``recording_id`` write one recording.

    Robot arrays are in scenario order (``scenario.robot_ids``: followers, then the leader); follower
    arrays in ``scenario.followers`` order. ``wall_time=True`` stamps every temporal row with the wall
    clock as well (a second timeline; sim_time stays the one the recording opens on). Call
    :meth:`close` on every exit path (it is idempotent); the recorder is also a context manager.
    Logging after close is silently ignored, so a late callback in a monitor thread cannot raise.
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
        flush_rows: int | None = None,
        flush_interval_s: float | None = None,
        write_footer: bool = True,
        wall_clock_ns: Callable[[], int] = time.time_ns,
    ) -> None:
        """``flush_rows`` / ``flush_interval_s`` default to FLUSH_ROWS / FLUSH_INTERVAL_S with a live
        sink, FILE_FLUSH_ROWS / FILE_FLUSH_INTERVAL_S with a file only. ``write_footer=False`` keeps
        the file sink's memory flat on long runs (no manifest; ``rerun rrd optimize`` adds one later).
        ``wall_clock_ns`` is the wall clock rows are stamped with (ns since the epoch; tests replay a run
        with a clock of their own). A ``connect_url`` nobody listens on makes this constructor and
        :meth:`close` wait ~5 s each (rerun's connection timeout), then carry on."""
        if path is None and serve_grpc_port is None and connect_url is None:
            raise ValueError("TeamRecorder needs a sink: a path, serve_grpc_port or connect_url")
        live = serve_grpc_port is not None or connect_url is not None
        self.scenario = scenario
        self.path = Path(path) if path is not None else None
        self.wall_time = wall_time
        self._wall_clock_ns = wall_clock_ns
        self.scene_hz = float(scene_hz)
        self._scene = SceneFrames(scenario, scene_hz)  # raises on a bad scene_hz, before any sink opens
        self.flush_rows = max(1, int(flush_rows if flush_rows is not None else FLUSH_ROWS if live else FILE_FLUSH_ROWS))
        default_interval = FLUSH_INTERVAL_S if live else FILE_FLUSH_INTERVAL_S
        self.flush_interval_s = float(flush_interval_s if flush_interval_s is not None else default_interval)

        self.robot_ids: tuple[int, ...] = scenario.robot_ids
        self.follower_ids: tuple[int, ...] = tuple(f.id for f in scenario.followers)
        self.leader_id: int = scenario.leader.id
        self.edges: list[tuple[int, int]] = scenario.graph.edges()
        self.end_s = float(scenario.duration_s)
        self._edge_index = {e: i for i, e in enumerate(self.edges)}
        self._link_colours = np.tile(np.array(HEALTH_COLOURS["unknown"], np.uint8), (len(self.edges), 1))
        self._links_known = False  # draw links only once some health was reported

        # RLock, not Lock: close() may run from a signal handler that interrupted a flush in this thread.
        self._lock = threading.RLock()
        self._closed = False
        self._streams: dict[str, Stream] = {
            "ground_truth": Stream(self._write_ground_truth),
            "control": Stream(self._write_control),
            "links": Stream(self._write_links, keyed=True),
            "plant": Stream(self._write_plant),
            "input_ages": Stream(self._write_input_ages, keyed=True),
        }
        self._last_send = time.monotonic()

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
        self._send = Sender(self._rec, L.log_static(self._rec, scenario))

    def blueprint(self) -> Any:
        """The default layout sent with the recording (:func:`layout.blueprint`)."""
        return L.blueprint(self.edges)

    # --- buffering -------------------------------------------------------------------------

    def _add(self, stream: str, t_s: float, fields: tuple[Any, ...]) -> None:
        """Buffer one row (caller holds the lock and checked ``closed``); send when due."""
        s = self._streams[stream]
        s.add(t_s, self._wall_clock_ns() if self.wall_time else None, fields)
        if len(s) >= self.flush_rows or time.monotonic() - self._last_send >= self.flush_interval_s:
            self._send_all()

    def _send_all(self) -> None:
        self._last_send = time.monotonic()
        for s in self._streams.values():
            s.send()

    def _write_arrays(self, stream: str, t_s: np.ndarray, wall_ns: np.ndarray | None, fields: tuple) -> None:
        """Many rows at once, straight to the stream's writer in BATCH_ROWS slices (buffered rows first,
        so each entity stays in time order). ``wall_ns`` is used only with ``wall_time=True``."""
        self._send_all()
        wall = np.asarray(wall_ns, np.int64) if (self.wall_time and wall_ns is not None) else None
        for a in range(0, len(t_s), BATCH_ROWS):
            b = a + BATCH_ROWS
            self._streams[stream].write(t_s[a:b], None if wall is None else wall[a:b], tuple(f[a:b] for f in fields))

    # --- ground truth and scene -------------------------------------------------------------

    def log_ground_truth(self, t_s: float, states: np.ndarray, errors: np.ndarray) -> None:
        """One ground-truth sample at sim time ``t_s`` (s).

        ``states``: (robots, 5) = x_m, y_m (head point), theta_rad, v_mps, omega_radps, scenario order.
        ``errors``: (followers, 2) formation error e_i (m). Logs errors/<id>, errors/E at full rate and
        a scene frame when ``t_s`` enters a new 1/scene_hz slot.
        """
        with self._lock:
            if not self._closed:
                # Link colours captured now, so a frame shows the health known when it was sampled.
                payload = (np.array(states, dtype=float), np.array(errors, dtype=float), self._link_colours)
                self._add("ground_truth", t_s, payload)

    def log_ground_truth_batch(
        self, t_s: np.ndarray, states: np.ndarray, errors: np.ndarray, wall_ns: np.ndarray | None = None
    ) -> None:
        """Many ground-truth samples at once: ``t_s`` (n,) s, ``states`` (n, robots, 5), ``errors``
        (n, followers, 2) m. Same output as n calls of :meth:`log_ground_truth`. ``wall_ns`` (n,) ns
        since the epoch: the rows' wall_time when the recorder has ``wall_time=True`` (without it these
        rows get no wall_time; a time of the call would be a lie)."""
        with self._lock:
            if self._closed:
                return
            t_s = np.asarray(t_s, dtype=float)
            n = len(t_s)
            states = np.asarray(states, dtype=float).reshape(n, len(self.robot_ids), 5)
            errors = np.asarray(errors, dtype=float).reshape(n, len(self.follower_ids), 2)
            colours = np.broadcast_to(self._link_colours, (n, *self._link_colours.shape))
            self._write_arrays("ground_truth", t_s, wall_ns, (states, errors, colours))

    def _write_ground_truth(self, t_s: np.ndarray, wall: np.ndarray | None, fields: tuple) -> None:
        states, errors, colours = fields
        states = states.reshape(len(t_s), len(self.robot_ids), 5)
        errors = errors.reshape(len(t_s), len(self.follower_ids), 2)
        for i, f in enumerate(self.follower_ids):
            self._send.scalars(L.errors_entity(f), t_s, wall, errors[:, i, :])
        # The same function RunRecord.E uses, so the logged E(t) is bit-identical to the record's.
        self._send.scalars(L.E_TOTAL, t_s, wall, total_error(errors))

        self._scene.write(self._send, t_s, wall, states, colours, self._links_known)

    # --- control ----------------------------------------------------------------------------

    def log_control(self, t_s: float, torques: np.ndarray, u: np.ndarray, S: np.ndarray, rho: np.ndarray) -> None:
        """One control tick at sim time ``t_s`` (s): ``torques`` (robots, 2) applied wheel torques
        (tau_right, tau_left) N m; ``u`` (followers, 2) commanded head acceleration m/s^2; ``S``
        (followers, 2) sliding variables; ``rho`` (followers, 2) adaptive gains."""
        with self._lock:
            if not self._closed:
                self._add("control", t_s, tuple(np.array(a, dtype=float) for a in (torques, u, S, rho)))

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
            t_s = np.asarray(t_s, dtype=float)
            n, n_r, n_f = len(t_s), len(self.robot_ids), len(self.follower_ids)
            torques = np.asarray(torques, dtype=float).reshape(n, n_r, 2)
            u, S, rho = (np.asarray(a, dtype=float).reshape(n, n_f, 2) for a in (u, S, rho))
            self._write_arrays("control", t_s, wall_ns, (torques, u, S, rho))

    def _write_control(self, t_s: np.ndarray, wall: np.ndarray | None, fields: tuple) -> None:
        n, n_r, n_f = len(t_s), len(self.robot_ids), len(self.follower_ids)
        torques = fields[0].reshape(n, n_r, 2)
        for i, r in enumerate(self.robot_ids):
            self._send.scalars(L.torques_entity(r), t_s, wall, torques[:, i, :])
        for quantity, values in zip(("u", "S", "rho"), fields[1:], strict=True):
            values = values.reshape(n, n_f, 2)
            for i, f in enumerate(self.follower_ids):
                self._send.scalars(L.control_entity(quantity, f), t_s, wall, values[:, i, :])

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
                self._add("links", t_s, (lat, los))

    def _write_links(self, t_s: np.ndarray, wall: np.ndarray | None, fields: tuple) -> None:
        for quantity, rows in zip(("latency_ms", "loss"), fields, strict=True):
            self._send.keyed(
                t_s,
                wall,
                rows,
                lambda k, q=quantity: L.link_entity(k[0], k[1], q),
                lambda k, q=quantity: L.link_series_name(k[0], k[1], q),
            )

    def log_plant_timing(self, t_s: float, lateness_ms: float, overruns: float) -> None:
        """Plant loop timing at sim time ``t_s`` (s): how late the step started (ms) and the overrun
        count as the plant reports it -> plant/lateness_ms, plant/overruns."""
        with self._lock:
            if not self._closed:
                self._add("plant", t_s, (float(lateness_ms), float(overruns)))

    def _write_plant(self, t_s: np.ndarray, wall: np.ndarray | None, fields: tuple) -> None:
        self._send.scalars("plant/lateness_ms", t_s, wall, fields[0])
        self._send.scalars("plant/overruns", t_s, wall, fields[1])

    def log_input_ages(self, t_s: float, robot: int, ages_s: Mapping[int, float]) -> None:
        """Ages (s) of the newest input ``robot`` had from each source robot at sim time ``t_s`` (s)
        -> input_ages/<robot>/<source>."""
        with self._lock:
            if not self._closed:
                self._add("input_ages", t_s, ({(int(src), int(robot)): float(a) for src, a in ages_s.items()},))

    def _write_input_ages(self, t_s: np.ndarray, wall: np.ndarray | None, fields: tuple) -> None:
        self._send.keyed(
            t_s,
            wall,
            fields[0],
            lambda k: L.input_age_entity(k[1], k[0]),
            lambda k: L.input_age_series_name(k[1], k[0]),
        )

    # --- events and lifecycle ----------------------------------------------------------------

    def log_event(self, t_s: float, text: str, level: str = "INFO") -> None:
        """A text event at sim time ``t_s`` (s) -> events (rerun levels: TRACE DEBUG INFO WARN ERROR CRITICAL).
        Sent at once: events are rare and should not wait behind a buffer."""
        with self._lock:
            if self._closed:
                return
            level = level.upper()
            level = "WARN" if level == "WARNING" else level
            self._send.event(t_s, self._wall_clock_ns() if self.wall_time else None, text, level)

    def log_process(self, t_s: float, role: str, up: bool, run_over: bool | None = None) -> None:
        """A process (``role``) appeared or went away at sim time ``t_s`` (s), as an event.

        A process that goes away once the run is over is the normal end of the run (INFO, "... down
        (end of run)"); before that it is a WARN. ``run_over`` says which; None: the run is over when
        ``t_s`` (the newest sample a monitor saw) is within one sensor period of the last sensor instant
        of the scenario's duration (a process's last sample and its leaving may arrive in either order)."""
        if run_over is None:
            last_sample_s = self.end_s - 1.0 / self.scenario.rates.sensor_hz
            run_over = float(t_s) >= last_sample_s - 1.0 / self.scenario.rates.sensor_hz - 1e-9
        if up:
            self.log_event(t_s, f"process {role} up")
        elif run_over:
            self.log_event(t_s, f"process {role} down (end of run)")
        else:
            self.log_event(t_s, f"process {role} down during the run", "WARN")

    def send_due(self) -> None:
        """Send the buffered rows if ``flush_interval_s`` of wall time passed since the last send.

        For a caller that is idle (no rows coming): rows do not wait longer than the interval, and a
        file-only recorder still writes large chunks. Flushing on every idle moment instead (a
        lockstep monitor is idle between most steps) made chunks of a few rows: the file sink keeps
        a manifest entry per chunk in memory (+22 MB per simulated minute of paper-100hz) and the
        file was three times larger."""
        with self._lock:
            if not self._closed and time.monotonic() - self._last_send >= self.flush_interval_s:
                self._send_all()

    def flush(self) -> None:
        """Send every buffered row to the sinks now (does not wait for the sinks to write them)."""
        with self._lock:
            if self._closed:
                return
            self._send_all()
            self._rec.flush(timeout_sec=0.0)

    def close(self) -> None:
        """Send the buffered rows, flush and disconnect the sinks. Idempotent, never raises: safe in
        ``finally`` blocks and on a signal-handler path."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
            try:
                self._send_all()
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
