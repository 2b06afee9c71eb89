"""How the launcher lays a team out: agents per process, and the Zenoh topology between processes.

On a small machine the cost of a team is per process (a Python interpreter, a Zenoh session and
their wake-ups) and, in a full mesh of peers, per link (n (n - 1) / 2 of them). So:

- agents per process: one per follower while the team fits in ``MAX_PROCESSES`` processes (the
  paper's team: plant, leader, 5 agents, monitor = 8); beyond, the followers are split into as few
  hosting processes as keep the total at ``MAX_PROCESSES`` (see formation/net/agent_host.py).
- topology: a mesh of peers (every child listens, gossip builds direct links: one hop) up to
  ``MESH_MAX_PROCESSES``; beyond, the launcher's session is a Zenoh router and every child its
  client (no child listens: n links, two hops).
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from pathlib import Path

import zenoh

from formation.errors import BadInput
from formation.net.bus import make_config
from formation.net.ports import LOOPBACK

MAX_PROCESSES = 8  # automatic grouping keeps a team at this many processes (2 cores: see benchmarks.md)
MESH_MAX_PROCESSES = 12  # more processes than this: router and clients instead of a mesh
OTHER_PROCESSES = 3  # plant, leader, monitor


def agent_groups(followers: Sequence[int], per_process: int | None) -> list[tuple[int, ...]]:
    """The followers split into consecutive groups, one per agent process."""
    ids = list(followers)
    if per_process is None:
        slots = MAX_PROCESSES - OTHER_PROCESSES
        per_process = 1 if len(ids) <= slots else math.ceil(len(ids) / slots)
    if per_process < 1:
        raise BadInput(f"--agents-per-process {per_process}: must be at least 1")
    return [tuple(ids[k : k + per_process]) for k in range(0, len(ids), per_process)]


def group_role(group: tuple[int, ...]) -> str:
    """``agent/<id>`` for one agent, ``agents/<ids joined by ->`` for a hosting process."""
    return f"agent/{group[0]}" if len(group) == 1 else "agents/" + "-".join(map(str, group))


def hosted_roles(role: str) -> list[str]:
    """The liveliness roles of a child: ``agents/1-2`` declares agent/1 and agent/2; others their own."""
    kind, _, rest = role.partition("/")
    if kind == "agents":
        return [f"agent/{r}" for r in rest.split("-")]
    return [role]


def launcher_config(topology: str, port: int) -> zenoh.Config:
    """The launcher's session: a listening peer (mesh) or a router (router), on 127.0.0.1:port."""
    endpoint = f"tcp/{LOOPBACK}:{port}"
    if topology == "router":
        from formation.net.router import router_config

        return router_config([endpoint])
    return make_config([endpoint], [])


def zenoh_child_config(topology: str, out: Path, port: int) -> list[str]:
    """A child's Zenoh arguments: ``--connect`` to the launcher (mesh), or a client configuration file
    connecting to the launcher's router (router; written into OUT/zenoh-client.json5)."""
    endpoint = f"tcp/{LOOPBACK}:{port}"
    if topology != "router":
        return ["--connect", endpoint]
    path = Path(out) / "zenoh-client.json5"
    path.parent.mkdir(parents=True, exist_ok=True)
    config = {"mode": "client", "connect": {"endpoints": [endpoint]}, "scouting": {"multicast": {"enabled": False}}}
    path.write_text(json.dumps(config, indent=2) + "\n")
    return ["--zenoh-config", str(path)]
