"""``formation monitor``: listens to everything, commands nothing, computes E(t), logs to Rerun.

It subscribes to every robot's sensor, command and share messages of the namespace, to the
diagnostics and to the liveliness of every process. It assembles the ground truth of each sensor
instant once every robot's sample for it has arrived, and the control of each tick once every
robot's command for it has arrived, and streams both to a Rerun recording (``DIR/recording.rrd``
by default; ``--rerun-serve`` / ``--rerun-connect`` for a live viewer) through the same
:class:`~formation.tools.recording.recorder.TeamRecorder` as ``formation simulate --rerun``. At the end it writes
``metrics.json`` and ``timeseries.npz`` (the schema of ``formation simulate``). It publishes
nothing but its liveliness token, so stopping it cannot change the control.
"""

from __future__ import annotations

import logging
import time
from collections import deque
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import numpy as np

from formation.errors import LockstepTimeout
from formation.faults import link_name
from formation.net.inbox import Arrival, Kind
from formation.net.shell import ProcessShell, setup_logging
from formation.options import MonitorOptions
from formation.results import RunRecord
from formation.schedule import Schedule
from formation.spool import HEAP_TRIMMER, remove_spool, spool_dir
from formation.stats import percentile

from .live import close_recorder, open_recorder

log = logging.getLogger("formation.monitor")

FIGURES_KEPT = 10_000  # latency samples kept per figure (the newest: 100 s of shares at 100 Hz), for percentiles


