"""The wire decoder (schema v2): every rejection rule by name, property-based robustness, the fast
(msgspec) and reference (msgpack) decoders agreeing, bytes identical to the version 1 encoder,
version 1 handling and the plausibility helpers."""

from __future__ import annotations

import math

import msgpack
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from formation.net import wire, wire_checks
from formation.net.wire import Reason, WireError
from formation.net.wire_schema import ENVELOPE, HOT_TYPES, MESSAGES, Field

TYPES = tuple(MESSAGES)
PROPERTY = settings(max_examples=300, deadline=None, database=None, suppress_health_check=[HealthCheck.too_slow])


def good(msg_type: str, version: int = 2, **changes) -> dict:
    """A valid message body of ``msg_type`` (``None`` in ``changes`` deletes a field)."""
    fields = {
        "sensor": {"robot": 3, "step": 100, "t_s": 0.1, "state": [0.1, 0.2, 0.3, 0.4, 0.5]},
        "cmd": {"robot": 3, "step": 100, "t_s": 0.1, "mode": "torque", "tau": [0.001, -0.002]},
        "share": {
            "robot": 3,
            "step": 100,
            "t_s": 0.099,
            "z": [1.0, 2.0],
            "vel": [0.1, 0.2],
            "u": [0.5, -0.5],
            "S": [0.0, 0.01],
            "rho": [0.2, 0.2],
            "hops": 1,
        },
        "clock": {"step": 100, "t_s": 0.1},
        "start": {
            "t0_wall_s": 1.7e9,
            "clock": "wall",
            "roles": ["plant", "launcher"],
            "duration_s": 15.0,
            "physics_hz": 1000,
            "sensor_hz": 100,
            "control_hz": 100,
        },
        "stop": {"reason": "end"},
        "diag": {"role": "plant", "body": {"rate": 1.0}},
    }[msg_type]
    body = {"v": version, "type": msg_type, "sender": "agent/3", "seq": 7, "sent_s": 1.7e9, **fields}
    for k, v in changes.items():
        if v is None:
            body.pop(k)
        else:
            body[k] = v
    return body


def pack(body) -> bytes:
    return msgpack.packb(body, use_bin_type=True)


def reason_of(payload: bytes, expect: str | None = None) -> Reason:
    with pytest.raises(WireError) as info:
        wire.decode(payload, expect)
    assert isinstance(info.value.reason, Reason)
    return info.value.reason


# ---------------------------------------------------------------- every rejection rule by name


@pytest.mark.parametrize("msg_type", TYPES)
def test_a_valid_message_of_every_type_decodes(msg_type):
    env, fields = wire.decode(pack(good(msg_type)), msg_type)
    assert (env.type, env.sender, env.seq, env.version) == (msg_type, "agent/3", 7, 2)
    assert set(fields) <= {f.name for f in MESSAGES[msg_type]}


@pytest.mark.parametrize(
    "payload",
    [b"", b"\xc1\xc1 not msgpack", pack([1.0, 2.0]), pack("a string"), pack(3), b"\x81\x01\x02", "not bytes", None],
)
def test_garbage(payload):
    assert reason_of(payload, "sensor") == Reason.GARBAGE


def test_garbage_for_trailing_bytes_and_non_string_keys():
    assert reason_of(pack(good("sensor")) + b"\x00", "sensor") == Reason.GARBAGE
    assert reason_of(pack({**good("sensor"), 5: 1}), "sensor") == Reason.GARBAGE


@pytest.mark.parametrize("v", [None, 0, 3, True, 1.0, "2", [2]])
def test_bad_version_names_the_versions_spoken(v):
    with pytest.raises(WireError) as info:
        wire.decode(pack(good("sensor", v=v)), "sensor")
    assert info.value.reason == Reason.BAD_VERSION
    assert "speaks 1 and 2" in str(info.value)


@pytest.mark.parametrize(
    "msg_type, changes",
    [
        ("sensor", {"step": "12"}),
        ("sensor", {"step": 12.0}),
        ("sensor", {"robot": True}),
        ("sensor", {"t_s": "0.1"}),
        ("sensor", {"state": ["0"] * 5}),
        ("sensor", {"sender": 5}),
        ("sensor", {"type": "warp"}),
        ("cmd", {"mode": "warp"}),
        ("cmd", {"mode": ["torque"]}),  # version 1 raised TypeError (unhashable) here
        ("cmd", {"mode": {"torque": 1}}),
        ("cmd", {"mode": 3}),
        ("start", {"clock": "sundial"}),
        ("start", {"roles": "plant"}),
        ("start", {"roles": ["plant", 3]}),
        ("start", {"physics_hz": 1000.0}),
        ("stop", {"reason": 5}),
        ("diag", {"body": "not a map"}),
        ("share", {"hops": 1.5}),
    ],
)
def test_bad_type(msg_type, changes):
    assert reason_of(pack(good(msg_type, **changes)), msg_type) == Reason.BAD_TYPE


