"""msgspec's typed msgpack decoder for the hot message types (sensor, cmd, share, clock).

The structs are built from :mod:`formation.net.wire_schema`'s table (types, ranges, choices), so
they accept exactly what :func:`formation.net.wire.decode_reference` accepts; the property tests
check that on random and mutated messages. A message msgspec refuses is handed back (``None``) so
that the reference decoder names the reason: rejections cost the reference's time, valid messages
msgspec's. The bytes on the wire are the same either way: msgspec only reads msgpack here.

One known difference, on payloads no sender produces: an unknown field holding a map whose keys
are themselves maps or lists is skipped by msgspec (the contract: unknown fields are ignored) but
makes msgpack's unpacker, hence the reference decoder, fail (``garbage``).
"""

from __future__ import annotations

from typing import Annotated, Any, Literal

import msgspec

from .wire import Envelope
from .wire_schema import ENVELOPE, HOT_TYPES, KNOWN_VERSIONS, MESSAGES, Field

_ENVELOPE_NAMES = {f.name for f in ENVELOPE}


def _annotation(f: Field) -> Any:
    if f.kind == "int":
        return Annotated[int, msgspec.Meta(ge=int(f.lo), le=int(f.hi))]
    if f.kind == "float":
        return Annotated[float, msgspec.Meta(ge=f.lo, le=f.hi)]
    if f.kind == "str":
        return Literal[f.choices] if f.choices else str  # type: ignore[valid-type]
    if f.kind == "vec":
        elements = tuple(Annotated[float, msgspec.Meta(ge=lo, le=hi)] for lo, hi in f.element_ranges())
        return tuple[elements]  # type: ignore[valid-type]
    raise ValueError(f"no fast decoding for {f.kind} fields ({f.name})")


def _struct(msg_type: str) -> type[msgspec.Struct]:
    spec: list[tuple[Any, ...]] = [
        ("v", Literal[KNOWN_VERSIONS]),  # type: ignore[valid-type]
        ("type", Literal[msg_type]),  # type: ignore[valid-type]
    ]
    spec += [(f.name, _annotation(f)) for f in ENVELOPE[2:]]
    optional = []
    for f in MESSAGES[msg_type]:
        if f.need == "yes":
            spec.append((f.name, _annotation(f)))
        else:
            optional.append((f.name, _annotation(f) | msgspec.UnsetType, msgspec.UNSET))
    return msgspec.defstruct(f"Wire_{msg_type}", spec + optional)


def _builder(msg_type: str):
    """fields dict from a decoded struct, exactly as the reference decoder returns them (or None)."""
    fields = MESSAGES[msg_type]
    names = [f.name for f in fields if f.need == "yes"]
    vectors = {f.name for f in fields if f.kind == "vec"}
    if msg_type != "cmd":

        def build(m: Any) -> dict[str, Any]:
            return {n: (list(getattr(m, n)) if n in vectors else getattr(m, n)) for n in names}

        return build

    modes = {"torque": ("tau",), "velocity": ("v_mps", "omega_radps")}

    def build_cmd(m: Any) -> dict[str, Any] | None:
        out = {"robot": m.robot, "step": m.step, "t_s": m.t_s, "mode": m.mode}
        for n in modes[m.mode]:
            value = getattr(m, n)
            if value is msgspec.UNSET:
                return None  # a required field is missing: the reference names it
            out[n] = list(value) if n in vectors else value
        if m.u is not msgspec.UNSET:
            out["u"] = list(m.u)
        return out

    return build_cmd


DECODERS = {t: msgspec.msgpack.Decoder(_struct(t)) for t in HOT_TYPES}
_BUILDERS = {t: _builder(t) for t in HOT_TYPES}


def decode(payload: bytes, expect: str) -> tuple[Envelope, dict[str, Any]] | None:
    """The message, when msgspec accepts it as a valid ``expect``; None otherwise (never raises)."""
    try:
        m = DECODERS[expect].decode(payload)
        fields = _BUILDERS[expect](m)
    except Exception:  # any refusal: the reference decoder decides and names the reason
        return None
    if fields is None:
        return None
    return Envelope(expect, m.sender, m.seq, m.sent_s, m.v), fields
