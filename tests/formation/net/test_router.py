"""The router forwards between sessions that only connect to it (clients and peers alike)."""

from __future__ import annotations

import json
import threading
import time

import zenoh

from formation.net.router import Router
from tests.procs import free_port


def _session(mode: str, port: int) -> zenoh.Session:
    c = zenoh.Config()
    c.insert_json5("mode", json.dumps(mode))
    c.insert_json5("listen/endpoints", "[]")
    c.insert_json5("connect/endpoints", json.dumps([f"tcp/127.0.0.1:{port}"]))
    c.insert_json5("scouting/multicast/enabled", "false")
    return zenoh.open(c)


def test_router_forwards_between_sessions_that_only_connect_to_it():
    port = free_port()
    got: list[bytes] = []
    arrived = threading.Event()

    def on_sample(sample: zenoh.Sample) -> None:
        got.append(sample.payload.to_bytes())
        arrived.set()

    with Router([f"tcp/127.0.0.1:{port}"]) as router:
        with _session("client", port) as sender, _session("peer", port) as receiver:
            receiver.declare_subscriber("demo/**", on_sample)
            deadline = time.monotonic() + 10
            while not arrived.is_set() and time.monotonic() < deadline:
                sender.put("demo/x", b"through the router")  # until the subscription has propagated
                arrived.wait(0.1)
            assert got and got[0] == b"through the router"
            assert len(router.links()["peers"]) + len(router.links()["routers"]) >= 1