def test_bad_type_for_a_message_on_another_types_key():
    assert reason_of(pack(good("sensor")), "cmd") == Reason.BAD_TYPE


@pytest.mark.parametrize(
    "msg_type, name, value",
    [
        ("sensor", "state", [0.0] * 4),
        ("sensor", "state", [0.0] * 6),
        ("sensor", "state", 0.0),
        ("cmd", "tau", [0.0]),
        ("cmd", "u", [0.0] * 3),
        ("share", "z", []),
        ("share", "rho", "ab"),
    ],
)
def test_bad_shape(msg_type, name, value):
    assert reason_of(pack(good(msg_type, **{name: value})), msg_type) == Reason.BAD_SHAPE


@pytest.mark.parametrize(
    "msg_type, changes",
    [
        ("sensor", {"seq": None}),
        ("sensor", {"sent_s": None}),
        ("sensor", {"type": None}),
        ("sensor", {"state": None}),
        ("share", {"hops": None}),
        ("cmd", {"tau": None}),
        ("cmd", {"mode": "velocity", "v_mps": 0.1}),  # velocity mode without omega_radps
        ("start", {"duration_s": None}),  # required in version 2
        ("start", {"physics_hz": None}),
        ("diag", {"body": None}),
    ],
)
def test_missing_field(msg_type, changes):
    assert reason_of(pack(good(msg_type, **changes)), msg_type) == Reason.MISSING_FIELD


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
@pytest.mark.parametrize("msg_type, name", [("sensor", "t_s"), ("sensor", "sent_s"), ("cmd", "tau"), ("share", "u")])
def test_not_finite(msg_type, name, bad):
    value = [bad, 0.0] if name in ("tau", "u") else bad
    assert reason_of(pack(good(msg_type, **{name: value})), msg_type) == Reason.NOT_FINITE


def _numeric_fields():
    for msg_type, fields in MESSAGES.items():
        for f in (*ENVELOPE[3:], *fields):
            if f.kind in ("int", "float", "vec"):
                yield msg_type, f


def _beyond(f: Field, lo: float, hi: float) -> tuple[list, list]:
    """(values just outside [lo, hi], values at the bounds) for field ``f``'s kind."""
    if f.kind == "int":
        return [int(lo) - 1, int(hi) + 1], [int(lo), int(hi)]
    return [math.nextafter(lo, -math.inf), math.nextafter(hi, math.inf), -1e299, 1e299], [lo, hi]


@pytest.mark.parametrize("msg_type, f", list(_numeric_fields()), ids=lambda x: getattr(x, "name", x))
def test_out_of_range_for_every_numeric_field_and_its_bounds_accepted(msg_type, f):
    ranges = f.element_ranges() if f.kind == "vec" else ((f.lo, f.hi),)
    base = good(msg_type, mode="torque") if msg_type == "cmd" else good(msg_type)
    if msg_type == "cmd" and f.name in ("v_mps", "omega_radps"):
        base = good("cmd", mode="velocity", tau=None, v_mps=0.1, omega_radps=0.2)
    for i, (lo, hi) in enumerate(ranges):
        outside, bounds = _beyond(f, lo, hi)
        for value in outside + bounds:
            if f.kind == "vec":
                vec = [0.0] * f.size if f.name not in base else list(base[f.name])
                vec[i] = value
                payload = pack({**base, f.name: vec})
            else:
                payload = pack({**base, f.name: value})
            if value in bounds:
                wire.decode(payload, msg_type)  # the bounds themselves are valid
                assert wire.decode(payload, msg_type) == wire.decode_reference(payload, msg_type)
            else:
                assert reason_of(payload, msg_type) == Reason.OUT_OF_RANGE, (f.name, value)


def test_unknown_fields_are_ignored():
    body = good("sensor", extra={"anything": [1, {"x": None}]}, also=b"\x00")
    env, fields = wire.decode(pack(body), "sensor")
    assert "extra" not in fields and fields["robot"] == 3


def test_reasons_are_strings_receivers_can_count_and_wire_errors_name_the_sender():
    with pytest.raises(WireError) as info:
        wire.decode(pack(good("share", sender="agent/9", z=[math.nan, 0.0])), "share")
    err = info.value
    assert err.reason == "not_finite" and err.sender == "agent/9" and "z[0]" in err.detail
    assert {err.reason: 1} == {"not_finite": 1}


