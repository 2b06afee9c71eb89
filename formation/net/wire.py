"""The wire contract in code: message schemas, encoding (msgpack) and validation.

``docs/wire-contract.md`` is the normative description; this module implements it. Every message
is a msgpack map with an envelope (``v`` schema version, ``type``, ``sender``, ``seq``,
``sent_s``) and the fields of its type. :func:`decode` checks version, type, field types, shapes
and finiteness, and raises :class:`WireError` naming the problem; receivers count and drop such
messages, they never crash on them.

Floats are msgpack float64, so a value survives the round trip bit for bit (the lockstep run's
equality with the in-process simulation depends on it).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any

import msgpack
import numpy as np

from ..messages import SensorSample, SharedState, WheelCommand

SCHEMA_VERSION = 1
ENCODING = "application/msgpack"


class WireError(ValueError):
    """A received message does not satisfy the contract. ``reason`` is a short counter key."""

    def __init__(self, reason: str, detail: str):
        super().__init__(f"{reason}: {detail}")
        self.reason = reason


# Field kinds: "int", "float", "str", "strs" (list of strings), "map", ("vec", n) for n finite floats.
_ENVELOPE = {"v": "int", "type": "str", "sender": "str", "seq": "int", "sent_s": "float"}
SCHEMAS: dict[str, dict[str, Any]] = {
    "sensor": {"robot": "int", "step": "int", "t_s": "float", "state": ("vec", 5)},
    "cmd": {"robot": "int", "step": "int", "t_s": "float", "mode": "str"},  # + tau or v_mps/omega_radps
    "share": {
        "robot": "int",
        "step": "int",
        "t_s": "float",
        "z": ("vec", 2),
        "vel": ("vec", 2),
        "u": ("vec", 2),
        "S": ("vec", 2),
        "rho": ("vec", 2),
        "hops": "int",
    },
    "clock": {"step": "int", "t_s": "float"},
    "start": {"t0_wall_s": "float", "clock": "str", "roles": "strs"},
    "stop": {"reason": "str"},
    "diag": {"role": "str", "body": "map"},
}
_CMD_MODES = {"torque": {"tau": ("vec", 2)}, "velocity": {"v_mps": "float", "omega_radps": "float"}}


def _check(kind: Any, value: Any, name: str) -> Any:
    if kind == "int":
        if isinstance(value, bool) or not isinstance(value, int):
            raise WireError("bad_type", f"{name} = {value!r} is not an integer")
        return value
    if kind == "float":
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise WireError("bad_type", f"{name} = {value!r} is not a number")
        if not math.isfinite(value):
            raise WireError("not_finite", f"{name} = {value!r}")
        return float(value)
    if kind == "str":
        if not isinstance(value, str):
            raise WireError("bad_type", f"{name} = {value!r} is not a string")
        return value
    if kind == "strs":
        if not isinstance(value, list) or not all(isinstance(x, str) for x in value):
            raise WireError("bad_type", f"{name} must be a list of strings")
        return value
    if kind == "map":
        if not isinstance(value, dict):
            raise WireError("bad_type", f"{name} is not a map")
        return value
    _, n = kind
    if not isinstance(value, (list, tuple)) or len(value) != n:
        raise WireError("bad_shape", f"{name} must be a list of {n} numbers, got {value!r}")
    return [_check("float", x, f"{name}[{i}]") for i, x in enumerate(value)]


@dataclass
class Envelope:
    type: str
    sender: str
    seq: int
    sent_s: float


def encode(msg_type: str, sender: str, seq: int, fields: dict[str, Any], sent_s: float | None = None) -> bytes:
    """Pack one message. ``fields`` must already use plain Python numbers and lists."""
    body = {
        "v": SCHEMA_VERSION,
        "type": msg_type,
        "sender": sender,
        "seq": seq,
        "sent_s": time.time() if sent_s is None else sent_s,
    }
    body.update(fields)
    return msgpack.packb(body, use_bin_type=True)


def decode(payload: bytes, expect: str | None = None) -> tuple[Envelope, dict[str, Any]]:
    """Unpack and validate. Raises WireError (reason: garbage, bad_version, bad_type, ...)."""
    try:
        body = msgpack.unpackb(payload, raw=False, strict_map_key=True)
    except Exception as exc:  # msgpack raises several unrelated types on garbage
        raise WireError("garbage", f"not msgpack: {exc}") from None
    if not isinstance(body, dict):
        raise WireError("garbage", "not a msgpack map")
    if body.get("v") != SCHEMA_VERSION:
        raise WireError("bad_version", f"schema version {body.get('v')!r}, expected {SCHEMA_VERSION}")
    for name, kind in _ENVELOPE.items():
        if name not in body:
            raise WireError("missing_field", f"envelope field {name!r}")
        _check(kind, body[name], name)
    msg_type = body["type"]
    if msg_type not in SCHEMAS:
        raise WireError("bad_type", f"unknown message type {msg_type!r}")
    if expect is not None and msg_type != expect:
        raise WireError("bad_type", f"message type {msg_type!r} on a {expect!r} key")
    schema = dict(SCHEMAS[msg_type])
    if msg_type == "cmd":
        mode = body.get("mode")
        if mode not in _CMD_MODES:
            raise WireError("bad_type", f"cmd mode {mode!r} (known: {', '.join(_CMD_MODES)})")
        schema.update(_CMD_MODES[mode])
        schema["u"] = ("vec", 2) if "u" in body else None
    fields: dict[str, Any] = {}
    for name, kind in schema.items():
        if kind is None:
            continue
        if name not in body:
            raise WireError("missing_field", f"{msg_type} field {name!r}")
        fields[name] = _check(kind, body[name], name)
    env = Envelope(msg_type, body["sender"], body["seq"], float(body["sent_s"]))
    return env, fields


# ---------------------------------------------------------------- core messages <-> fields


def sensor_fields(s: SensorSample) -> dict[str, Any]:
    return {"robot": s.robot, "step": s.step, "t_s": s.t_s, "state": s.state.tolist()}


def sensor_from(f: dict[str, Any]) -> SensorSample:
    return SensorSample(f["robot"], f["step"], f["t_s"], np.array(f["state"]))


def share_fields(s: SharedState, rho: np.ndarray | None = None) -> dict[str, Any]:
    return {
        "robot": s.robot,
        "step": s.step,
        "t_s": s.t_s,
        "z": s.z.tolist(),
        "vel": s.vel.tolist(),
        "u": s.u.tolist(),
        "S": s.S.tolist(),
        "rho": [0.0, 0.0] if rho is None else rho.tolist(),
        "hops": s.hops,
    }


def share_from(f: dict[str, Any]) -> SharedState:
    return SharedState(
        f["robot"],
        f["step"],
        f["t_s"],
        np.array(f["z"]),
        np.array(f["vel"]),
        np.array(f["u"]),
        np.array(f["S"]),
        f["hops"],
    )


def command_fields(c: WheelCommand, u: np.ndarray | None = None) -> dict[str, Any]:
    out = {"robot": c.robot, "step": c.step, "t_s": c.t_s, "mode": "torque", "tau": c.tau.tolist()}
    if u is not None:
        out["u"] = u.tolist()
    return out


def command_from(f: dict[str, Any]) -> WheelCommand:
    if f["mode"] == "velocity":
        return WheelCommand(f["robot"], f["step"], f["t_s"], np.zeros(2), "velocity", (f["v_mps"], f["omega_radps"]))
    return WheelCommand(f["robot"], f["step"], f["t_s"], np.array(f["tau"]))
