"""Typed, frozen options of every process and command, built by the CLI (``formation.tools.cli``)
from its command line, or by hand (``formation.api``, tests). No command-line parsing happens here:
these classes are what travels into the processes and loops.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

from .errors import BadInput

if TYPE_CHECKING:  # zenoh is imported by the networked processes only
    import zenoh

    from .scenario import Scenario

LOCKSTEP_TIMEOUT_S = 20.0  # a lockstep wait longer than this is a failure, named loudly
CLOCKS = ("wall", "lockstep")


@dataclass(frozen=True)
class ScenarioChoice:
    """A scenario (built-in name or TOML file) with the command line's overrides (None: the file's)."""

    source: str | Path = "paper-100hz"
    controller: str | None = None
    duration_s: float | None = None
    seed: int | None = None
    latency_ms: float | None = None
    jitter_ms: float | None = None
    loss: float | None = None

    def load(self) -> Scenario:
        """Read and validate it (raises ScenarioError naming the file, key and value)."""
        from . import scenario as scenario_mod

        return scenario_mod.load(self.source).with_overrides(
            controller=self.controller,
            duration_s=self.duration_s,
            seed=self.seed,
            latency_ms=self.latency_ms,
            jitter_ms=self.jitter_ms,
            loss=self.loss,
        )


@dataclass(frozen=True)
class ZenohOptions:
    """How a process reaches the others: endpoints to listen on / connect to, or a JSON5 file."""

    listen: tuple[str, ...] = ()
    connect: tuple[str, ...] = ()
    config_file: Path | None = None
    tls_dir: Path | None = None  # mutual TLS + the run's access policy, certificates from this directory

    def __post_init__(self) -> None:
        if self.tls_dir is not None and self.config_file is not None:
            raise BadInput("give --tls-dir or --zenoh-config, not both")

    def config(
        self, role: str | None = None, namespace: str | None = None, scenario: Scenario | None = None
    ) -> zenoh.Config:
        """The session's ``zenoh.Config``; with ``tls_dir``, the secure one of ``role`` in a run of
        ``scenario`` in ``namespace`` (:func:`formation.net.secure.session_config`)."""
        if self.tls_dir is not None:
            from .net.secure import session_config

            if role is None or namespace is None or scenario is None:
                raise BadInput("--tls-dir needs the role, namespace and scenario of the process")
            return session_config(role, namespace, scenario, self.tls_dir, self.listen, self.connect)
        from .net.bus import make_config

        return make_config(self.listen, self.connect, self.config_file)


def check_clock(clock: str) -> str:
    if clock not in CLOCKS:
        raise BadInput(f"clock {clock!r}: expected one of {', '.join(CLOCKS)}")
    return clock


@dataclass(frozen=True)
class ProcessOptions:
    """What every networked process (plant, agent, leader, monitor) takes."""

    scenario: ScenarioChoice = field(default_factory=ScenarioChoice)
    namespace: str = "default"
    clock: str = "wall"
    zenoh: ZenohOptions = field(default_factory=ZenohOptions)
    out: Path | None = None  # where the process writes its files (None: nowhere)
    lockstep_timeout_s: float = LOCKSTEP_TIMEOUT_S
    parent_pipe: bool = False  # stop when standard input closes (the launcher holds the other end)
    join_t0_wall_s: float | None = None  # rejoin a run already started at this instant (epoch s): no barrier

    def __post_init__(self) -> None:
        check_clock(self.clock)
        if not self.lockstep_timeout_s > 0:
            raise BadInput(f"--lockstep-timeout {self.lockstep_timeout_s:g}: must be positive (s)")
        if self.join_t0_wall_s is not None and self.clock != "wall":
            raise BadInput("--join needs --clock wall: a lockstep run cannot be joined midway")


@dataclass(frozen=True)
class PlantOptions:
    process: ProcessOptions
    robots: tuple[int, ...] | None = None  # None: every robot of the scenario
    ground_truth: Path | None = None  # .npz of the true states at the sensor rate

    @property
    def role(self) -> str:
        # one plant emulating every robot is "plant"; one of several (--robots) is "plant/<ids>"
        return "plant" if self.robots is None else "plant/" + "-".join(str(r) for r in self.robots)


@dataclass(frozen=True)
class AgentOptions:
    """One follower's controller (``robot``), or several hosted in one process (``robots``)."""

    process: ProcessOptions
    robot: int | None = None
    robots: tuple[int, ...] = ()

    def __post_init__(self) -> None:
        if (self.robot is None) == (not self.robots):
            raise BadInput("give --robot ID or --robots IDS (one of them)")

    @property
    def hosted(self) -> tuple[int, ...]:
        """The followers whose controllers run in this process."""
        return (self.robot,) if self.robot is not None else self.robots

    @property
    def role(self) -> str:
        """``agent/<id>`` for one agent; ``agents/<ids joined by ->`` for a process hosting several
        (each hosted agent still declares and sends as ``agent/<id>``)."""
        ids = self.hosted
        return f"agent/{ids[0]}" if len(ids) == 1 else "agents/" + "-".join(str(r) for r in ids)


@dataclass(frozen=True)
class LeaderOptions:
    process: ProcessOptions
    role: str = "leader"