# ---------------------------------------------------------------- version 1


@pytest.mark.parametrize("msg_type", TYPES)
def test_version_1_messages_are_accepted_as_version_1(msg_type):
    body = good(msg_type, version=1)
    if msg_type == "start":
        for name in ("duration_s", "physics_hz", "sensor_hz", "control_hz"):
            body.pop(name)
    env, fields = wire.decode(pack(body), msg_type)
    assert env.version == 1
    if msg_type == "start":
        assert "duration_s" not in fields


def test_version_1_fields_still_meet_the_ranges():
    assert reason_of(pack(good("sensor", version=1, state=[1e299, 0, 0, 0, 0])), "sensor") == Reason.OUT_OF_RANGE


# ---------------------------------------------------------------- bytes: the version 1 encoder


def _v1_encode(msg_type: str, sender: str, seq: int, fields: dict, sent_s: float) -> bytes:
    """The version 1 encoder, as it was: the envelope then the fields, one msgpack map."""
    body = {"v": 1, "type": msg_type, "sender": sender, "seq": seq, "sent_s": sent_s}
    body.update(fields)
    return msgpack.packb(body, use_bin_type=True)


@pytest.mark.parametrize("msg_type", TYPES)
def test_bytes_are_those_of_the_version_1_encoder_and_both_decoders_read_them_alike(msg_type):
    body = good(msg_type, version=1)
    env_keys = {"v", "type", "sender", "seq", "sent_s"}
    fields = {k: v for k, v in body.items() if k not in env_keys}
    old = _v1_encode(msg_type, "agent/3", 7, fields, 1.7e9)
    new = wire.encode(msg_type, "agent/3", 7, fields, sent_s=1.7e9, version=1)
    assert new == old
    # decoded by the new decoder (fast path for hot types) and by plain msgpack (the v1 decoder's reading)
    env, got = wire.decode(old, msg_type)
    assert got == {k: v for k, v in msgpack.unpackb(old).items() if k not in env_keys}
    assert wire.decode(old, msg_type) == wire.decode_reference(old, msg_type)


# ---------------------------------------------------------------- property-based


MSGPACK_INT = st.integers(-(2**63), 2**64 - 1)  # what msgpack can carry


def _value(f: Field):
    if f.kind == "int":
        return st.integers(int(f.lo), int(f.hi))
    if f.kind == "float":
        return st.floats(f.lo, f.hi, allow_nan=False)
    if f.kind == "str":
        return st.sampled_from(f.choices) if f.choices else st.text(max_size=12)
    if f.kind == "strs":
        return st.lists(st.text(max_size=8), max_size=4)
    if f.kind == "map":
        return st.dictionaries(st.text(max_size=6), MSGPACK_INT | st.floats(allow_nan=False), max_size=3)
    return st.tuples(*(st.floats(lo, hi, allow_nan=False) for lo, hi in f.element_ranges())).map(list)


@st.composite
def valid_bodies(draw, msg_type=None):
    msg_type = msg_type or draw(st.sampled_from(TYPES))
    version = draw(st.sampled_from((1, 2)))
    body = {
        "v": version,
        "type": msg_type,
        "sender": draw(st.text(max_size=12)),
        "seq": draw(_value(ENVELOPE[3])),
        "sent_s": draw(_value(ENVELOPE[4])),
    }
    mode = draw(st.sampled_from(("torque", "velocity"))) if msg_type == "cmd" else None
    for f in MESSAGES[msg_type]:
        if f.name == "mode":
            body["mode"] = mode
        elif f.need in ("yes", mode) or (f.need == "v2" and version == 2):
            body[f.name] = draw(_value(f))
        elif f.need in ("no", "v2") and draw(st.booleans()):
            body[f.name] = draw(_value(f))
    return body


ANY_VALUE = st.recursive(
    st.none() | st.booleans() | MSGPACK_INT | st.floats() | st.text(max_size=6) | st.binary(max_size=6),
    lambda inner: st.lists(inner, max_size=6) | st.dictionaries(st.text(max_size=4), inner, max_size=4),
    max_leaves=12,
)


