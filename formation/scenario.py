"""Scenario files: one TOML file describes a run.

Layout (every key is documented in ``docs/scenario.md``; ``formation scenario show paper`` prints
a complete file)::

    name, description, duration_s, seed, controller
    [rates]          physics_hz, sensor_hz, control_hz, share_hz
    [robot]          parameters every robot shares (RobotParams)
    [leader]         id, initial_pose, optional parameter overrides; [leader.reference], [leader.tracking]
    [[followers]]    id, initial_pose, offset_m, hears, optional parameter overrides
    [gains.<law>]    gains of each formation law (defaults if absent)
    [plant]          command_timeout_ms
    [agent]          what a follower does with old or missing data (AgentSettings)
    [network]        injected faults per channel and link, scheduled outages (formation.faults)

Unknown keys, missing required keys, wrong types and impossible values are rejected with a
:class:`~formation.config.ScenarioError` naming the file, the key and the value.

The team's tables ([leader], [[followers]]: LeaderSpec, FollowerSpec) are parsed in
:mod:`formation.scenario_team`, the writing back to TOML is :mod:`formation.scenario_toml`; both are
re-exported here.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any, ClassVar

from .config import ScenarioError, check_keys, coerce, fail, from_table, require, required
from .controllers import LAWS, LawError, gains_type
from .faults import NetworkSpec, parse_network
from .graph import Graph
from .process_faults import ProcessFault, parse_process_faults
from .robot import RobotParams
from .scenario_team import COMMAND_MODES, FollowerSpec, LeaderSpec, check_command, parse_followers, parse_leader
from .scenario_toml import dump_toml

__all__ = [
    "BUILTIN",
    "COMMAND_MODES",
    "STALE_POLICIES",
    "AgentSettings",
    "FollowerSpec",
    "LeaderSpec",
    "PlantSettings",
    "Rates",
    "Scenario",
    "ScenarioError",
    "dump_toml",
    "load",
    "parse",
    "read_text",
]

BUILTIN = ("paper", "paper-100hz", "turtlebot3")
MAX_RATE_HZ = 100_000  # a sane bound on every rate (the wire's start accepts up to 1e6)


@dataclass(frozen=True)
class Rates:
    """Loop rates (Hz). Physics must be an integer multiple of every other rate."""

    physics_hz: int
    sensor_hz: int
    control_hz: int
    share_hz: int

    def check(self, where: str) -> None:
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            require(v > 0, where, f.name, v, "a rate must be a positive integer (Hz)")
            require(v <= MAX_RATE_HZ, where, f.name, v, f"above {MAX_RATE_HZ} Hz: not a rate a robot runs at")
        for key in ("sensor_hz", "control_hz", "share_hz"):
            v = getattr(self, key)
            require(
                self.physics_hz % v == 0,
                where,
                key,
                v,
                f"must divide physics_hz = {self.physics_hz} (fixed-step physics samples every rate exactly)",
            )
        require(
            self.control_hz % self.share_hz == 0,
            where,
            "share_hz",
            self.share_hz,
            f"must divide control_hz = {self.control_hz} (a share is made by a control step)",
        )

    def steps(self, hz: int) -> int:
        """Physics steps per period of ``hz``."""
        return self.physics_hz // hz


@dataclass(frozen=True)
class PlantSettings:
    """The plant's safety behaviour."""

    command_timeout_ms: float = 100.0  # the robot brakes to rest when no fresh command came for this long
    brake_decel_mps2: float = 1.0  # deceleration limit of braking (watchdog, stop, loss of the launcher)

    def check(self, where: str) -> None:
        require(self.command_timeout_ms > 0, where, "command_timeout_ms", self.command_timeout_ms, "must be > 0")
        require(self.brake_decel_mps2 > 0, where, "brake_decel_mps2", self.brake_decel_mps2, "must be > 0")


STALE_POLICIES = ("hold", "extrapolate", "absent")


