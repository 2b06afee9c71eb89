"""Every child's command line in ``formation run``: the role's command, the run's common options
(scenario file, namespace, clock, Zenoh or ``--secure`` configuration, ``--out``, ``--parent-pipe``)
and what the role adds (its robots, the plant's ground truth, the monitor's recording), then the
caller's ``extra_args`` for the role and for its kind.
"""

from __future__ import annotations

import sys
from typing import TYPE_CHECKING

from .bridged import FAKE_ROBOTS_ROLE, bridge_argv, fake_robots_argv
from .grouping import zenoh_child_config

if TYPE_CHECKING:
    from .launcher import Launcher


def child_argv(launcher: Launcher, role: str) -> list[str]:
    """``python -m formation.tools.cli.main ...`` for ``role`` (``plant``, ``plant/<ids>``, ``leader``,
    ``agent/<id>``, ``agents/<ids>``, ``monitor``, or the fake robots' role)."""
    if role == FAKE_ROBOTS_ROLE:
        return fake_robots_argv(launcher)
    sub, *rest = role.split("/")
    argv = [
        sys.executable,
        "-m",
        "formation.tools.cli.main",
        sub,
        "--scenario",
        str(launcher.out / "scenario.toml"),
        "--namespace",
        launcher.namespace,
        "--clock",
        launcher.clock,
        *(
            launcher.secure.child_args(launcher.port, role)
            if launcher.secure
            else zenoh_child_config(launcher.topology, launcher.out, launcher.port)
        ),
        "--out",
        str(launcher.out),
        "--parent-pipe",  # a launcher that dies closes the pipe: its children stop
    ]
    if sub == "agent":
        argv += ["--robot", rest[0]]
    if sub == "agents":  # several agents in one process
        argv[3] = "agent"
        argv += ["--robots", rest[0].replace("-", ",")]
    if sub == "plant" and launcher.bridge_cmd and role in launcher.bridge_roles():
        argv[3:4] = ["bridge", launcher.bridge_cmd]
        argv += bridge_argv(launcher, rest[0])
    elif sub == "plant":
        argv += ["--ground-truth", str(launcher.out / "ground_truth.npz")]
        if rest:
            argv += ["--robots", rest[0].replace("-", ",")]
    if sub == "monitor":
        argv += launcher.recording.argv()
    if launcher.lockstep_timeout_s is not None:
        argv += ["--lockstep-timeout", repr(float(launcher.lockstep_timeout_s))]
    kind = "agent" if sub == "agents" else sub
    return argv + launcher.extra_args.get(role, []) + launcher.extra_args.get(kind, [])
