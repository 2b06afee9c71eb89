"""The wire contract in code: encoding (msgpack) and validation of every message, schema version 2.

``docs/wire-contract.md`` is the normative description; the table of fields, types, units and
ranges it shows is :mod:`formation.net.wire_schema`, and this module validates against that table.
Every message is a msgpack map with an envelope (``v`` schema version, ``type``, ``sender``, ``seq``,
``sent_s``) and the fields of its type. :func:`decode` checks version, type, field types, shapes,
finiteness and ranges, and raises :class:`WireError` (and nothing else, for any input) with a
:class:`Reason`; receivers count and drop such messages, they never crash on them. The
plausibility checks that need the run's context (who owns a key, the schedule) are the pure
functions of :mod:`formation.net.wire_checks`.

Two decoders accept exactly the same messages: :func:`decode_reference` (msgpack and Python checks;
it names the reason of a rejection) and, for the hot types (sensor, cmd, share, clock), msgspec's
typed decoder (:mod:`formation.net.wire_fast`, several times faster). :func:`decode` tries the fast
one and lets the reference name the reason when it refuses.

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
from .wire_schema import ENCODING, ENVELOPE, KNOWN_VERSIONS, MESSAGES, SCHEMA_VERSION, Field, Reason

# The version the project's processes put on what they send: 2, now that each of them does what
# version 2 asks (docs/wire-contract.md, "Versions"). Receivers accept 1 and 2; ``formation start``
# without a scenario still sends a version 1 start (it knows no duration or rates to put in one).
SENT_VERSION = SCHEMA_VERSION

__all__ = [
    "ENCODING",
    "KNOWN_VERSIONS",
    "SCHEMA_VERSION",
    "SENT_VERSION",
    "Envelope",
    "Reason",
    "WireError",
    "decode",
    "decode_reference",
    "encode",
]


class WireError(ValueError):
    """A received message does not satisfy the contract.

    ``reason`` is a :class:`Reason` (a str: the counter key), ``detail`` names the field and value,
    ``sender`` is the envelope's sender when the message got that far (else None).
    """

    def __init__(self, reason: Reason | str, detail: str, sender: str | None = None):
        super().__init__(f"{reason}: {detail}")
        self.reason = Reason(reason)
        self.detail = detail
        self.sender = sender


@dataclass
class Envelope:
    type: str
    sender: str
    seq: int
    sent_s: float
    version: int = SENT_VERSION


def encode(
    msg_type: str,
    sender: str,
    seq: int,
    fields: dict[str, Any],
    sent_s: float | None = None,
    version: int = SENT_VERSION,
) -> bytes:
    """Pack one message. ``fields`` must already use plain Python numbers and lists."""
    body = {
        "v": version,
        "type": msg_type,
        "sender": sender,
        "seq": seq,
        "sent_s": time.time() if sent_s is None else sent_s,
    }
    body.update(fields)
    return msgpack.packb(body, use_bin_type=True)


# ---------------------------------------------------------------- the reference decoder


def _number(value: Any, name: str, lo: float | None, hi: float | None) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise WireError(Reason.BAD_TYPE, f"{name} = {value!r} is not a number")
    x = float(value)
    if not math.isfinite(x):
        raise WireError(Reason.NOT_FINITE, f"{name} = {value!r}")
    if lo is not None and not lo <= x <= hi:
        raise WireError(Reason.OUT_OF_RANGE, f"{name} = {value!r} outside {lo:g}..{hi:g}")
    return x


def check_field(f: Field, value: Any, name: str | None = None) -> Any:
    """``value`` as field ``f`` holds it (float for float, list of floats for vec), or WireError."""
    name = name or f.name
    kind = f.kind
    if kind == "int":
        if isinstance(value, bool) or not isinstance(value, int):
            raise WireError(Reason.BAD_TYPE, f"{name} = {value!r} is not an integer")
        if not f.lo <= value <= f.hi:
            raise WireError(Reason.OUT_OF_RANGE, f"{name} = {value!r} outside {f.range_text}")
        return value
    if kind == "float":
        return _number(value, name, f.lo, f.hi)
    if kind == "str":
        if not isinstance(value, str):
            raise WireError(Reason.BAD_TYPE, f"{name} = {value!r} is not a string")
        if f.choices and value not in f.choices:
            raise WireError(Reason.BAD_TYPE, f"{name} = {value!r} (known: {', '.join(f.choices)})")
        return value
    if kind == "strs":
        if not isinstance(value, list) or not all(isinstance(x, str) for x in value):
            raise WireError(Reason.BAD_TYPE, f"{name} must be a list of strings")
        return value
    if kind == "map":
        if not isinstance(value, dict):
            raise WireError(Reason.BAD_TYPE, f"{name} is not a map")
        return value
    if not isinstance(value, (list, tuple)) or len(value) != f.size:
        raise WireError(Reason.BAD_SHAPE, f"{name} must be a list of {f.size} numbers, got {value!r}")
    return [_number(x, f"{name}[{i}]", lo, hi) for i, (x, (lo, hi)) in enumerate(zip(value, f.element_ranges()))]


def _needed(f: Field, version: int, mode: str | None) -> bool | None:
    """True: required; False: checked when present; None: not this message's (ignored)."""
    if f.need == "yes":
        return True
    if f.need == "v2":
        return version >= 2
    if f.need == "no":
        return False
    return True if f.need == mode else None


