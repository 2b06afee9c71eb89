"""``bench_wire()``: what decoding one message costs, pure-msgpack decoder against msgspec's, same run.

For a share, a sensor sample and a command (the messages every agent decodes every tick) and for
three kinds of rejected message (what a flood of invalid traffic costs a receiver), it prints the
microseconds per message of: ``msgpack.unpackb`` alone (the floor for a pure-msgpack decoder),
:func:`formation.net.wire.decode_reference` (msgpack plus the Python checks: the version 1 decoder's
algorithm with version 2's ranges) and :func:`formation.net.wire.decode` (msgspec's typed decoder
for the hot types; rejections fall back to the reference to name the reason). Both decoders read the
same bytes; the property tests check that they accept the same messages.
"""

from __future__ import annotations

import timeit
from collections.abc import Callable

import msgpack

from formation.net import wire

_ENV = {"sender": "agent/3", "seq": 12345, "sent_s": 1.7e9}


def _messages() -> dict[str, tuple[str, bytes]]:
    """name -> (expected type, payload): three valid hot messages and three rejected ones."""
    share = {
        "robot": 3,
        "step": 4200,
        "t_s": 4.2,
        "z": [1.2345678, -0.9876543],
        "vel": [0.25, 0.0412],
        "u": [0.0123, -0.0456],
        "S": [0.001, -0.002],
        "rho": [0.31, 0.29],
        "hops": 2,
    }
    sensor = {"robot": 3, "step": 4200, "t_s": 4.2, "state": [1.2345678, -0.9876543, 0.1234, 0.2512, -0.0311]}
    cmd = {"robot": 3, "step": 4200, "t_s": 4.2, "mode": "torque", "tau": [0.00123, -0.00045], "u": [0.0123, -0.0456]}

    def enc(t: str, fields: dict) -> bytes:
        return wire.encode(t, _ENV["sender"], _ENV["seq"], fields, sent_s=_ENV["sent_s"], version=wire.SCHEMA_VERSION)

    return {
        "share": ("share", enc("share", share)),
        "sensor": ("sensor", enc("sensor", sensor)),
        "cmd": ("cmd", enc("cmd", cmd)),
        "rejected: garbage": ("share", b"\xc1" * 64),
        "rejected: share out of range": ("share", enc("share", {**share, "z": [1e299, 0.0]})),
        "rejected: cmd mode a list": ("cmd", enc("cmd", {**cmd, "mode": ["torque"]})),
    }


def _per_call_us(fn: Callable[[], object], n: int, repeat: int = 5) -> float:
    """Best of ``repeat`` runs of ``n`` calls, in microseconds per call (the least disturbed figure)."""
    return min(timeit.repeat(fn, number=n, repeat=repeat)) / n * 1e6


def _swallow(fn: Callable[[], object]) -> Callable[[], None]:
    def call() -> None:
        try:
            fn()
        except Exception:
            pass

    return call


def bench_wire(duration_s: float | None = None, n: int = 20000) -> None:
    """Print us/message of each decoder for each message (``duration_s`` is unused: fixed counts)."""
    print(f"wire.decode per message (best of 5 x {n} calls; msgspec {'on' if wire.FAST else 'NOT installed'}):")
    print(f"  {'message':30s} {'unpackb':>9s} {'reference':>10s} {'decode':>9s} {'speed-up':>9s}")
    for name, (expect, payload) in _messages().items():
        floor = _per_call_us(_swallow(lambda p=payload: msgpack.unpackb(p, raw=False)), n)
        ref = _per_call_us(_swallow(lambda p=payload, e=expect: wire.decode_reference(p, e)), n)
        new = _per_call_us(_swallow(lambda p=payload, e=expect: wire.decode(p, e)), n)
        print(f"  {name:30s} {floor:7.2f} us {ref:8.2f} us {new:7.2f} us {ref / new:8.1f}x")
    env, fields = wire.decode(_messages()["share"][1], "share")
    to_core = _per_call_us(lambda: wire.share_from(fields), n)
    print(f"  (then wire.share_from, fields -> SharedState with numpy arrays: {to_core:.2f} us)")


if __name__ == "__main__":
    bench_wire()
