"""Bridged robots in ``formation run``: the bridge the launcher spawns (``--bridge IDS --bridge-cmd ros2``)
and the ROS-free fake TurtleBot3s it can start for it (``--fake-robots``), to rehearse on one machine.

The bridge is a team process like the others (role ``plant/<ids>``, the launcher's Zenoh options,
``--parent-pipe``); the fake robots are not: they declare no team token and run until the teardown,
on their own loopback port, which the bridge's ROS side connects to.
"""

from __future__ import annotations

import json
import os
import sys
import threading
import time
from functools import partial
from pathlib import Path
from typing import TYPE_CHECKING, Any

from formation.errors import BadInput
from formation.net.ports import LOOPBACK
from formation.net.shell import role_file

if TYPE_CHECKING:
    from formation.net.bus import Bus
    from formation.scenario import Scenario

    from .launcher import Launcher

FAKE_ROBOTS_ROLE = "ros2-fake-robot"
BRIDGE_CMDS = ("ros2",)
FINAL_DIAG_WAIT_S = 3.0  # after the teardown: how long to wait for a hand-started bridge's last diagnostics
MAX_DIAG_BYTES = 1_000_000  # a robot side's diagnostics are a few kB
GONE_GRACE_S = 0.3  # a bridge whose token is gone: its last diagnostics may still be on the way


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


def _plain_json(body: dict[str, Any]) -> bool:
    """``body`` is a JSON object of finite numbers, strings and lists, small enough for a report."""
    try:
        return len(json.dumps(body, allow_nan=False)) <= MAX_DIAG_BYTES
    except (TypeError, ValueError):
        return False


class ExternalDiag:
    """The diagnostics of robot sides the launcher did not start (``--bridge`` without ``--bridge-cmd``: a
    bridge started by hand, perhaps on another host), as they publish them on ``diag/<role>``.

    The newest body per role is kept; at the end it goes to ``OUT/diag/<role file>.json`` (unless the
    bridge wrote its own file there), so metrics.json's ``realtime`` and the hardware report's rates
    include a hand-started bridge as they include a spawned one.
    """

    def __init__(self, bus: Bus, roles: list[str]):
        self.roles = set(roles)
        self.latest: dict[str, dict[str, Any]] = {}
        self._gone_at: dict[str, float] = {}
        self._cond = threading.Condition()
        self.dropped = 0  # diagnostics refused (not a JSON object of finite numbers, or too large)
        for role in roles:
            bus.subscribe(bus.keys.diag(role), "diag", partial(self._on_diag, role))
        bus.watch_alive(self._on_alive)

    def _on_diag(self, role: str, _env: Any, fields: dict[str, Any]) -> None:
        body = fields.get("body")
        if not (fields.get("role") == role and isinstance(body, dict) and _plain_json(body)):
            self.dropped += 1  # from the bus, for the report only: anything odd is counted, not written
            return
        with self._cond:
            self.latest[role] = body
            self._cond.notify_all()

    def _on_alive(self, role: str, up: bool) -> None:
        if role in self.roles:
            with self._cond:
                if up:
                    self._gone_at.pop(role, None)
                else:
                    self._gone_at[role] = time.monotonic()
                self._cond.notify_all()

    def _done(self, role: str, now: float) -> bool:
        gone = self._gone_at.get(role)
        if gone is None:
            return False  # still running: its file (same host) and its last figures are yet to come
        return bool(self.latest.get(role, {}).get("final")) or now - gone >= GONE_GRACE_S

    def wait_final(self, timeout_s: float = FINAL_DIAG_WAIT_S) -> None:
        """Block until every role has ended (its token gone) with its final diagnostics, at most ``timeout_s``."""
        deadline = time.monotonic() + timeout_s
        with self._cond:
            while not all(self._done(r, time.monotonic()) for r in self.roles) and time.monotonic() < deadline:
                self._cond.wait(0.1)

    def write(self, out: Path) -> None:
        """Each role's newest diagnostics into ``OUT/diag/<role file>.json``, unless the file is there."""
        with self._cond:
            latest = dict(self.latest)
        for role, body in latest.items():
            path = Path(out) / "diag" / f"{role_file(role)}.json"
            if path.exists():
                continue  # the bridge ran on this host with the run's --out: its own file is final
            path.parent.mkdir(parents=True, exist_ok=True)
            tmp = path.with_suffix(".json.tmp")
            tmp.write_text(json.dumps({**body, "collected_over": "zenoh"}, indent=2) + "\n")
            os.replace(tmp, path)