def _same_outcome(payload: bytes, expect: str | None) -> None:
    """decode (fast where it applies) and decode_reference: the same message, or the same reason."""
    try:
        got = wire.decode(payload, expect)
    except WireError as exc:
        with pytest.raises(WireError) as ref:
            wire.decode_reference(payload, expect)
        assert ref.value.reason == exc.reason
        return
    assert got == wire.decode_reference(payload, expect)
    env, fields = got
    # what came out is itself a valid message: re-encoding it round-trips
    again = wire.encode(env.type, env.sender, env.seq, fields, sent_s=env.sent_s, version=env.version)
    assert wire.decode_reference(again, expect) == got


@PROPERTY
@given(payload=st.binary(max_size=300), expect=st.sampled_from((None, *TYPES)))
def test_any_bytes_give_a_wire_error_or_a_valid_message(payload, expect):
    _same_outcome(payload, expect)


@PROPERTY
@given(body=valid_bodies())
def test_every_valid_message_round_trips_bit_for_bit(body):
    payload = pack(body)
    env, fields = wire.decode(payload, body["type"])
    assert (env.type, env.sender, env.seq, env.version) == (body["type"], body["sender"], body["seq"], body["v"])
    assert math.copysign(1, env.sent_s) == math.copysign(1, body["sent_s"]) and env.sent_s == body["sent_s"]
    assert fields == {k: v for k, v in body.items() if k not in ("v", "type", "sender", "seq", "sent_s")}
    assert wire.decode_reference(payload, body["type"]) == (env, fields)


@PROPERTY
@given(body=valid_bodies(), data=st.data())
def test_mutated_messages_give_a_wire_error_or_a_valid_message_and_both_decoders_agree(body, data):
    keys = sorted(body)
    how = data.draw(st.sampled_from(("delete", "replace", "add")))
    if how == "delete":
        body.pop(data.draw(st.sampled_from(keys)))
    elif how == "replace":
        body[data.draw(st.sampled_from(keys))] = data.draw(ANY_VALUE)
    else:
        body[data.draw(st.text(max_size=8))] = data.draw(ANY_VALUE)
    payload = pack(body)
    for expect in (body.get("type") if body.get("type") in TYPES else None, None):
        _same_outcome(payload, expect)


@PROPERTY
@given(body=valid_bodies(), data=st.data())
def test_byte_flips_in_valid_messages_never_raise_anything_but_wire_error(body, data):
    payload = bytearray(pack(body))
    for _ in range(data.draw(st.integers(1, 4))):
        i = data.draw(st.integers(0, len(payload) - 1))
        payload[i] = data.draw(st.integers(0, 255))
    cut = data.draw(st.integers(1, len(payload)))
    _same_outcome(bytes(payload[:cut]), body["type"])


@pytest.mark.parametrize("msg_type", HOT_TYPES)
def test_the_fast_decoder_takes_the_hot_types(msg_type):
    if not wire.FAST:
        pytest.skip("msgspec is not installed: the reference decoder alone")
    from formation.net import wire_fast

    assert wire_fast.decode(pack(good(msg_type)), msg_type) == wire.decode_reference(pack(good(msg_type)), msg_type)
    assert wire_fast.decode(pack(good(msg_type, step="12")), msg_type) is None  # refused: the reference names it


# ---------------------------------------------------------------- plausibility helpers


@pytest.mark.parametrize(
    "key, sender, ok",
    [
        ("formation/ns/robot/3/sensor", "plant", True),
        ("formation/ns/robot/3/sensor", "plant/3-4", True),
        ("formation/ns/robot/5/sensor", "plant/3-4", False),
        ("formation/ns/robot/3/sensor", "agent/3", False),
        ("formation/ns/robot/3/cmd", "agent/3", True),
        ("formation/ns/robot/3/cmd", "agent/2", False),
        ("formation/ns/robot/3/share", "agent/3", True),
        ("formation/ns/robot/6/cmd", "leader", True),
        ("formation/ns/robot/6/cmd", "agent/6", False),  # the leader's keys are the leader's alone
        ("formation/ns/robot/6/share", "agent/6", False),
        ("formation/ns/robot/6/sensor", "plant/6", True),
        ("formation/ns/robot/3/cmd", "leader", False),
        ("formation/ns/robot/3/cmd", "plant", False),
        ("formation/ns/robot/x/cmd", "agent/x", False),
        ("formation/ns/clock", "plant", True),
        ("formation/ns/clock", "plant/3-4", False),
        ("formation/ns/ctl/start", "launcher", True),
        ("formation/ns/ctl/stop", "launcher", True),
        ("formation/ns/ctl/stop", "agent/3", False),
        ("formation/ns/ctl/stop", "intruder", False),
        ("formation/ns/diag/agent/3", "agent/3", True),
        ("formation/ns/diag/agent/3", "agent/4", False),
        ("robot/3/sensor", "plant/3", True),
        ("formation/robot/robot/3/cmd", "agent/3", True),  # a namespace called robot
    ],
)
def test_sender_must_own_the_key(key, sender, ok):
    assert wire_checks.key_owner_ok(key, sender, leader_id=6) is ok
    if ok:
        wire_checks.check_sender(key, sender, 6)
    else:
        with pytest.raises(WireError) as info:
            wire_checks.check_sender(key, sender, 6)
        assert info.value.reason == Reason.WRONG_SENDER and info.value.sender == sender


