"""The bus on loopback: keys, validated delivery, every rejection counted, closing by ``with``."""

from __future__ import annotations

import threading
import time

import pytest
import zenoh

from formation.net.bus import Bus, Keys, make_config
from formation.net.ports import free_port


def test_keys_of_a_namespace():
    k = Keys("ns1")
    assert k.sensor(3) == "formation/ns1/robot/3/sensor" and k.share("*") == "formation/ns1/robot/*/share"
    assert k.alive("agent/3") == "formation/ns1/alive/agent/3" and k.role_of(k.alive("plant/3-4")) == "plant/3-4"
    for bad in ("", "a/b", "a*", "x?"):
        with pytest.raises(ValueError, match="namespace"):
            Keys(bad)


def _wait(pred, timeout=10.0):
    deadline = time.monotonic() + timeout
    while not pred() and time.monotonic() < deadline:
        time.sleep(0.02)
    return pred()


def test_valid_messages_are_delivered_and_bad_ones_counted_by_reason():
    port = free_port()
    ns = f"bus-{port}"
    got = []
    lock = threading.Lock()

    def handler(env, fields):
        if fields["step"] == 99:
            raise RuntimeError("a handler bug")
        with lock:
            got.append((env.sender, fields["robot"], fields["step"]))

    with (
        Bus("sub", ns, make_config([f"tcp/127.0.0.1:{port}"], [])) as sub,
        Bus("pub", ns, make_config([], [f"tcp/127.0.0.1:{port}"])) as pub,
    ):
        sub.subscribe(sub.keys.sensor(1), "sensor", handler)
        seen = threading.Event()
        sub.watch_alive(lambda role, up: seen.set() if role == "pub" and up else None)
        pub.declare_alive()
        assert seen.wait(10.0)
        time.sleep(0.2)  # the subscription's declaration reaches the publisher's session
        send = pub.publisher(pub.keys.sensor(1))
        state = [0.0, 0.0, 0.0, 0.0, 0.0]
        send("sensor", {"robot": 1, "step": 10, "t_s": 0.01, "state": state})
        send("sensor", {"robot": 2, "step": 10, "t_s": 0.01, "state": state})  # robot 2 on robot 1's key
        send("sensor", {"robot": 1, "step": 99, "t_s": 0.099, "state": state})  # the handler raises
        raw = pub.session.declare_publisher(pub.keys.sensor(1))
        raw.put(b"\xc1 not msgpack")
        assert _wait(lambda: sum(sub.rejected.values()) >= 3 and got)
        assert got == [("pub", 1, 10)]
        assert sub.rejected["wrong_robot"] == 1 and sub.rejected["handler_error"] == 1
        assert sum(sub.rejected.values()) == 3  # and one of the wire's reasons for the garbage
        raw.undeclare()
    assert sub._closed and pub._closed
    sub.close()  # idempotent


def test_closing_reaches_the_session_even_when_undeclaring_fails():
    with Bus("solo", "bus-close", make_config([], [])) as bus:
        bus.declare_alive()
        bus._token.undeclare()  # undeclared behind the bus's back: close() must still close the session
    assert bus._closed
    with pytest.raises(zenoh.ZError):
        bus.session.declare_publisher("formation/x")
