"""A Zenoh router started from Python: the hub of a team spread over several hosts.

Zenoh peers do not route for each other, so on one machine every peer listens and the mesh is
direct. Across hosts (or for large teams, where a full mesh of N processes costs N^2/2 links) the
processes connect to a router instead: it forwards every publication to the sessions subscribed
to it, so the number of links grows linearly with the team. The router is Zenoh's own engine
(``mode = "router"``), not a relay written here; it only needs a session kept open.

Run it with ``formation router --listen tcp/0.0.0.0:7447`` on the host that every other host can
reach, and start the processes with ``--connect tcp/<that host>:7447`` (see docs/architecture.md,
"A team across hosts").
"""

from __future__ import annotations

import json
import logging
import signal
import threading
from collections.abc import Iterable
from pathlib import Path

import zenoh

log = logging.getLogger("formation.net.router")

DEFAULT_LISTEN = "tcp/127.0.0.1:7447"


def router_config(listen: Iterable[str] = (), config_file: Path | None = None) -> zenoh.Config:
    """A router's session configuration: the user's JSON5 file, else ``listen`` with scouting off."""
    if config_file is not None:
        c = zenoh.Config.from_file(str(config_file))
        c.insert_json5("mode", '"router"')
        return c
    endpoints = list(listen) or [DEFAULT_LISTEN]
    c = zenoh.Config()
    c.insert_json5("mode", '"router"')
    c.insert_json5("listen/endpoints", json.dumps(endpoints))
    # nothing is discovered or announced beyond the endpoints named: no multicast, no gossip out
    c.insert_json5("scouting/multicast/enabled", "false")
    c.insert_json5("timestamping/enabled", "true")
    return c


class Router:
    """A running router; a context manager (the session closes on exit, as Zenoh requires)."""

    def __init__(self, listen: Iterable[str] = (), config_file: Path | None = None):
        self._config = router_config(listen, config_file)
        self._session: zenoh.Session | None = None

    def __enter__(self) -> Router:
        self._session = zenoh.open(self._config)
        return self

    def __exit__(self, *exc: object) -> None:
        if self._session is not None:
            self._session.close()
            self._session = None

    @property
    def zid(self) -> str:
        if self._session is None:
            raise RuntimeError("the router is not running")
        return str(self._session.info.zid())

    def listening(self) -> list[str]:
        """The endpoints it was configured to listen on (from the config file too)."""
        endpoints = json.loads(self._config.get_json("listen/endpoints"))
        if isinstance(endpoints, dict):  # per-mode lists: {"router": [...], "peer": [...]}
            endpoints = endpoints.get("router", [e for v in endpoints.values() for e in v])
        return list(endpoints)

    def links(self) -> dict[str, list[str]]:
        """Zenoh ids of the routers and peers connected to it now."""
        if self._session is None:
            raise RuntimeError("the router is not running")
        info = self._session.info
        return {"routers": [str(z) for z in info.routers_zid()], "peers": [str(z) for z in info.peers_zid()]}


def serve(listen: Iterable[str] = (), config_file: Path | None = None, stop: threading.Event | None = None) -> None:
    """Run a router until SIGINT/SIGTERM (or ``stop`` is set); closes its session on the way out."""
    stop = stop or threading.Event()
    if threading.current_thread() is threading.main_thread():
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, lambda *_: stop.set())
    with Router(listen, config_file) as router:
        where = ", ".join(router.listening())
        log.info("router %s listening on %s", router.zid, where)
        print(f"formation router: {router.zid} listening on {where}", flush=True)
        while not stop.wait(0.2):
            pass