def test_robot_field_must_match_the_key():
    wire_checks.check_robot("formation/ns/robot/3/cmd", {"robot": 3})
    with pytest.raises(WireError) as info:
        wire_checks.check_robot("formation/ns/robot/3/cmd", {"robot": 4})
    assert info.value.reason == Reason.WRONG_ROBOT


@pytest.mark.parametrize("hz", [1, 30, 100, 1000, 1024, 44100])
def test_step_at_is_exact_on_the_grid_and_floors_off_it(hz):
    for k in range(0, 20000, 7):
        assert wire_checks.step_at(k / hz, hz) == k
        assert wire_checks.step_at((k + 0.999) / hz, hz) == k
        assert wire_checks.step_at(math.nextafter(k / hz, -1.0), hz) == max(0, k - 1) or k == 0


def test_stamps_per_type():
    wire_checks.check_stamp("sensor", {"step": 350, "t_s": 0.35}, 1000)
    wire_checks.check_stamp("sensor", {"step": 350, "t_s": 0.3507}, 1000)  # off the grid: floor
    wire_checks.check_stamp("cmd", {"step": 350, "t_s": 0.35}, 1000)
    wire_checks.check_stamp("share", {"step": 350, "t_s": 0.3}, 1000, control_hz=100)  # older content
    wire_checks.check_stamp("share", {"step": 350, "t_s": 0.354}, 1000, control_hz=100)  # up to half a period late
    for msg_type, f in [
        ("sensor", {"step": 350, "t_s": 0.3512}),
        ("sensor", {"step": 351, "t_s": 0.3507}),
        ("cmd", {"step": 350, "t_s": 0.3507}),
        ("clock", {"step": 350, "t_s": 0.36}),
        ("share", {"step": 350, "t_s": 0.356}),
    ]:
        with pytest.raises(WireError) as info:
            wire_checks.check_stamp(msg_type, f, 1000, control_hz=100)
        assert info.value.reason == Reason.BAD_STAMP, (msg_type, f)


def test_no_message_from_the_future():
    # wall clock: now is 2.0005 s after t0 at 1 kHz -> step 2000; one control period (10 steps) of tolerance
    latest = wire_checks.latest_allowed_step("wall", 1000, 10, t0_wall_s=100.0, now_wall_s=102.0005)
    assert latest == 2010
    wire_checks.check_not_future(2010, latest)
    with pytest.raises(WireError) as info:
        wire_checks.check_not_future(2011, latest)
    assert info.value.reason == Reason.FUTURE_STEP
    # before t0 nothing but step 0 (+ tolerance) is plausible
    assert wire_checks.latest_allowed_step("wall", 1000, 10, t0_wall_s=100.0, now_wall_s=99.0) == 10
    # lockstep: the plant accepts nothing past its own step
    latest = wire_checks.latest_allowed_step("lockstep", 1000, 0, lockstep_step=500)
    wire_checks.check_not_future(500, latest)
    with pytest.raises(WireError):
        wire_checks.check_not_future(501, latest)
    with pytest.raises(ValueError):
        wire_checks.latest_allowed_step("lockstep", 1000, 0)


def test_start_lists_every_role_and_a_t0_close_to_now():
    fields = good("start")
    wire_checks.check_start(fields, ["plant", "launcher"], now_wall_s=1.7e9 - 1.0)
    for roles, now in [(["plant", "launcher", "agent/1"], 1.7e9), (["plant"], 1.7e9 + 60.0)]:
        with pytest.raises(WireError) as info:
            wire_checks.check_start(fields, roles, now_wall_s=now)
        assert info.value.reason == Reason.BAD_START
    with pytest.raises(WireError, match="agent/1"):
        wire_checks.check_start(fields, ["agent/1"], now_wall_s=1.7e9)


def test_stop_only_from_the_launcher():
    wire_checks.check_sender("formation/ns/ctl/stop", "launcher", 6)
    with pytest.raises(WireError):
        wire_checks.check_sender("formation/ns/ctl/stop", "plant", 6)