@dataclass(frozen=True)
class RecordingOptions:
    """Where the monitor's Rerun recording goes: a file (unless disabled) and optionally live."""

    enabled: bool = True  # False: no recording at all (--no-rerun)
    serve_port: int | None = None  # serve live: gRPC on this port, the web viewer on the next
    connect_url: str | None = None  # stream to a viewer at this URL

    def __post_init__(self) -> None:
        if self.serve_port is not None and self.connect_url is not None:
            raise BadInput("give --rerun-serve or --rerun-connect, not both")
        if self.serve_port is not None and not 0 < self.serve_port < 65535:
            raise BadInput(f"--rerun-serve {self.serve_port}: not a port number (1-65534)")

    def argv(self) -> list[str]:
        """The same options as command-line arguments (for the monitor the launcher spawns)."""
        out = [] if self.enabled else ["--no-rerun"]
        if self.serve_port is not None:
            out += ["--rerun-serve", str(self.serve_port)]
        if self.connect_url is not None:
            out += ["--rerun-connect", self.connect_url]
        return out


@dataclass(frozen=True)
class MonitorOptions:
    process: ProcessOptions
    recording: RecordingOptions = field(default_factory=RecordingOptions)
    rerun_file: Path | None = None  # default: OUT/recording.rrd when the process has an out dir
    role: str = "monitor"

    @property
    def recording_path(self) -> Path | None:
        if not self.recording.enabled:
            return None
        if self.rerun_file is not None:
            return self.rerun_file
        return Path(self.process.out) / "recording.rrd" if self.process.out is not None else None


@dataclass(frozen=True)
class RunOptions:
    """``formation run``: the launcher's options (the scenario is loaded before anything starts)."""

    scenario: ScenarioChoice = field(default_factory=ScenarioChoice)
    out: Path | None = None  # default: runs/<time>-<scenario>-<controller>/
    clock: str = "wall"
    namespace: str | None = None  # default: a fresh random one
    lockstep_timeout_s: float | None = None  # None: the processes' default
    bridge: tuple[int, ...] = ()  # robots driven by an external bridge
    port: int | None = None  # the launcher's listen port (None: a free one)
    recording: RecordingOptions = field(default_factory=RecordingOptions)
    restart: str | None = None  # supervisor policy: "agents" restarts a crashed agent (None: a crash ends the run)
    secure: bool = False  # mutual TLS + access control (certificates in OUT/tls unless tls_dir)
    tls_dir: Path | None = None  # the run's certificates, made beforehand
    bridge_cmd: str | None = None  # "ros2": the launcher spawns the bridge of the --bridge robots itself
    fake_robots: bool = False  # with bridge_cmd ros2: also ROS-free fake TurtleBot3s for it (a rehearsal)
    agents_per_process: int | None = None  # followers per agent process (None: chosen from the team's size)

    def __post_init__(self) -> None:
        check_clock(self.clock)
        if self.agents_per_process is not None and self.agents_per_process < 1:
            raise BadInput(f"--agents-per-process {self.agents_per_process}: must be at least 1")
        if self.bridge_cmd is not None and not self.bridge:
            raise BadInput(f"--bridge-cmd {self.bridge_cmd}: give the robots it drives with --bridge IDS")
        if self.fake_robots and self.bridge_cmd != "ros2":
            raise BadInput("--fake-robots needs --bridge-cmd ros2 (the fake robots speak ROS 2 to the bridge)")
        if self.lockstep_timeout_s is not None and not self.lockstep_timeout_s > 0:
            raise BadInput(f"--lockstep-timeout {self.lockstep_timeout_s:g}: must be positive (s)")
        if self.port is not None and not 0 < self.port < 65536:
            raise BadInput(f"--port {self.port}: not a port number (1-65535)")
        check_restart(self.restart, self.clock)


RESTART_POLICIES = ("agents",)


def check_restart(policy: str | None, clock: str) -> str | None:
    """A supervisor policy (``--restart``): None or one of RESTART_POLICIES, wall clock only."""
    if policy is None:
        return None
    if policy not in RESTART_POLICIES:
        raise BadInput(f"--restart {policy!r}: expected one of {', '.join(RESTART_POLICIES)}")
    if clock != "wall":
        raise BadInput("--restart needs --clock wall: a process restarted into a lockstep run cannot catch up")
    return policy


@dataclass(frozen=True)
class StartOptions:
    """``formation start``: the start barrier alone, for processes started by hand."""

    namespace: str
    roles: tuple[str, ...]
    clock: str = "wall"
    zenoh: ZenohOptions = field(default_factory=ZenohOptions)
    timeout_s: float = 60.0
    # the run's scenario: when given, start carries its duration and rates (version 2); without it, a
    # version 1 start leaves every process on its own scenario's duration
    scenario: ScenarioChoice | None = None

    def __post_init__(self) -> None:
        check_clock(self.clock)
        if not self.roles:
            raise BadInput("--roles: give at least one role, e.g. plant,leader,agent/1")
        if self.zenoh.tls_dir is not None and self.scenario is None:
            raise BadInput("--tls-dir needs --scenario: the access policy is derived from the run's scenario")

    def session_config(self) -> zenoh.Config:
        """The launcher role's session (with ``zenoh.tls_dir``: secure, the policy of ``scenario``)."""
        scenario = self.scenario.load() if self.zenoh.tls_dir is not None else None
        return self.zenoh.config("launcher", self.namespace, scenario)
