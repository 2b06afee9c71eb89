"""``bench_wire()``: what decoding one message costs, pure-msgpack decoder against msgspec's, same run.

For a share, a sensor sample and a command (the messages every agent decodes every tick) and for
three kinds of rejected message (what a flood of invalid traffic costs a receiver), it prints the
microseconds per message of: ``msgpack.unpackb`` alone (the floor for a pure-msgpack decoder),
the version 1 decoder (a copy of ``wire.decode`` as it was before version 2, the baseline),
:func:`formation.net.wire.decode_reference` (msgpack plus the Python checks: the version 1 decoder's
algorithm with version 2's ranges) and :func:`formation.net.wire.decode` (msgspec's typed decoder
for the hot types; rejections fall back to the reference to name the reason). Both decoders read the
same bytes; the property tests check that they accept the same messages.
"""

from __future__ import annotations

import math
import timeit
from collections.abc import Callable

import msgpack

from formation.net import wire

_ENV = {"sender": "agent/3", "seq": 12345, "sent_s": 1.7e9}

# ---------------------------------------------------------------- the baseline: wire.decode of version 1
_V1_ENVELOPE = {"v": "int", "type": "str", "sender": "str", "seq": "int", "sent_s": "float"}
_V1_SCHEMAS = {
    "sensor": {"robot": "int", "step": "int", "t_s": "float", "state": ("vec", 5)},
    "cmd": {"robot": "int", "step": "int", "t_s": "float", "mode": "str"},
    "share": {
        **{"robot": "int", "step": "int", "t_s": "float"},
        **{k: ("vec", 2) for k in ("z", "vel", "u", "S", "rho")},
        "hops": "int",
    },
}
_V1_MODES = {"torque": {"tau": ("vec", 2)}, "velocity": {"v_mps": "float", "omega_radps": "float"}}


def _v1_check(kind, value, name):
    if kind == "int":
        if isinstance(value, bool) or not isinstance(value, int):
            raise ValueError("bad_type")
        return value
    if kind == "float":
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ValueError("bad_type")
        if not math.isfinite(value):
            raise ValueError("not_finite")
        return float(value)
    if kind == "str":
        if not isinstance(value, str):
            raise ValueError("bad_type")
        return value
    _, n = kind
    if not isinstance(value, (list, tuple)) or len(value) != n:
        raise ValueError("bad_shape")
    return [_v1_check("float", x, f"{name}[{i}]") for i, x in enumerate(value)]


def _v1_decode(payload: bytes, expect: str) -> tuple[dict, dict]:
    """Version 1's decoder, step for step (its error paths raise ValueError here)."""
    try:
        body = msgpack.unpackb(payload, raw=False, strict_map_key=True)
    except Exception:
        raise ValueError("garbage") from None
    if not isinstance(body, dict):
        raise ValueError("garbage")
    if body.get("v") != 1:
        raise ValueError("bad_version")
    for name, kind in _V1_ENVELOPE.items():
        if name not in body:
            raise ValueError("missing_field")
        _v1_check(kind, body[name], name)
    msg_type = body["type"]
    if msg_type != expect:
        raise ValueError("bad_type")
    schema = dict(_V1_SCHEMAS[msg_type])
    if msg_type == "cmd":
        mode = body.get("mode")
        if mode not in _V1_MODES:  # a list or map here raised TypeError in version 1
            raise ValueError("bad_type")
        schema.update(_V1_MODES[mode])
        schema["u"] = ("vec", 2) if "u" in body else None
    fields = {}
    for name, kind in schema.items():
        if kind is None:
            continue
        if name not in body:
            raise ValueError("missing_field")
        fields[name] = _v1_check(kind, body[name], name)
    return {k: body[k] for k in ("type", "sender", "seq", "sent_s")}, fields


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
    """``fn`` with any exception swallowed, on purpose: the benchmark times the reject path too
    (a decoder raising on a bad message is the figure measured, not a failure to report)."""

    def call() -> None:
        try:
            fn()
        except Exception:  # on purpose: the raise is what is timed (see the docstring)
            pass

    return call


def bench_wire(duration_s: float | None = None, n: int = 20000) -> None:
    """Print us/message of each decoder for each message (``duration_s`` is unused: fixed counts)."""
    print(f"wire.decode per message (best of 5 x {n} calls; msgspec {'on' if wire.FAST else 'NOT installed'}):")
    print(f"  {'message':30s} {'unpackb':>9s} {'v1 decode':>10s} {'reference':>10s} {'decode':>9s} {'v1/decode':>9s}")
    for name, (expect, payload) in _messages().items():
        as_v1 = payload.replace(b"\xa1v\x02", b"\xa1v\x01", 1)  # the same message, stamped version 1
        floor = _per_call_us(_swallow(lambda p=payload: msgpack.unpackb(p, raw=False)), n)
        old = _per_call_us(_swallow(lambda p=as_v1, e=expect: _v1_decode(p, e)), n)
        ref = _per_call_us(_swallow(lambda p=payload, e=expect: wire.decode_reference(p, e)), n)
        new = _per_call_us(_swallow(lambda p=payload, e=expect: wire.decode(p, e)), n)
        print(f"  {name:30s} {floor:6.2f} us {old:7.2f} us {ref:7.2f} us {new:6.2f} us {old / new:8.1f}x")
    env, fields = wire.decode(_messages()["share"][1], "share")
    to_core = _per_call_us(lambda: wire.share_from(fields), n)
    print(f"  (then wire.share_from, fields -> SharedState with numpy arrays: {to_core:.2f} us)")


if __name__ == "__main__":
    bench_wire()
