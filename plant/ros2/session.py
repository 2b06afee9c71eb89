"""Opening the Zenoh session of a ROS 2 side process (fake robot or bridge).

By default a peer that listens on ``tcp/127.0.0.1:0`` with multicast scouting off, so nothing leaves
the machine; ``connect`` adds endpoints, e.g. ``tcp/127.0.0.1:7447`` for the ``rmw_zenohd`` router
that a ROS 2 system using rmw_zenoh runs (its sessions are peers connecting to that router, with
gossip scouting on, which is Zenoh's default). ``config_file`` replaces all of this with a user's
JSON5 configuration.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path

import zenoh

from formation.errors import RunFailed


class SessionError(RunFailed, RuntimeError):
    """The Zenoh session could not be configured or opened (bad endpoint, unreadable file, ...): exit 1."""


def session_config(
    connect: Sequence[str] = (), listen: Sequence[str] | None = None, config_file: Path | None = None
) -> zenoh.Config:
    if config_file is not None:
        try:
            return zenoh.Config.from_file(str(config_file))
        except Exception as exc:  # zenoh raises its own error type for unreadable or invalid files
            raise SessionError(f"--zenoh-config {config_file}: {exc}") from None
    conf = zenoh.Config()
    try:
        conf.insert_json5("mode", '"peer"')
        conf.insert_json5("listen/endpoints", json.dumps(list(listen) if listen is not None else ["tcp/127.0.0.1:0"]))
        conf.insert_json5("connect/endpoints", json.dumps(list(connect)))
        conf.insert_json5("scouting/multicast/enabled", "false")
    except Exception as exc:
        raise SessionError(f"Zenoh endpoints {list(connect) + list(listen or [])}: {exc}") from None
    return conf


def open_session(
    connect: Sequence[str] = (), listen: Sequence[str] | None = None, config_file: Path | None = None
) -> zenoh.Session:
    """Open the session; the caller closes it (``with`` block or ``finally``: see ZENOH pitfalls)."""
    zenoh.init_log_from_env_or("error")
    conf = session_config(connect, listen, config_file)
    try:
        return zenoh.open(conf)
    except Exception as exc:
        where = ", ".join(list(connect) + list(listen or [])) or "default endpoints"
        raise SessionError(f"cannot open a Zenoh session ({where}): {exc}") from None