class Monitor:
    """Assembles the team's messages into ground-truth and control rows of a :class:`RunRecord`."""

    def __init__(self, shell: ProcessShell, recorder: Any = None):
        self.shell = shell
        s = shell.scenario
        self.scenario = s
        self.sched = Schedule.of(s)
        self.ids = s.robot_ids
        self.row = {r: k for k, r in enumerate(self.ids)}
        self.followers = [f.id for f in s.followers]
        self.hears = {f.id: tuple(f.hears) for f in s.followers}
        self.recorder = recorder
        bus = shell.bus
        for kind in (Kind.SENSOR, Kind.CMD, Kind.SHARE):  # every robot's: the key's robot is the message's
            bus.subscribe(f"{bus.keys.root}/robot/*/{kind.value}", kind.value, shell.inbox.handler(kind))
        bus.subscribe(f"{bus.keys.root}/diag/**", "diag", shell.inbox.handler(Kind.DIAG))
        self.samples: dict[int, dict[int, Any]] = {}  # step -> robot -> state (list, or held array)
        self.commands: dict[int, dict[int, dict[str, Any]]] = {}
        self.shares: dict[int, dict[int, dict[str, Any]]] = {}
        # the newest share's S and rho per follower, as decoded (lists): one array per tick is built
        self.last_s: dict[int, Any] = {r: (0.0, 0.0) for r in self.followers}
        self.last_rho: dict[int, Any] = {r: (0.0, 0.0) for r in self.followers}
        self.diag: dict[str, dict[str, Any]] = {}
        # the full-rate record, in files under OUT/.spool/monitor-<pid>/ (flat memory in long runs)
        self.spool = spool_dir(shell.options.out, shell.role) if shell.options.out is not None else None
        self.record = RunRecord.empty(s, self.spool)
        self.next_sample_step = 0
        self.next_control_step = 0
        self.give_up_steps = s.rates.physics_hz // 2  # wall clock: an instant 0.5 s old is lost for good
        self.incomplete_samples = 0
        self.incomplete_ticks = 0
        self.late_messages = 0  # samples, commands, shares for an instant already written or given up
        # robots whose samples come off the sensor grid (a bridge stamps the odometry's own instant):
        # binned into the sensor period they fall in, and held over a period that got none
        self.off_grid: set[int] = set()
        self.newest_bin: dict[int, int] = {}
        self.held: dict[int, Any] = {}
        self.held_samples = 0
        # latency figures are percentiles of the recent past: bounded, whatever the run's length
        self.share_latency_ms: dict[int, deque[float]] = {r: deque(maxlen=FIGURES_KEPT) for r in self.ids}
        self.last_progress = time.monotonic()
        self.t_now = 0.0  # newest simulated time seen, s
        self._events_seen: dict[str, int] = {}
        self._link_totals: dict[tuple[int, int], dict[str, float]] = {}  # (sender, receiver) -> totals
        self._rejected_seen: dict[str, int] = {}
        self._windows = sorted(
            (when, f"fault window {edge} ({self._outage_text(o)}): {when:g} s")
            for o in s.network.outages
            for when, edge in ((o.start_s, "opens"), (o.end_s, "closes"))
            if np.isfinite(when)
        )
        self.log_lag_s: deque[float] = deque(maxlen=FIGURES_KEPT)  # wall-clock runs: message sent -> logged

    @property
    def complete(self) -> bool:
        return self.next_sample_step >= self.sched.end_sensor_step

    # ------------------------------------------------------------ intake
    def on_alive(self, role: str, up: bool) -> None:
        """Liveliness of every process, as events (called from a Zenoh thread: only queue it)."""
        self.shell.inbox.put(Kind.ALIVE, None, {"role": role, "up": up})

    def _take(self, arrivals: Iterable[Arrival]) -> None:
        # One pass, the least work per message (a 100-robot team sends 30 000 a second): a sample's
        # state stays the decoded list until its instant is complete, then the instant's states
        # become one array (_ground_truth), not one array per message. A robot outside the scenario
        # or a step beyond the run's end never gets here: the bus's admission refused and counted it
        # (wrong_robot, future_step; formation/net/admission.py).
        sensor, cmd, share = Kind.SENSOR, Kind.CMD, Kind.SHARE
        commands, shares, latency = self.commands, self.shares, self.share_latency_ms
        wall = self.shell.clock == "wall"
        for a in arrivals:
            f = a.fields
            kind = a.kind
            if kind is sensor:
                self._take_sample(f["robot"], f)
                if wall:
                    self.log_lag_s.append(time.time() - a.envelope.sent_s)
                continue
            if kind is cmd:
                self._file(commands, f)
                continue
            if kind is share:
                latency[f["robot"]].append((a.time_s - a.envelope.sent_s) * 1000.0)
                self._file(shares, f)
                continue
            if kind is Kind.ALIVE:
                if self.recorder is not None:  # leaving once the run is complete is its normal end (INFO)
                    self.recorder.log_process(self.t_now, f["role"], f["up"], run_over=self.complete or None)
                continue
            if kind is Kind.DIAG:
                self._on_diag(f["role"], f["body"])
        self._assemble()
        self._assemble_control()

    def _event(self, text: str, level: str = "INFO", t_s: float | None = None) -> None:
        if self.recorder is not None:
            self.recorder.log_event(self.t_now if t_s is None else t_s, text, level)

    @staticmethod
    def _outage_text(o: Any) -> str:
        parts = [
            f"{k} {getattr(o, k)}" for k in ("channel", "robot", "sender", "receiver") if getattr(o, k) is not None
        ]
        return ", ".join(parts) or "every link"

    def _on_diag(self, role: str, body: dict[str, Any]) -> None:
        """Diagnostics are free-form: one that does not have the expected shape is counted and dropped."""
        try:
            self._use_diag(role, body)
        except (KeyError, TypeError, ValueError, IndexError, AttributeError) as exc:
            self.shell.bus.reject("bad_diag", f"diag of {role}: {type(exc).__name__}: {exc}")

    def _use_diag(self, role: str, body: dict[str, Any]) -> None:
        self.diag[role] = body
        if self.recorder is None:
            return
        t = self.t_now
        rejected = body.get("rejected") if isinstance(body.get("rejected"), dict) else {}
        total = sum(int(v) for v in rejected.values() if isinstance(v, int))
        if total > self._rejected_seen.get(role, 0):
            reasons = ", ".join(f"{k} {v}" for k, v in sorted(rejected.items()))
            self._event(
                f"{role} rejected {total - self._rejected_seen.get(role, 0)} message(s) ({reasons} so far)", "WARN"
            )
            self._rejected_seen[role] = total
        events = body.get("events") or []
        seen = self._events_seen.get(role, 0)
        for ev in events[seen:] if isinstance(events, list) else []:
            if isinstance(ev, dict) and "text" in ev:
                self._event(str(ev["text"]), "WARN", float(ev.get("t_s", t)))
        self._events_seen[role] = len(events) if isinstance(events, list) else 0
        if role == "plant" and body.get("lateness_ms_p99") is not None:
            self.recorder.log_plant_timing(t, float(body["lateness_ms_p99"]), float(body.get("overruns", 0)))
        if role.startswith("agent/"):
            robot = int(role.split("/")[1])
            ages = body.get("input_age_ms") or {}
            self.recorder.log_input_ages(
                t,
                robot,
                {
                    int(j): a["p50"] / 1000.0
                    for j, a in ages.items()
                    if isinstance(a, dict) and a.get("p50") is not None
                },
            )
            self._link_health(robot, body.get("links") or {}, t)

    def _link_health(self, robot: int, links: dict[str, Any], t: float) -> None:
        """Per incoming share link of ``robot``: loss over the last diagnostics period and the delay.

        ``links`` is the agent's diagnostics (JSON keys); each link of the graph is looked up by its key.
        """
        health, latency, loss = {}, {}, {}
        stale_ms = self.scenario.agent.stale_after_ms
        for sender in self.hears[robot]:
            c = links.get(link_name("share", sender, robot))
            if not isinstance(c, dict):
                continue
            link = (sender, robot)
            prev = self._link_totals.get(link, {"sent": 0, "delivered": 0})
            sent = c.get("sent", 0) - prev["sent"]
            delivered = c.get("delivered", 0) - prev["delivered"]
            self._link_totals[link] = {"sent": c.get("sent", 0), "delivered": c.get("delivered", 0)}
            frac = 1.0 - delivered / sent if sent > 0 else 0.0
            loss[link] = max(0.0, frac)
            latency[link] = float(c.get("delay_p50_ms", 0.0))
            health[link] = (
                "lost"
                if sent > 0 and delivered == 0
                else ("late" if frac > 0.2 or latency[link] > stale_ms else "fresh")
            )
        if health:
            self.recorder.log_links(t, health, latency, loss)

    # ------------------------------------------------------------ assembly
    def _file(self, by_step: dict[int, dict[int, dict[str, Any]]], f: dict[str, Any]) -> None:
        """File a command or share under its step, unless that step's row is written (or given up):
        there it would stay for the whole run (e.g. the leader's share, often after the followers'
        completed the row: one entry per tick, and the monitor's memory grew with it)."""
        step = f["step"]
        if step < self.next_control_step:
            self.late_messages += 1
            return
        got = by_step.get(step)
        if got is None:
            got = by_step[step] = {}
        got[f["robot"]] = f

    def _take_sample(self, robot: int, f: dict[str, Any]) -> None:
        """File a sample under its sensor instant: its own step, or (off the grid, wall clock) the
        instant of the sensor period it was measured in."""
        step = f["step"]
        period = self.sched.sensor_steps
        if step % period and self.shell.clock == "wall":
            self.off_grid.add(robot)
            step -= step % period
        if step < self.next_sample_step:  # its instant is written (or given up)
            self.late_messages += 1
            return
        self.samples.setdefault(step, {})[robot] = f["state"]  # the decoded list: one array per instant
        self.newest_bin[robot] = max(self.newest_bin.get(robot, -1), step)

    def _hold_missing(self, step: int, got: dict[int, Any] | None) -> dict[int, Any] | None:
        """An off-grid robot with no sample in this period but a later one: its last state holds."""
        missing = [r for r in self.off_grid if (got is None or r not in got) and r in self.held]
        missing = [r for r in missing if self.newest_bin.get(r, -1) > step]
        if not missing:
            return got
        got = dict(got or {})
        for r in missing:
            got[r] = self.held[r]
            self.held_samples += 1
        self.samples[step] = got
        return got

    def _assemble(self) -> None:
        """Turn complete sensor instants into ground-truth rows, in step order."""
        n = len(self.ids)
        while not self.complete:
            step = self.next_sample_step
            got = self.samples.get(step)
            if self.off_grid and (got is None or len(got) < n):
                got = self._hold_missing(step, got)
            if got is not None and len(got) == n:
                for r in self.off_grid:
                    self.held[r] = got[r]
                del self.samples[step]
                self._ground_truth(step, got)
                self.next_sample_step += self.sched.sensor_steps
                self.last_progress = time.monotonic()
            elif self.shell.clock == "wall" and any(
                s > step + self.give_up_steps and len(v) == n for s, v in self.samples.items()
            ):
                # an instant well after this one is complete: this one lost a sample for good. Only
                # in wall time: callbacks on several threads may deliver one instant's samples out of
                # order, and in lockstep nothing is ever lost.
                self.incomplete_samples += 1
                self.samples.pop(step, None)
                self.next_sample_step += self.sched.sensor_steps
            else:
                break

    def _ground_truth(self, step: int, got: dict[int, Any]) -> None:
        states = np.array([got[r] for r in self.ids], dtype=float)
        t = self.sched.seconds(step)
        errors = self.record.add_ground_truth(t, states)
        self.t_now = max(self.t_now, t)
        if self.recorder is not None:
            self.recorder.log_ground_truth(t, states, errors)
            while self._windows and self._windows[0][0] <= t:  # scheduled fault windows, as they pass
                when, text = self._windows.pop(0)
                self._event(text, "WARN", when)

    def _assemble_control(self) -> None:
        """Turn complete control ticks (every robot's command) into control rows, in step order."""
        n = len(self.ids)
        cs = self.sched.control_steps
        while self.next_control_step < self.sched.total_steps:
            step = self.next_control_step
            cmds = self.commands.get(step)
            # a share tick's row also waits for every follower's share (S, rho are sent after the command)
            shares_due = self.sched.shares_at(self.sched.tick_of(step))
            have_shares = not shares_due or all(r in self.shares.get(step, {}) for r in self.followers)
            if cmds is not None and len(cmds) == n and have_shares:
                self._control(step, self.commands.pop(step), self.shares.pop(step, {}))
                self.next_control_step += cs
            elif any(s > step + self.give_up_steps and len(v) == n for s, v in self.commands.items()):
                self.incomplete_ticks += 1
                self.commands.pop(step, None)
                self.shares.pop(step, None)
                self.next_control_step += cs
            else:
                break

    def _control(self, step: int, cmds: dict[int, dict[str, Any]], shares: dict[int, dict[str, Any]]) -> None:
        zero = (0.0, 0.0)
        for r, share in shares.items():  # between shares (share_hz < control_hz) the last ones hold
            if r in self.last_s:  # the leader's share carries no S or rho of a follower
                self.last_s[r] = share["S"]
                self.last_rho[r] = share["rho"]
        t = self.sched.seconds(step)
        torques = np.array([cmds[r].get("tau", zero) for r in self.ids], dtype=float)
        u = np.array([cmds[r].get("u", zero) for r in self.followers], dtype=float)
        S = np.array([self.last_s[r] for r in self.followers], dtype=float)
        rho = np.array([self.last_rho[r] for r in self.followers], dtype=float)
        self.record.add_control(t, torques, u, S, rho)
        if self.recorder is not None:
            self.recorder.log_control(t, torques, u, S, rho)

    # ------------------------------------------------------------ run
    def run(self, lockstep_timeout_s: float) -> None:
        """Assemble the run until every sensor instant is in (or the run is over or stopped)."""
        start = self.shell.wait_start()
        if start is None:
            return
        self._event(f"run started ({self.shell.clock} clock)")
        sched = self.sched
        end_wall = start.t0_wall_s + sched.total_steps / sched.physics_hz + 5.0
        timeout = lockstep_timeout_s
        self.last_progress = time.monotonic()
        while not self.complete and not self.shell.stopping:
            items = self.shell.inbox.drain(0.2)
            self._take(items)
            HEAP_TRIMMER.maybe()
            if self.recorder is not None:
                own = dict(self.shell.bus.rejected)
                if sum(own.values()) > self._rejected_seen.get("monitor", 0):
                    self._on_diag("monitor", {"rejected": own})
                if not items:  # idle: rows wait at most the recorder's flush interval (busy, it batches itself)
                    self.recorder.send_due()
            if self.shell.clock == "wall" and time.time() > end_wall:
                missing = (sched.end_sensor_step - self.next_sample_step) // sched.sensor_steps
                log.warning("monitor: run over with %d sensor instants not yet complete", missing)
                break
            if self.shell.clock == "lockstep" and time.monotonic() - self.last_progress > timeout:
                raise LockstepTimeout(
                    f"monitor: no complete sensor instant for {timeout:g} s (waiting for step {self.next_sample_step})"
                )
        # the last commands and shares may still be in flight: wait for them, briefly
        deadline = time.monotonic() + 1.0
        while self.next_control_step < sched.total_steps and time.monotonic() < deadline:
            self._take(self.shell.inbox.drain(max(0.0, deadline - time.monotonic())))
        if self.shell.stopping:
            self._event(f"run stopped: {self.shell.stop_reason}", "WARN")

    def _flush_remaining(self) -> None:
        """At the end: keep every complete instant still held back by an earlier incomplete one."""
        n = len(self.ids)
        for step in sorted(self.samples):
            got = self.samples.pop(step)
            if step < self.next_sample_step:
                continue
            if len(got) == n:
                self._ground_truth(step, got)
            else:
                self.incomplete_samples += 1

    def finish(self, out: Path | None) -> dict[str, Any] | None:
        """Write metrics.json and timeseries.npz into ``out`` (if given); return the metrics (None: no data)."""
        try:
            return self._results(out)
        finally:
            remove_spool(self.spool)  # the record's arrays (views of the files) stay readable while held

    def _results(self, out: Path | None) -> dict[str, Any] | None:
        self._flush_remaining()
        record = self.record.finish()
        if len(record.t) == 0:
            log.warning("monitor: no complete sensor instant received; nothing to write")
            return None
        lat = {
            str(r): {"p50": percentile(v, 50), "p99": percentile(v, 99)} for r, v in self.share_latency_ms.items() if v
        }
        lag_ms = [x * 1000.0 for x in self.log_lag_s]
        record.extra = {
            "monitor": {
                "complete": self.complete,
                "incomplete_samples": self.incomplete_samples,
                "held_samples": self.held_samples,  # off-grid robots' periods without a sample of their own
                "incomplete_ticks": self.incomplete_ticks,
                "late_messages": self.late_messages,  # for an instant already written: not kept
                "rejected": dict(self.shell.bus.rejected),
                "rejected_by_sender": self.shell.bus.rejected_by_sender(),
                "share_latency_to_monitor_ms": lat,
                "sample_lag_ms_p50": percentile(lag_ms, 50),
                "sample_lag_ms_p99": percentile(lag_ms, 99),
            },
        }
        if out is None:
            return record.metrics()
        return record.save(out)


def main(options: MonitorOptions) -> int:
    """Run the monitor until the run is over; write its results (every exit path, signals included)."""
    setup_logging(options.role)
    with ProcessShell(options.role, options.process) as shell:
        recorder = open_recorder(options, shell)
        monitor = Monitor(shell, recorder)
        shell.bus.watch_alive(monitor.on_alive)
        try:
            monitor.run(options.process.lockstep_timeout_s)
            return 0
        finally:
            try:
                m = monitor.finish(options.process.out)
                if m is not None:
                    idx = m["indices"]["paper"]
                    log.info("monitor: %d samples, RMSE %.4f, final E %.4f m", m["samples"], idx["RMSE"], m["final_E"])
            finally:
                close_recorder(recorder)