@dataclass(frozen=True)
class AgentSettings:
    """How a follower treats the age of its inputs (each input's age is known from its time stamp).

    ``stale_policy`` for a neighbour's message older than ``stale_after_ms``: ``"hold"`` uses it as
    it is, ``"extrapolate"`` predicts every input (whatever its age) to now with the neighbour's shared
    velocity and acceleration (``z + a v + a^2 u / 2``), ``"absent"`` leaves that neighbour out of the
    formation error. Past
    ``max_age_ms`` an input is never used. A follower with no usable path to the leader brings its
    robot to a controlled stop (deceleration at most ``stop_decel_mps2``) and resumes when data returns.
    """

    stale_policy: str = "hold"
    stale_after_ms: float = 50.0
    max_age_ms: float = 500.0
    stop_decel_mps2: float = 1.0
    stop_gain_per_s: float = 4.0  # braking law u = -gain * v, saturated at stop_decel_mps2
    # |u| of the formation law is capped at this (m/s^2; inf: no cap): an effort budget for fair
    # comparisons between laws, and a bound on what an unstable law can ask of the robot
    max_accel_mps2: float = math.inf
    # "torque" or "velocity" (formation.velocity_command); a robot's own table may say otherwise
    command: str = "torque"

    INFINITE_OK: ClassVar[tuple[str, ...]] = ("max_accel_mps2",)

    def check(self, where: str) -> None:
        require(
            self.stale_policy in STALE_POLICIES,
            where,
            "stale_policy",
            self.stale_policy,
            f"unknown policy (known: {', '.join(STALE_POLICIES)})",
        )
        require(self.stale_after_ms > 0, where, "stale_after_ms", self.stale_after_ms, "must be > 0")
        require(
            self.max_age_ms >= self.stale_after_ms,
            where,
            "max_age_ms",
            self.max_age_ms,
            f"must be >= stale_after_ms = {self.stale_after_ms}",
        )
        require(self.stop_decel_mps2 > 0, where, "stop_decel_mps2", self.stop_decel_mps2, "must be > 0")
        require(self.stop_gain_per_s > 0, where, "stop_gain_per_s", self.stop_gain_per_s, "must be > 0")
        require(self.max_accel_mps2 > 0, where, "max_accel_mps2", self.max_accel_mps2, "must be > 0 (inf: no cap)")
        check_command(self.command, where)


@dataclass(frozen=True)
class Scenario:
    """A fully resolved, validated run description."""

    name: str
    description: str
    source: str
    duration_s: float
    seed: int
    controller: str
    rates: Rates
    robot: RobotParams
    leader: LeaderSpec
    followers: tuple[FollowerSpec, ...]
    gains: dict[str, Any]
    plant: PlantSettings = field(default_factory=PlantSettings)
    agent: AgentSettings = field(default_factory=AgentSettings)
    network: NetworkSpec = field(default_factory=NetworkSpec)
    process_faults: tuple[ProcessFault, ...] = ()

    @property
    def graph(self) -> Graph:
        return Graph(tuple(f.id for f in self.followers), self.leader.id, tuple(f.hears for f in self.followers))

    @property
    def robot_ids(self) -> tuple[int, ...]:
        return (*(f.id for f in self.followers), self.leader.id)

    def follower(self, robot: int) -> FollowerSpec:
        for f in self.followers:
            if f.id == robot:
                return f
        raise KeyError(f"robot {robot} is not a follower of scenario {self.name!r}")

    def params(self, robot: int) -> RobotParams:
        return self.leader.params if robot == self.leader.id else self.follower(robot).params

    def command(self, robot: int) -> str:
        """What robot ``robot``'s controller sends: "torque" or "velocity" (its table, else [agent])."""
        spec = self.leader if robot == self.leader.id else self.follower(robot)
        return spec.command if spec.command is not None else self.agent.command

    def initial_pose(self, robot: int) -> tuple[float, float, float]:
        return self.leader.initial_pose if robot == self.leader.id else self.follower(robot).initial_pose

    @property
    def control_ticks(self) -> int:
        """Number of control periods in the run."""
        return int(round(self.duration_s * self.rates.control_hz))

    def with_overrides(
        self,
        controller: str | None = None,
        duration_s: float | None = None,
        seed: int | None = None,
        latency_ms: float | None = None,
        jitter_ms: float | None = None,
        loss: float | None = None,
    ) -> Scenario:
        """The same scenario with command-line overrides applied (and checked).

        ``latency_ms``, ``jitter_ms`` and ``loss`` apply to every inter-robot (share) link.
        """
        changes: dict[str, Any] = {}
        if latency_ms is not None or jitter_ms is not None or loss is not None:
            for key, value in (("--latency-ms", latency_ms), ("--jitter-ms", jitter_ms)):
                require(value is None or (math.isfinite(value) and value >= 0), key, "", value, "must be >= 0")
            require(loss is None or 0.0 <= loss <= 1.0, "--loss", "", loss, "a probability must be in [0, 1]")
            changes["network"] = self.network.with_share_overrides(
                latency_ms=latency_ms, jitter_ms=jitter_ms, loss=loss
            )
        if controller is not None:
            try:
                law_gains = gains_type(controller)
            except LawError as exc:
                raise ScenarioError(f"--controller {controller!r}: {exc.reason}") from None
            changes["controller"] = controller
            if controller not in self.gains:  # a plug-in law the file gives no gains for: its defaults
                changes["gains"] = {**self.gains, controller: law_gains()}
        if duration_s is not None:
            _check_duration(duration_s, self.rates, "--duration")
            changes["duration_s"] = float(duration_s)
        if seed is not None:
            require(seed >= 0, "--seed", "", seed, "must be >= 0")
            changes["seed"] = seed
        return dataclasses.replace(self, **changes)

    def to_toml(self) -> str:
        """The resolved scenario as a complete TOML file (every key, defaults included)."""
        return dump_toml(self)


