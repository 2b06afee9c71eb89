"""The wire contract's one table: every message type, its fields, their types, units and ranges.

``docs/wire-contract.md`` shows this table (``python -m formation.net.wire_schema`` prints its
Markdown); ``tests/formation/net/test_wire_contract.py`` parses the page and checks it against this
module and against what the emulator sends, so the page and the code cannot drift apart.
:mod:`formation.net.wire` validates with it (both the pure-msgpack decoder and the msgspec one).

Ranges are *physical* bounds, inclusive: far wider than any robot of the project reaches, so that a
value outside one is a fault (a law gone unstable, a corrupted or forged message), never a fast
robot. They are what stops a 1e299 m position from propagating through the team.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum

SCHEMA_VERSION = 2  # the version this module implements
KNOWN_VERSIONS = (1, 2)  # versions a receiver accepts (version 1: see docs/wire-contract.md, "Versions")
ENCODING = "application/msgpack"

STEP_MAX = 2**53  # physics steps: every step and step / physics_hz stay exact in float64
INT32 = 2**31


class Reason(StrEnum):
    """Why a message was dropped: the key receivers count rejections under (per reason and sender)."""

    GARBAGE = "garbage"
    BAD_VERSION = "bad_version"
    BAD_TYPE = "bad_type"
    BAD_SHAPE = "bad_shape"
    MISSING_FIELD = "missing_field"
    NOT_FINITE = "not_finite"
    OUT_OF_RANGE = "out_of_range"
    WRONG_SENDER = "wrong_sender"
    WRONG_ROBOT = "wrong_robot"
    BAD_STAMP = "bad_stamp"
    FUTURE_STEP = "future_step"
    BAD_START = "bad_start"
    HANDLER_ERROR = "handler_error"


REASON_MEANINGS: dict[Reason, str] = {
    Reason.GARBAGE: "not msgpack, not a map, or a map key that is not a string",
    Reason.BAD_VERSION: "`v` missing or not a version the receiver speaks",
    Reason.BAD_TYPE: "a field of the wrong type, an unknown `type`, `mode` or `clock`, a type on another type's key",
    Reason.BAD_SHAPE: "a vector of the wrong length",
    Reason.MISSING_FIELD: "a required field is absent",
    Reason.NOT_FINITE: "NaN or infinity in a number",
    Reason.OUT_OF_RANGE: "a number outside the range of its field",
    Reason.WRONG_SENDER: "the sender is not the role that owns the key",
    Reason.WRONG_ROBOT: "`robot` differs from the id in the key",
    Reason.BAD_STAMP: "`step` and `t_s` disagree",
    Reason.FUTURE_STEP: "a step beyond what the schedule allows now",
    Reason.BAD_START: "a start that misses a role of the scenario, or whose `t0_wall_s` is far from now",
    Reason.HANDLER_ERROR: "the receiver's own handler failed on a valid message (a bug, counted, not raised)",
}


@dataclass(frozen=True)
class Field:
    """One field of a message. ``kind``: int, float, str, strs (list of str), map, vec (``size`` floats).

    ``lo``/``hi``: inclusive range (ints and floats; for a vec, every element, unless ``elements``
    gives one range per element). ``choices``: the allowed values of an enumerated str.
    ``need``: "yes" (always), "v2" (required in version 2 messages only), "torque"/"velocity"
    (a cmd in that mode), "no" (optional).
    """

    name: str
    kind: str
    unit: str = ""
    lo: float | None = None
    hi: float | None = None
    size: int = 0
    elements: tuple[tuple[float, float], ...] = ()
    choices: tuple[str, ...] = ()
    need: str = "yes"
    meaning: str = ""

    def element_ranges(self) -> tuple[tuple[float, float], ...]:
        """(lo, hi) of each element of a vec."""
        return self.elements or tuple((self.lo, self.hi) for _ in range(self.size))

    @property
    def type_text(self) -> str:
        """The type as the page writes it: int, float, str, [2 floats], [str], map."""
        if self.kind == "vec":
            return f"[{self.size} floats]"
        return {"strs": "[str]"}.get(self.kind, self.kind)

    @property
    def range_text(self) -> str:
        """The range as the page writes it, e.g. ``-1e6..1e6`` (per element: ``a..b; c..d``)."""
        if self.choices:
            return " \\| ".join(f"`{c}`" for c in self.choices)
        if self.kind == "vec" and self.elements:
            return "; ".join(f"{_num(lo)}..{_num(hi)}" for lo, hi in self.elements)
        if self.lo is None:
            return ""
        return f"{_num(self.lo)}..{_num(self.hi)}"


def _num(x: float) -> str:
    """A bound as the page writes it: integers plainly (2^53 as such), floats in short g form."""
    if x == STEP_MAX:
        return "2^53"
    if x == INT32 - 1:
        return "2^31-1"
    if x == -INT32:
        return "-2^31"
    if x == 2**63 - 1:
        return "2^63-1"
    if float(x).is_integer() and abs(x) < 1e4:
        return str(int(x))
    mantissa, exponent = f"{x:e}".split("e")
    return f"{mantissa.rstrip('0').rstrip('.')}e{int(exponent)}"


POS_M = 1e6  # a team's world: 1000 km
THETA_RAD = 1e7  # heading is not wrapped: 1e7 rad is 10 rad/s for 11 days
SPEED_MPS = 100.0
YAW_RATE_RADPS = 1000.0
ACCEL_MPS2 = 1e5
TORQUE_NM = 1e5
T_MAX_S = 1e7  # 115 days of run time
WALL_MAX_S = 1e10  # epoch seconds (year 2286); 0 is allowed: a robot computer without a clock

ENVELOPE: tuple[Field, ...] = (
    Field("v", "int", "", 1, 2, meaning="schema version: 2 (1 is accepted, see Versions)"),
    Field(
        "type",
        "str",
        choices=("sensor", "cmd", "share", "clock", "start", "stop", "diag"),
        meaning="message type; must match the key",
    ),
    Field("sender", "str", meaning="role of the sender (see Roles); must own the key"),
    Field("seq", "int", "", 1, 2**63 - 1, meaning="per-publisher sequence number, from 1, +1 per message"),
    Field("sent_s", "float", "s", 0.0, WALL_MAX_S, meaning="sender's wall clock (Unix epoch) at send"),
)

_ROBOT = Field("robot", "int", "", -INT32, INT32 - 1, meaning="robot id; must equal `<id>` of the key")
_STEP = Field("step", "int", "physics steps", 0, STEP_MAX, meaning="")
_T = Field("t_s", "float", "s", 0.0, T_MAX_S, meaning="")


def _with(f: Field, meaning: str) -> Field:
    return Field(**{**f.__dict__, "meaning": meaning})


_V2 = (-ACCEL_MPS2, ACCEL_MPS2)
MESSAGES: dict[str, tuple[Field, ...]] = {
    "sensor": (
        _ROBOT,
        _with(_STEP, "`floor(t_s * physics_hz)`: the physics step the instant falls in"),
        _with(_T, "the instant the state was measured (need not be on the step grid)"),
        Field(
            "state",
            "vec",
            "m, m, rad, m/s, rad/s",
            size=5,
            elements=(
                (-POS_M, POS_M),
                (-POS_M, POS_M),
                (-THETA_RAD, THETA_RAD),
                (-SPEED_MPS, SPEED_MPS),
                (-YAW_RATE_RADPS, YAW_RATE_RADPS),
            ),
            meaning="`x, y` of the head point, heading `theta` (not wrapped), axle-centre speed `v`, yaw rate `omega`",
        ),
    ),
    "cmd": (
        _ROBOT,
        _with(_STEP, "the control tick it was made at (a multiple of physics_hz / control_hz)"),
        _with(_T, "`step / physics_hz`"),
        Field("mode", "str", choices=("torque", "velocity"), meaning="which of the fields below apply"),
        Field(
            "tau",
            "vec",
            "N m",
            -TORQUE_NM,
            TORQUE_NM,
            size=2,
            need="torque",
            meaning="wheel torques, **index 0 the right wheel, index 1 the left wheel**",
        ),
        Field("v_mps", "float", "m/s", -SPEED_MPS, SPEED_MPS, need="velocity", meaning="forward speed set-point"),
        Field(
            "omega_radps",
            "float",
            "rad/s",
            -YAW_RATE_RADPS,
            YAW_RATE_RADPS,
            need="velocity",
            meaning="yaw-rate set-point (counter-clockwise positive)",
        ),
        Field("u", "vec", "m/s²", *_V2, size=2, need="no", meaning="the head acceleration it was made for"),
    ),
    "share": (
        _ROBOT,
        _with(_STEP, "the control tick it was made and sent at"),
        _with(_T, "the instant its content refers to (the sensor sample's `t_s`)"),
        Field("z", "vec", "m", -POS_M, POS_M, size=2, meaning="head position"),
        Field("vel", "vec", "m/s", -SPEED_MPS, SPEED_MPS, size=2, meaning="head velocity"),
        Field("u", "vec", "m/s²", *_V2, size=2, meaning="acceleration the neighbours use in their coupling term"),
        Field("S", "vec", "", -1e6, 1e6, size=2, meaning="sliding variable (zeros: leader, SOCA)"),
        Field("rho", "vec", "m/s²", *_V2, size=2, meaning="adaptive switching gain (monitoring only)"),
        Field("hops", "int", "", -2, INT32 - 1, meaning="hops to the leader; -1 no usable path; -2 no state yet"),
    ),
    "clock": (
        _with(_STEP, "the control tick whose samples the plant has all published"),
        _with(_T, "`step / physics_hz`"),
    ),
    "start": (
        Field("t0_wall_s", "float", "s", 0.0, WALL_MAX_S, meaning="wall-clock instant (Unix epoch) of step 0"),
        Field("clock", "str", choices=("wall", "lockstep"), meaning="how time advances"),
        Field("roles", "strs", meaning="every role of the run, the launcher included"),
        Field(
            "duration_s",
            "float",
            "s",
            1e-6,
            T_MAX_S,
            need="v2",
            meaning="run length: it ends at step round(duration_s * physics_hz)",
        ),
        Field("physics_hz", "int", "Hz", 1, 10**6, need="v2", meaning="the time base of `step`"),
        Field("sensor_hz", "int", "Hz", 1, 10**6, need="v2", meaning="rate of `sensor` (divides physics_hz)"),
        Field("control_hz", "int", "Hz", 1, 10**6, need="v2", meaning="rate of `cmd` (divides physics_hz)"),
    ),
    "stop": (Field("reason", "str", meaning="why (free text, for logs)"),),
    "diag": (
        Field("role", "str", meaning="the sender's role"),
        Field("body", "map", meaning="free-form counters (informational)"),
    ),
}

# the hot types: one message per robot per tick; decoded with msgspec when it is available
HOT_TYPES = ("sensor", "cmd", "share", "clock")


@dataclass(frozen=True)
class KeySpec:
    """One key of the namespace (under ``formation/<ns>/``): which type travels there and who owns it."""

    key: str
    type: str
    owner: str
    rate: str


KEYS: tuple[KeySpec, ...] = (
    KeySpec("robot/<id>/sensor", "sensor", "`plant` or `plant/<ids>` listing `<id>`", "`sensor_hz`"),
    KeySpec("robot/<id>/cmd", "cmd", "`agent/<id>`, or `leader` for the leader's id", "`control_hz`"),
    KeySpec("robot/<id>/share", "share", "`agent/<id>`, or `leader` for the leader's id", "`share_hz`"),
    KeySpec("clock", "clock", "`plant` (lockstep only)", "`control_hz`"),
    KeySpec("ctl/start", "start", "`launcher`", "once"),
    KeySpec("ctl/stop", "stop", "`launcher`", "once, at the end"),
    KeySpec("diag/<role>", "diag", "`<role>`", "1 Hz"),
)


def field(msg_type: str, name: str) -> Field:
    """The field ``name`` of ``msg_type`` (or of the envelope)."""
    for f in (*ENVELOPE, *MESSAGES[msg_type]):
        if f.name == name:
            return f
    raise KeyError(f"{msg_type} has no field {name!r}")


def markdown_table(fields: tuple[Field, ...]) -> str:
    """The page's table of ``fields``: | field | type | unit | range | required | meaning |."""
    need = {"yes": "yes", "v2": "v2", "no": "no", "torque": "torque mode", "velocity": "velocity mode"}
    rows = ["| field | type | unit | range | required | meaning |", "|---|---|---|---|---|---|"]
    for f in fields:
        rows.append(f"| `{f.name}` | {f.type_text} | {f.unit} | {f.range_text} | {need[f.need]} | {f.meaning} |")
    return "\n".join(rows)


def markdown_keys() -> str:
    rows = ["| key (under `formation/<ns>/`) | type | owner (the only sender) | rate |", "|---|---|---|---|"]
    rows += [f"| `{k.key}` | {k.type} | {k.owner} | {k.rate} |" for k in KEYS]
    return "\n".join(rows)


def markdown_reasons() -> str:
    rows = ["| reason | meaning |", "|---|---|"]
    rows += [f"| `{r.value}` | {REASON_MEANINGS[r]} |" for r in Reason]
    return "\n".join(rows)


def markdown_tables() -> dict[str, str]:
    """Every table of the page by its marker name: envelope, keys, each message type, reasons."""
    tables = {"envelope": markdown_table(ENVELOPE), "keys": markdown_keys()}
    tables.update({name: markdown_table(fields) for name, fields in MESSAGES.items()})
    tables["reasons"] = markdown_reasons()
    return tables


def markdown() -> str:
    """The page's tables, each under the marker that places it in docs/wire-contract.md."""
    return "\n\n".join(f"<!-- table: {name} -->\n{table}" for name, table in markdown_tables().items()) + "\n"


if __name__ == "__main__":
    print(markdown(), end="")
