"""Bridged robots in ``formation run``: the bridge the launcher spawns (``--bridge IDS --bridge-cmd ros2``)
and the ROS-free fake TurtleBot3s it can start for it (``--fake-robots``), to rehearse on one machine.

The bridge is a team process like the others (role ``plant/<ids>``, the launcher's Zenoh options,
``--parent-pipe``); the fake robots are not: they declare no team token and run until the teardown,
on their own loopback port, which the bridge's ROS side connects to.
"""

from __future__ import annotations

import sys
from typing import TYPE_CHECKING

from formation.errors import BadInput
from formation.net.ports import LOOPBACK

if TYPE_CHECKING:
    from formation.scenario import Scenario

    from .launcher import Launcher

FAKE_ROBOTS_ROLE = "ros2-fake-robot"
BRIDGE_CMDS = ("ros2",)


def check_bridge_cmd(
    cmd: str | None, fake_robots: bool, bridged: tuple[int, ...], scenario: Scenario | None = None
) -> tuple[str | None, bool]:
    """``(bridge command, fake robots)`` once checked; a BadInput naming the option otherwise. With the
    ``scenario``: a ROS 2 bridge's robots must be velocity-commanded (a base takes ``cmd_vel``, the
    bridge refuses torques), or the run is refused before anything starts."""
    if cmd is None:
        if fake_robots:
            raise BadInput("--fake-robots needs --bridge-cmd ros2 (the fake robots speak ROS 2 to the bridge)")
        return None, False
    if cmd not in BRIDGE_CMDS:
        raise BadInput(f"--bridge-cmd {cmd!r}: expected one of {', '.join(BRIDGE_CMDS)}")
    if not bridged:
        raise BadInput(f"--bridge-cmd {cmd}: give the robots it drives with --bridge IDS, e.g. --bridge 3,4")
    torque = [r for r in bridged if scenario is not None and scenario.command(r) != "velocity"]
    if torque:
        which = f"robot {torque[0]} is" if len(torque) == 1 else f"robots {', '.join(map(str, torque))} are"
        raise BadInput(
            f"--bridge-cmd {cmd}: {which} torque-commanded in {scenario.source}, and a ROS 2 base takes velocities "
            '(cmd_vel): set [agent] command = "velocity" (or command = "velocity" in the robot\'s own table)'
        )
    return cmd, fake_robots


def bridge_argv(launcher: Launcher, ids: str) -> list[str]:
    """What ``formation bridge ros2`` takes beyond the common process options."""
    argv = ["--robots", ids.replace("-", ",")]
    if launcher.ros_port is not None:
        argv += ["--ros-connect", f"tcp/{LOOPBACK}:{launcher.ros_port}"]
    return argv


def fake_robots_argv(launcher: Launcher) -> list[str]:
    """``formation ros2-fake-robot`` for the bridged robots, listening where the bridge connects."""
    (launcher.out / "diag").mkdir(parents=True, exist_ok=True)  # its --diag file goes there
    return [
        sys.executable,
        "-m",
        "formation.tools.cli.main",
        "ros2-fake-robot",
        "--robots",
        ",".join(str(r) for r in launcher.bridged),
        "--listen",
        f"tcp/{LOOPBACK}:{launcher.ros_port}",
        "--diag",
        str(launcher.out / "diag" / f"{FAKE_ROBOTS_ROLE}.json"),
        "--tag",
        launcher.namespace,  # the run's processes are found by their namespace
        *launcher.extra_args.get(FAKE_ROBOTS_ROLE, []),
    ]


def forgotten_bridge_hint(launcher: Launcher) -> str:
    """What to start for the bridged robots the launcher waits for (one line)."""
    ids = ",".join(str(r) for r in launcher.bridged)
    return (
        f"start the bridge, e.g.: formation bridge ros2 --robots {ids} --scenario {launcher.out / 'scenario.toml'} "
        f"--namespace {launcher.namespace} --connect tcp/{LOOPBACK}:{launcher.port} (or let the run start it: "
        "--bridge-cmd ros2)"
    )
