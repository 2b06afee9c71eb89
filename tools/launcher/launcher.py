"""``formation run``: start the team as separate processes over Zenoh, run it, tear it down.

Children (each ``python -m formation.tools.cli.main <role> ...``): the plant, the leader, one agent per follower
and the monitor. The launcher is a Zenoh peer listening on a free loopback port; children connect
to it and to each other (every peer also listens, so gossip builds direct links).

Sequence: write ``DIR/scenario.toml`` (the resolved scenario every child reads) -> spawn children
-> wait for every child's liveliness token -> publish ``start`` (wall clock: t0 slightly in the
future) -> watch the children until they finish -> merge their results into ``DIR/metrics.json``.
A child that dies stops the run: the launcher waits long enough for the plant's command watchdog
to act, stops the rest, names the child with its last log lines and exits non-zero. Ctrl-C stops
every child cleanly; results written so far are kept. Teardown is SIGINT, then SIGTERM, then
SIGKILL, each with a timeout, so no process is left behind.
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import threading
import time
import uuid
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from formation.errors import EXIT_INTERRUPTED, EXIT_OK, BadInput, Diverged, RunFailed
from formation.net.bus import Bus
from formation.net.ports import LOOPBACK, free_port
from formation.net.secure import BANNER_PLAIN, SecureRun
from formation.net.shell import role_file
from formation.options import RecordingOptions, check_restart
from formation.scenario import Scenario

from .argv import child_argv
from .barrier import READY_TIMEOUT_S, START_DELAY_S, RoleWatch, start_run
from .bridged import FAKE_ROBOTS_ROLE, ExternalDiag, check_bridge_cmd, forgotten_bridge_hint
from .events import watch_events
from .grouping import agent_groups, group_role, hosted_roles, launcher_config
from .merge import merge_results
from .preflight import check_pacing
from .safety import (
    check_out_dir,
    check_port_free,
    divergence_of,
    divergence_text,
    ended_early,
    exit_code,
    other_launcher,
    refusal,
    repair_recording,
    start_fields,
    stop_fields,
    summary_line,
)
from .supervisor import Supervisor, popen_child
from .wire_versions import RobotSideVersions

__all__ = ["Launcher", "default_out", "free_port", "start_run"]

TEARDOWN_S = (3.0, 2.0)  # grace after SIGINT, then after SIGTERM, before SIGKILL


@dataclass
class Child:
    role: str
    argv: list[str]
    log_path: Path
    proc: subprocess.Popen | None = None
    tail: deque = field(default_factory=lambda: deque(maxlen=20))
    reader: threading.Thread | None = None
    log_mode: str = "w"  # "a" once restarted: the log goes on
    support: bool = False  # not a team process (the fake robots): no token, runs until torn down

    @property
    def name(self) -> str:
        return role_file(self.role)

    @property
    def roles(self) -> list[str]:
        """The liveliness roles this child declares (several for a process hosting agents)."""
        return [] if self.support else hosted_roles(self.role)

    @property
    def diag_names(self) -> list[str]:
        return [role_file(r) for r in self.roles]


class Launcher:
    def __init__(
        self,
        scenario: Scenario,
        out: Path,
        clock: str,
        namespace: str | None = None,
        echo: bool = True,
        extra_args: dict[str, list[str]] | None = None,
        bridged: tuple[int, ...] = (),
        listen_port: int | None = None,
        lockstep_timeout_s: float | None = None,
        recording: RecordingOptions | None = None,
        restart: str | None = None,
        agents_per_process: int | None = None,
        topology: str | None = None,
        secure: bool = False,
        tls_dir: Path | None = None,
        bridge_cmd: str | None = None,
        fake_robots: bool = False,
        pace_check: bool = True,
    ):
        """``extra_args``: more command-line arguments per role (``agent/3``) or kind (``agent``);
        ``lockstep_timeout_s`` (None: the processes' default) and ``recording`` (None: the default,
        a file) become every child's, respectively the monitor's, arguments. ``agents_per_process``
        (None: chosen from the team's size, see grouping.py) and ``topology`` ("mesh": peers that all
        listen; "router": the launcher's session is a router and the children its clients; None:
        chosen from the number of processes). ``pace_check=False`` skips the pre-flight refusal of a
        wall-clock run this machine cannot pace (``formation bench scale`` measures such runs)."""
        self.scenario = scenario
        self.out = Path(out)
        self.clock = clock
        self.pace_check = pace_check
        self.namespace = namespace or f"run-{uuid.uuid4().hex[:8]}"
        self.echo = echo
        self.extra_args = extra_args or {}
        self.lockstep_timeout_s = lockstep_timeout_s
        self.recording = recording if recording is not None else RecordingOptions()
        self.restart = check_restart(restart, clock)  # supervisor policy (None: a crash ends the run)
        if scenario.process_faults and clock != "wall":
            raise BadInput(
                f"{scenario.source}: process_faults need --clock wall (in lockstep a frozen or restarted "
                "process cannot keep up with a clock the plant owns)"
            )
        self.children: list[Child] = []
        # Robots whose plant is not emulated here: a bridge (or any process) declares the role
        # plant/<ids> itself; the emulator handles the rest.
        self.bridged = tuple(bridged)
        for r in self.bridged:
            if r not in scenario.robot_ids:
                raise BadInput(f"--bridge {r}: not a robot of {scenario.source} (robots: {scenario.robot_ids})")
        if self.bridged and clock != "wall":
            raise BadInput("--bridge needs --clock wall: in lockstep the one plant owns the clock")
        # --bridge-cmd ros2: the launcher spawns the bridge (formation bridge ros2) and, with
        # --fake-robots, ROS-free fake TurtleBot3s for it on their own loopback port
        self.bridge_cmd, self.fake_robots = check_bridge_cmd(bridge_cmd, fake_robots, self.bridged, scenario)
        self.ros_port = free_port() if fake_robots else None
        self.port = listen_port or free_port()
        self.groups = agent_groups([f.id for f in scenario.followers], agents_per_process)
        n_processes = len(self.groups) + 3
        self.topology = topology or ("router" if n_processes > 12 else "mesh")
        if self.topology not in ("mesh", "router"):
            raise BadInput(f"topology {self.topology!r}: expected mesh or router")
        # --secure / --tls-dir: mutual TLS and the access policy on every session
        self.secure = SecureRun.for_launcher(self, tls_dir) if secure or tls_dir is not None else None
        self.failure: str | None = None
        self.monitor_failure: str | None = None
        self.diverged: dict[str, Any] | None = None  # robot, t_s, what, message of a divergence
        self.refused: str | None = None  # another launcher holds the namespace
        self.supervisor: Supervisor | None = None  # process faults and restarts (wall clock, after start)
        self.versions: RobotSideVersions | None = None  # warns when a robot side sends wire version 1
        self.external_diag: ExternalDiag | None = None  # hand-started bridges' diagnostics, over Zenoh
        self._port_given = listen_port is not None
        self.recording_note: str | None = None  # a recording the launcher had to repair
        self.interrupted = False
        self._print_lock = threading.Lock()

    # ------------------------------------------------------------ children
    def _argv(self, role: str) -> list[str]:
        """The child's command line (argv.py)."""
        return child_argv(self, role)

    def roles(self) -> list[str]:
        """Roles spawned here (the external bridge role is in :meth:`external_roles`)."""
        emulated = [r for r in self.scenario.robot_ids if r not in self.bridged]
        if not self.bridged:
            plants = ["plant"]
        else:
            plants = ["plant/" + "-".join(str(r) for r in emulated)] if emulated else []
        spawned_bridge = self.bridge_roles() if self.bridge_cmd else []
        return [*plants, *spawned_bridge, "leader", *[group_role(g) for g in self.groups], "monitor"]

    def bridge_roles(self) -> list[str]:
        return ["plant/" + "-".join(str(r) for r in self.bridged)] if self.bridged else []

    def external_roles(self) -> list[str]:
        return [] if self.bridge_cmd else self.bridge_roles()

    def _spawn(self, child: Child) -> None:
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        child.log_path.parent.mkdir(parents=True, exist_ok=True)
        # Each child gets its own process group, so a Ctrl-C in the terminal reaches the launcher only
        # and the launcher decides the order of shutdown.
        child.proc = popen_child(child.argv, env)
        child.reader = threading.Thread(target=self._pump, args=(child,), daemon=True)
        child.reader.start()

    def respawn(self, child: Child) -> None:
        """Start ``child`` again (its argv already says how it joins); its log goes on."""
        if child.reader is not None:
            child.reader.join(timeout=1.0)
        child.log_mode = "a"
        self._spawn(child)

    def _pump(self, child: Child) -> None:
        proc = child.proc
        with open(child.log_path, child.log_mode, encoding="utf-8") as log:
            for raw in proc.stdout:
                line = raw.decode("utf-8", "replace").rstrip("\n")
                log.write(line + "\n")
                log.flush()
                child.tail.append(line)
                if self.echo:
                    with self._print_lock:
                        print(f"[{child.name}] {line}", flush=True)

    def say(self, text: str) -> None:
        with self._print_lock:
            print(f"[run] {text}", flush=True)

    # ------------------------------------------------------------ phases
    def _wait_ready(self, bus: Bus) -> None:
        want = {r for c in self.children for r in c.roles} | set(self.external_roles())
        if self.external_roles():
            where = f"tcp/{LOOPBACK}:{self.port}"
            self.say(f"waiting for {', '.join(self.external_roles())} (started elsewhere) on {where}")
            self.say(forgotten_bridge_hint(self))

        watch = RoleWatch(bus)

        def abort() -> bool:
            self._check_children(before_start=True)
            if "launcher" in watch.alive:  # ours is declared only after this wait: this one is another's
                self.refused = refusal(self.namespace)
            return bool(self.failure or self.interrupted or self.refused)

        missing = watch.wait(want, READY_TIMEOUT_S, abort)
        if missing and self.failure is None and not self.interrupted:
            self.failure = f"not ready after {READY_TIMEOUT_S:g} s: {', '.join(sorted(missing))}"
            if set(missing) & set(self.external_roles()):
                self.failure += " (no bridge declared it: start one, or give --bridge-cmd ros2)"

    def _check_children(self, before_start: bool = False) -> bool:
        """True when every child has exited; sets ``failure`` on the first abnormal exit."""
        done = True
        for c in self.children:
            rc = c.proc.poll()
            if rc is None and c.support:  # the fake robots run until the teardown
                continue
            if rc is None or (self.supervisor is not None and self.supervisor.waiting(c)):
                done = False
            elif rc != 0 and self.supervisor is not None and self.supervisor.handles(c, rc):
                done = done and c.proc.poll() is not None  # restarted: running again
            elif rc == Diverged.exit_code and self.diverged is None and self.failure is None:
                c.reader.join(timeout=1.0)
                self.diverged = divergence_of(self, c)
                self.failure = divergence_text(c, self.diverged)
            elif rc != 0 and c.role == "monitor" and not before_start:
                # The monitor commands nothing: the robots carry on without it. The run still ends
                # as failed (its recording and metrics are incomplete); metrics come from the plant.
                if self.monitor_failure is None:
                    c.reader.join(timeout=1.0)
                    self.monitor_failure = f"monitor exited with code {rc} during the run"
                    self.say(f"{self.monitor_failure}; the team carries on without it")
            elif rc != 0 and self.failure is None:
                c.reader.join(timeout=1.0)
                tail = "\n".join(f"    {line}" for line in list(c.tail)[-10:])
                when = "before the start" if before_start else "during the run"
                self.failure = f"{c.name} exited with code {rc} {when}; its last lines:\n{tail}"
        return done

    def _teardown(self) -> None:
        for sig, grace in ((signal.SIGINT, TEARDOWN_S[0]), (signal.SIGTERM, TEARDOWN_S[1]), (signal.SIGKILL, 2.0)):
            alive = [c for c in self.children if c.proc is not None and c.proc.poll() is None]
            if not alive:
                break
            for c in alive:
                try:
                    c.proc.send_signal(sig)
                except ProcessLookupError:
                    pass
            deadline = time.monotonic() + grace
            while time.monotonic() < deadline and any(c.proc.poll() is None for c in alive):
                time.sleep(0.05)
            if sig != signal.SIGINT:
                self.say(f"sent {sig.name} to {', '.join(c.name for c in alive)}")
        for c in self.children:
            if c.reader is not None:
                c.reader.join(timeout=2.0)

    def _on_sigint(self, signum: int, _frame: Any) -> None:
        self.interrupted = True

    # ------------------------------------------------------------ the run
    def run(self) -> int:
        if self.pace_check:  # refuse what cannot be paced (processes as grouped)
            check_pacing(self.scenario, self.clock, len(self.roles()), self.say)
        check_out_dir(self.out)
        if self._port_given:
            check_port_free(self.port)
        (self.out / "scenario.toml").write_text(self.scenario.to_toml())
        self.children = [Child(r, self._argv(r), self.out / "logs" / f"{role_file(r)}.log") for r in self.roles()]
        if self.fake_robots:  # first: the bridge finds them up when it connects
            self.children.insert(0, Child(FAKE_ROBOTS_ROLE, self._argv(FAKE_ROBOTS_ROLE),
                                          self.out / "logs" / "ros2-fake-robot.log", support=True))  # fmt: skip
        old = {s: signal.signal(s, self._on_sigint) for s in (signal.SIGINT, signal.SIGTERM)}
        t_start = time.time()
        try:
            secure = self.secure
            config = secure.launcher_config(self.port) if secure else launcher_config(self.topology, self.port)
            with Bus("launcher", self.namespace, config) as bus:
                try:
                    self._run(bus)
                finally:
                    self._teardown()  # while the session is open: the stop message must get out
                    if self.external_diag is not None and self.external_diag.latest:
                        self.external_diag.wait_final()  # a hand-started bridge's last figures
        finally:
            for s, h in old.items():
                signal.signal(s, h)
        wall = time.time() - t_start
        # every child has ended: a spool a killed process left behind (OUT/.spool/<role>-<pid>/) goes too
        shutil.rmtree(self.out / ".spool", ignore_errors=True)
        if self.refused:
            raise BadInput(self.refused)
        if self.failure is None and not self.interrupted:
            self.failure = ended_early(self)  # a stop (forged or not) or a lost launcher is no "ok"
            if self.failure:
                self.say(f"FAILED: {self.failure}")
        self.recording_note = repair_recording(self)
        if self.recording_note:
            self.say(f"recording.rrd {self.recording_note}")
        metrics = self.merge_results(wall)
        if metrics is not None:
            self.say(summary_line(metrics, self.out))
            if (metrics.get("hardware") or {}).get("limits_declared"):
                from formation.hardware_report import verdict

                self.say(verdict(metrics["hardware"]))
        if exit_code(self) is not None:
            return exit_code(self)
        if self.failure or self.monitor_failure:
            return RunFailed.exit_code
        if self.interrupted:
            return EXIT_INTERRUPTED
        return EXIT_OK

    def _run(self, bus: Bus) -> None:
        """Spawn, wait for every token, start, watch; a failure or Ctrl-C sends ``stop``."""
        send_start = bus.publisher(bus.keys.start, realtime=False)
        send_stop = bus.publisher(bus.keys.stop, realtime=False)
        if other_launcher(bus):
            self.refused = refusal(self.namespace)
            return
        for c in self.children:
            self._spawn(c)
        self.say(
            f"namespace {self.namespace}, {len(self.children)} processes ({self.topology}), clock {self.clock}, "
            f"{self.scenario.duration_s:g} s of {self.scenario.name} with {self.scenario.controller}"
        )
        self.say(self.secure.banner if self.secure else BANNER_PLAIN)
        watch_events(bus, self.say, self.echo)  # safe stops and resumes on the console as they happen
        self.versions = RobotSideVersions(self.scenario.robot_ids, self.say).watch(bus)
        if self.external_roles():
            self.external_diag = ExternalDiag(bus, self.external_roles())
        self._wait_ready(bus)
        if self.refused:
            return
        if self.failure is None and not self.interrupted:
            # declared before start (start lists it): every process stops when it vanishes
            bus.declare_alive()
            t0 = time.time() + (START_DELAY_S if self.clock == "wall" else 0.0)
            roles = [r for c in self.children for r in c.roles] + self.external_roles()
            send_start("start", start_fields(t0, self.clock, roles, self.scenario))
            self.say("started")
            if self.clock == "wall":
                self.supervisor = Supervisor(self, t0, bus.publisher(bus.keys.diag("launcher"), realtime=False))
            self._watch(t0)
        if self.interrupted:
            self.say("interrupted: stopping every process")
            send_stop("stop", stop_fields("interrupted"))
        elif self.failure:
            self.say(f"FAILED: {self.failure}")
            send_stop("stop", stop_fields(self.failure))
        else:
            send_stop("stop", stop_fields("end"))

    def _watch(self, t0: float) -> None:
        s = self.scenario
        wall_limit = t0 + s.duration_s + 30.0 if self.clock == "wall" else None
        while True:
            if self.supervisor is not None:
                self.supervisor.poll()
            if self.versions is not None:
                self.versions.poll()  # undeclared once every robot was seen
            if self._check_children():
                return
            if self.failure:
                # let the plant's command watchdog act (and be recorded) before stopping the rest
                time.sleep(s.plant.command_timeout_ms / 1000.0 + 0.3)
                return
            if self.interrupted:
                return
            if wall_limit is not None and time.time() > wall_limit:
                self.failure = "the run did not finish 30 s after its duration"
                return
            time.sleep(0.05)

    def merge_results(self, wall_s: float) -> dict[str, Any] | None:
        """metrics.json = the monitor's metrics + real-time and network figures from every process."""
        return merge_results(self, wall_s)


def default_out(scenario: Scenario) -> Path:
    law = scenario.controller.replace(":", "-").replace("/", "-")  # a module:Class law names a path too
    return Path("runs") / f"{time.strftime('%Y%m%d-%H%M%S')}-{scenario.name}-{law}"