def decode_reference(payload: bytes, expect: str | None = None) -> tuple[Envelope, dict[str, Any]]:
    """Unpack and validate with msgpack and Python checks. Raises WireError only, for any input."""
    try:
        body = msgpack.unpackb(payload, raw=False, strict_map_key=False)
    except Exception as exc:  # msgpack raises several unrelated types on garbage
        raise WireError(Reason.GARBAGE, f"not msgpack: {type(exc).__name__}: {exc}") from None
    if not isinstance(body, dict):
        raise WireError(Reason.GARBAGE, "not a msgpack map")
    if not all(isinstance(k, str) for k in body):
        raise WireError(Reason.GARBAGE, "a map key is not a string")
    version = body.get("v")
    if type(version) is not int or version not in KNOWN_VERSIONS:
        known = " and ".join(str(v) for v in KNOWN_VERSIONS)
        raise WireError(Reason.BAD_VERSION, f"schema version {version!r}; this receiver speaks {known}")
    for f in ENVELOPE[1:]:
        if f.name not in body:
            raise WireError(Reason.MISSING_FIELD, f"envelope field {f.name!r}")
        check_field(f, body[f.name])
    msg_type, sender = body["type"], body["sender"]
    try:
        if expect is not None and msg_type != expect:
            raise WireError(Reason.BAD_TYPE, f"message type {msg_type!r} on a {expect!r} key")
        mode = body.get("mode") if msg_type == "cmd" else None
        fields: dict[str, Any] = {}
        for f in MESSAGES[msg_type]:
            need = _needed(f, version, mode)
            if need is None:
                continue
            if f.name not in body:
                if need:
                    raise WireError(Reason.MISSING_FIELD, f"{msg_type} field {f.name!r}")
                continue
            fields[f.name] = check_field(f, body[f.name])
    except WireError as exc:
        exc.sender = sender
        raise
    return Envelope(msg_type, sender, body["seq"], float(body["sent_s"]), version), fields


try:  # msgspec's typed decoder for the hot types, when it is installed (a core dependency)
    from . import wire_fast as _fast
except ImportError:  # pragma: no cover - the pure-msgpack decoder alone is complete
    _fast = None

FAST = _fast is not None


def decode(payload: bytes, expect: str | None = None) -> tuple[Envelope, dict[str, Any]]:
    """Unpack and validate one message (of type ``expect`` if given). Raises WireError only.

    Returns the envelope and the type's fields (floats as float, vectors as lists of floats).
    """
    if _fast is not None and expect in _fast.DECODERS:
        got = _fast.decode(payload, expect)
        if got is not None:
            return got
    return decode_reference(payload, expect)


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
    out: dict[str, Any] = {"robot": c.robot, "step": c.step, "t_s": c.t_s, "mode": c.mode}
    if c.mode == "velocity" and c.velocity is not None:
        out["v_mps"], out["omega_radps"] = float(c.velocity[0]), float(c.velocity[1])
    else:
        out["mode"], out["tau"] = "torque", c.tau.tolist()
    if u is not None:
        out["u"] = u.tolist()
    return out


def command_from(f: dict[str, Any]) -> WheelCommand:
    if f["mode"] == "velocity":
        return WheelCommand(f["robot"], f["step"], f["t_s"], np.zeros(2), "velocity", (f["v_mps"], f["omega_radps"]))
    return WheelCommand(f["robot"], f["step"], f["t_s"], np.array(f["tau"]))