def _plugin_gain_tables(tables: Any, source: str) -> tuple[str, ...]:
    """The tables of [gains] that name a law other than a built-in, each checked to be a law."""
    if not isinstance(tables, dict):
        return ()
    for law in tables:
        if law not in LAWS:
            try:
                gains_type(law)
            except LawError as exc:
                fail(f"{source}: gains", law, tables[law], exc.reason)
    return tuple(law for law in tables if law not in LAWS)


def _check_duration(duration: float, rates: Rates, where: str) -> None:
    require(
        isinstance(duration, (int, float)) and math.isfinite(duration) and duration > 0,
        where,
        "",
        duration,
        "the duration must be a positive number of seconds",
    )
    ticks = duration * rates.control_hz
    require(
        abs(ticks - round(ticks)) < 1e-6,
        where,
        "",
        duration,
        f"must be a whole number of control periods (1/{rates.control_hz} s)",
    )


def parse(data: dict, source: str) -> Scenario:
    """Validate a parsed TOML document; ``source`` (the file name) prefixes every message."""
    top = (
        "name",
        "description",
        "duration_s",
        "seed",
        "controller",
        "rates",
        "robot",
        "leader",
        "followers",
        "gains",
        "plant",
        "agent",
        "network",
        "process_faults",
    )
    check_keys(data, top, source)
    name = coerce(str, required(data, "name", source), source, "name")
    description = coerce(str, data.get("description", ""), source, "description")
    rates = from_table(Rates, required(data, "rates", source), f"{source}: rates")
    duration = coerce(float, required(data, "duration_s", source), source, "duration_s")
    _check_duration(duration, rates, f"{source}: duration_s")
    seed = coerce(int, required(data, "seed", source), source, "seed")
    require(seed >= 0, source, "seed", seed, "must be >= 0")
    controller = coerce(str, data.get("controller", "adfoftsmc"), source, "controller")
    try:
        gains_type(controller)
    except LawError as exc:
        fail(source, "controller", controller, exc.reason)

    robot = from_table(RobotParams, required(data, "robot", source), f"{source}: robot")

    leader = parse_leader(data, source, robot)
    followers = parse_followers(data, source, robot, leader)

    gt = check_keys(data.get("gains", {}), (*LAWS, *_plugin_gain_tables(data.get("gains"), source)), f"{source}: gains")
    gain_types = {law: cls for law, (cls, _) in LAWS.items()}
    for law in (*gt, controller):  # a plug-in law: [gains."module:Class"] (or its defaults)
        gain_types.setdefault(law, gains_type(law))
    gains = {law: from_table(cls, gt.get(law, {}), f"{source}: gains.{law}") for law, cls in gain_types.items()}
    h = 1.0 / rates.control_hz
    k_s = gains["adfoftsmc"].k_s
    require(
        k_s * h < 0.5,
        f"{source}: gains.adfoftsmc",
        "k_s",
        k_s,
        f"k_s / control_hz must be < 0.5 (here {k_s * h:g}): the auto boundary layer needs k_s h < 0.5",
    )
    plant = from_table(PlantSettings, data.get("plant", {}), f"{source}: plant")
    agent = from_table(AgentSettings, data.get("agent", {}), f"{source}: agent")
    robot_ids = (*(f.id for f in followers), leader.id)
    network = parse_network(data.get("network", {}), f"{source}: network", robot_ids)
    process_faults = parse_process_faults(
        data.get("process_faults", []), f"{source}: process_faults", robot_ids, leader.id
    )
    return Scenario(
        name,
        description,
        source,
        duration,
        seed,
        controller,
        rates,
        robot,
        leader,
        followers,
        gains,
        plant,
        agent,
        network,
        process_faults,
    )


def load(name_or_path: str | Path) -> Scenario:
    """A built-in scenario by name (``paper``, ``paper-100hz``) or a TOML file by path."""
    text, source = read_text(name_or_path)
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{source}: not valid TOML: {exc}") from None
    return parse(data, source)


def read_text(name_or_path: str | Path) -> tuple[str, str]:
    """(text, source label) of a built-in scenario or a file."""
    if str(name_or_path) in BUILTIN:
        res = resources.files("formation.scenarios").joinpath(f"{name_or_path}.toml")
        return res.read_text(encoding="utf-8"), f"{name_or_path}.toml"
    path = Path(name_or_path)
    if not path.exists():
        raise ScenarioError(f"{path}: no such scenario file (built-in scenarios: {', '.join(BUILTIN)})")
    return path.read_text(encoding="utf-8"), str(path)
