"""The team's sections of a scenario file: ``[leader]`` and ``[[followers]]``.

Each robot's table gives its id, initial pose (x_m, y_m, theta_rad of the head point; at rest),
optional overrides of the shared ``[robot]`` parameters and an optional ``command`` mode; a
follower adds its formation offset ``offset_m`` and the robots it ``hears`` from. Parsing checks
what involves the whole team: unique ids, distinct start positions, known senders, no self-loops
and a graph in which every follower is reached from the leader. Errors are
:class:`~formation.config.ScenarioError`\\ s naming the file, the table, the key and the value.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

from .config import as_table, check_keys, coerce, fail, from_table, require, required
from .graph import Graph
from .reference import SinusoidReference, TrackingGains
from .robot import RobotParams

# what an agent sends its robot: wheel torques, or body velocity set-points for the robot's own speed loop
COMMAND_MODES = ("torque", "velocity")
PARAM_KEYS = tuple(f.name for f in dataclasses.fields(RobotParams))  # what a robot's table may override


@dataclass(frozen=True)
class LeaderSpec:
    id: int
    initial_pose: tuple[float, float, float]  # x_m, y_m, theta_rad of the head point; at rest
    params: RobotParams
    reference: SinusoidReference
    tracking: TrackingGains
    command: str | None = None  # "torque" | "velocity"; None: [agent] command


@dataclass(frozen=True)
class FollowerSpec:
    id: int
    initial_pose: tuple[float, float, float]  # x_m, y_m, theta_rad of the head point; at rest
    offset_m: tuple[float, float]  # f_i: desired head position relative to the leader's
    hears: tuple[int, ...]  # robots whose shared state this follower receives (the leader's id too)
    params: RobotParams
    command: str | None = None  # "torque" | "velocity"; None: [agent] command


def check_command(value: Any, where: str) -> None:
    """``value`` is one of :data:`COMMAND_MODES` (else a ScenarioError on ``where``'s ``command``)."""
    known = ", ".join(COMMAND_MODES)
    require(value in COMMAND_MODES, where, "command", value, f"unknown command mode (known: {known})")


def _robot_params(table: dict, defaults: RobotParams, where: str) -> RobotParams:
    overrides = {k: table[k] for k in PARAM_KEYS if k in table}
    return from_table(RobotParams, {**as_table(defaults), **overrides}, where)


def _robot_command(table: dict, where: str) -> str | None:
    if "command" not in table:
        return None
    value = coerce(str, table["command"], where, "command")
    check_command(value, where)
    return value


def _pose(value: Any, where: str, key: str) -> tuple[float, float, float]:
    pose = coerce(tuple[float, float, float], value, where, key)
    for v in pose:
        require(math.isfinite(v), where, key, value, "must be finite")
    return pose


def parse_leader(data: dict, source: str, robot: RobotParams) -> LeaderSpec:
    """The ``[leader]`` table of the document ``data``; ``robot`` holds the shared parameters."""
    where = f"{source}: leader"
    lt = check_keys(
        required(data, "leader", source),
        ("id", "initial_pose", "reference", "tracking", "command", *PARAM_KEYS),
        where,
    )
    return LeaderSpec(
        id=coerce(int, required(lt, "id", where), where, "id"),
        initial_pose=_pose(required(lt, "initial_pose", where), where, "initial_pose"),
        params=_robot_params(lt, robot, where),
        reference=from_table(SinusoidReference, lt.get("reference", {}), f"{where}.reference"),
        tracking=from_table(TrackingGains, lt.get("tracking", {}), f"{where}.tracking"),
        command=_robot_command(lt, where),
    )


def parse_followers(data: dict, source: str, robot: RobotParams, leader: LeaderSpec) -> tuple[FollowerSpec, ...]:
    """The ``[[followers]]`` tables of ``data``, checked against each other, the leader and the graph."""
    ftables = required(data, "followers", source)
    if not isinstance(ftables, list) or not ftables:
        fail(source, "followers", ftables, "expected at least one [[followers]] table")
    followers = []
    seen = {leader.id: "leader"}
    for k, ft in enumerate(ftables):
        where = f"{source}: followers[{k}]"
        check_keys(ft, ("id", "initial_pose", "offset_m", "hears", "command", *PARAM_KEYS), where)
        fid = coerce(int, required(ft, "id", where), where, "id")
        if fid in seen:
            fail(where, "id", fid, f"duplicate robot id (already used by the {seen[fid]})")
        seen[fid] = f"follower in followers[{k}]"
        offset = coerce(tuple[float, float], required(ft, "offset_m", where), where, "offset_m")
        require(all(math.isfinite(v) for v in offset), where, "offset_m", list(offset), "must be finite")
        hears = coerce(tuple[int, ...], required(ft, "hears", where), where, "hears")
        require(len(hears) > 0, where, "hears", list(hears), "a follower must hear from at least one robot")
        require(len(set(hears)) == len(hears), where, "hears", list(hears), "lists a robot twice")
        followers.append(
            FollowerSpec(
                fid,
                _pose(required(ft, "initial_pose", where), where, "initial_pose"),
                offset,
                hears,
                _robot_params(ft, robot, where),
                _robot_command(ft, where),
            )
        )
    poses: dict[tuple[float, float], str] = {tuple(leader.initial_pose[:2]): "the leader"}
    for k, f in enumerate(followers):
        other = poses.setdefault(tuple(f.initial_pose[:2]), f"followers[{k}]")
        if other != f"followers[{k}]":
            fail(
                f"{source}: followers[{k}]",
                "initial_pose",
                list(f.initial_pose),
                f"robot {f.id} starts at the same position as {other}",
            )
    # unknown senders and self-loops are named here; reachability too
    for k, f in enumerate(followers):
        for j in f.hears:
            if j not in seen:
                fail(f"{source}: followers[{k}]", "hears", list(f.hears), f"robot {j} is not in the scenario")
            if j == f.id:
                fail(f"{source}: followers[{k}]", "hears", list(f.hears), f"robot {j} cannot hear from itself")
    Graph.from_edges(
        [f.id for f in followers],
        leader.id,
        [(j, f.id) for f in followers for j in f.hears],
        where=f"{source}: followers",
    )
    return tuple(followers)
