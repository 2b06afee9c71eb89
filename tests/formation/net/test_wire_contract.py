"""docs/wire-contract.md against the code and against what the team sends.

A bridge-side conformance check is built from the page's tables alone (field names, types, vector
lengths, units, ranges, required flags), then run on every message the emulator and the controllers
produce in an in-process run (encoded exactly as the processes encode them; torque-commanded,
velocity-commanded and mixed teams) and on the ``start`` and ``stop`` messages the launcher builds.
The page's tables must also be the ones :mod:`formation.net.wire_schema` generates, and its torque
model, wheel order and initial-pose statements are checked numerically against the emulator's physics.
"""

from __future__ import annotations

import math
import re
import tomllib
from dataclasses import dataclass, fields
from pathlib import Path

import msgpack
import numpy as np
import pytest

from formation.messages import WheelCommand
from formation.net import wire, wire_checks, wire_schema
from formation.robot import RobotParams, torques_for_acceleration
from formation.scenario import dump_toml, load, parse
from formation.schedule import Schedule
from formation.team import FollowerCore, LeaderCore, PlantCore
from formation.tools.launcher.safety import start_fields, stop_fields

PAGE = Path(__file__).resolve().parents[3] / "docs" / "wire-contract.md"
MARKER = re.compile(r"^<!-- table: (\w+) -->$")


def page_tables() -> dict[str, list[str]]:
    """Marker name -> the table lines right after it, as the page has them."""
    lines = PAGE.read_text().splitlines()
    out: dict[str, list[str]] = {}
    for i, line in enumerate(lines):
        m = MARKER.match(line.strip())
        if m:
            assert m.group(1) not in out, f"table {m.group(1)} twice on the page"
            j = i + 1
            while j < len(lines) and lines[j].startswith("|"):
                j += 1
            out[m.group(1)] = lines[i + 1 : j]
    return out


def cells(row: str) -> list[str]:
    return [c.strip() for c in re.split(r"(?<!\\)\|", row.strip())[1:-1]]


def number(text: str) -> float:
    """A bound as the page writes it: 1e6, -100, 2^53, 2^31-1, -2^31, 2^63-1."""
    m = re.fullmatch(r"(-?)2\^(\d+)(-1)?", text)
    if m:
        value = 2 ** int(m.group(2)) - (1 if m.group(3) else 0)
        return -value if m.group(1) else value
    return float(text)


@dataclass
class DocField:
    name: str
    kind: str  # int, float, str, strs, map, vec
    size: int
    unit: str
    ranges: list[tuple[float, float]]  # one per element (vec) or one; empty: none
    choices: list[str]
    need: str  # yes, v2, no, torque mode, velocity mode


def parse_field_table(rows: list[str]) -> dict[str, DocField]:
    assert cells(rows[0]) == ["field", "type", "unit", "range", "required", "meaning"], rows[0]
    out = {}
    for row in rows[2:]:
        name, type_text, unit, range_text, need, _meaning = cells(row)
        name = name.strip("`")
        m = re.fullmatch(r"\[(\d+) floats\]", type_text)
        kind, size = ("vec", int(m.group(1))) if m else ({"[str]": "strs"}.get(type_text, type_text), 0)
        assert kind in ("int", "float", "str", "strs", "map", "vec"), type_text
        choices = re.findall(r"`([^`]+)`", range_text) if "`" in range_text else []
        ranges = []
        if range_text and not choices:
            for part in range_text.split(";"):
                lo, hi = part.strip().split("..")
                ranges.append((number(lo), number(hi)))
        if kind == "vec" and len(ranges) == 1:
            ranges = ranges * size
        out[name] = DocField(name, kind, size, unit, ranges, choices, need)
    return out


def doc_schema() -> tuple[dict[str, DocField], dict[str, dict[str, DocField]], list[list[str]]]:
    tables = page_tables()
    envelope = parse_field_table(tables["envelope"])
    messages = {t: parse_field_table(tables[t]) for t in wire_schema.MESSAGES}
    keys = [cells(r) for r in tables["keys"][2:]]
    return envelope, messages, keys


def doc_problems(body: dict, envelope: dict[str, DocField], messages: dict[str, dict[str, DocField]]) -> list[str]:
    """What a bridge writer's checker, written from the page's tables, finds wrong with ``body``."""
    problems = []

    def check(f: DocField, value) -> None:
        if f.kind == "int":
            ok = isinstance(value, int) and not isinstance(value, bool)
            values = [value]
        elif f.kind == "float":
            ok = isinstance(value, (int, float)) and not isinstance(value, bool)
            values = [value]
        elif f.kind == "vec":
            ok = isinstance(value, list) and len(value) == f.size and all(isinstance(x, float) for x in value)
            values = value if ok else []
        else:
            ok = {"str": str, "strs": list, "map": dict}[f.kind] is type(value)
            values = []
        if not ok:
            problems.append(f"{f.name}: {value!r} is not {f.kind}")
            return
        for x, (lo, hi) in zip(values, f.ranges):
            if not (math.isfinite(x) and lo <= x <= hi):
                problems.append(f"{f.name}: {x!r} outside {lo}..{hi}")
        if f.choices and value not in f.choices:
            problems.append(f"{f.name}: {value!r} not one of {f.choices}")

    for f in envelope.values():
        if f.name not in body:
            problems.append(f"missing envelope {f.name}")
        else:
            check(f, body[f.name])
    table = messages.get(body.get("type"), {})
    for f in table.values():
        needed = f.need == "yes" or (f.need == "v2" and body.get("v") == 2) or f.need == f"{body.get('mode')} mode"
        if f.name in body:
            if f.need.endswith(" mode") and not needed:
                continue
            check(f, body[f.name])
        elif needed:
            problems.append(f"missing {f.name}")
    return problems


# ---------------------------------------------------------------- the page and the code


def test_the_pages_tables_are_the_schemas():
    tables = page_tables()
    generated = wire_schema.markdown_tables()
    assert set(tables) == set(generated)
    for name, table in generated.items():
        assert "\n".join(tables[name]) == table, f"docs/wire-contract.md table {name!r}: regenerate it"


def test_the_parsed_tables_mean_what_the_schema_means():
    envelope, messages, keys = doc_schema()
    for msg_type, schema_fields in [("envelope", wire_schema.ENVELOPE), *wire_schema.MESSAGES.items()]:
        doc = envelope if msg_type == "envelope" else messages[msg_type]
        assert list(doc) == [f.name for f in schema_fields], msg_type
        for f in schema_fields:
            d = doc[f.name]
            assert (d.kind, d.size, d.unit) == (f.kind, f.size, f.unit), (msg_type, f.name)
            assert d.choices == list(f.choices), (msg_type, f.name)
            if f.kind == "vec":
                assert d.ranges == list(f.element_ranges()), (msg_type, f.name)
            elif f.lo is not None and not f.choices:
                assert d.ranges == [(f.lo, f.hi)], (msg_type, f.name)
            need = {"torque": "torque mode", "velocity": "velocity mode"}.get(f.need, f.need)
            assert d.need == need, (msg_type, f.name)
    assert [(k[0].strip("`"), k[1]) for k in keys] == [(k.key, k.type) for k in wire_schema.KEYS]


def test_the_page_lists_every_rejection_reason():
    rows = [cells(r)[0].strip("`") for r in page_tables()["reasons"][2:]]
    assert rows == [r.value for r in wire.Reason]


def test_the_pages_version_and_the_codes():
    text = PAGE.read_text()
    assert text.startswith(f"# Wire contract, schema version {wire.SCHEMA_VERSION}\n")
    assert wire.KNOWN_VERSIONS == (1, 2) and wire.SENT_VERSION == wire.SCHEMA_VERSION
    assert f"sends `v = {wire.SENT_VERSION}`\n(`SENT_VERSION` in `formation/net/wire.py`)" in text


# ---------------------------------------------------------------- what the team sends


def _team_messages(scenario, seconds: float) -> list[tuple[str, bytes]]:
    """(key suffix, payload) of every sensor, cmd, share, clock and diag message an in-process run
    produces, encoded as the emulator and the controllers encode them (formation.net.wire's fields
    helpers, the bus's envelope). The run follows the reference simulation's loop."""
    s = scenario
    plant, leader = PlantCore(s), LeaderCore(s)
    followers = {f.id: FollowerCore(s, f.id) for f in s.followers}
    listeners = {r: s.graph.listeners(r) for r in s.robot_ids}
    role = {s.leader.id: "leader", **{r: f"agent/{r}" for r in followers}}
    seq: dict[str, int] = {}
    out: list[tuple[str, bytes]] = []

    def send(key: str, msg_type: str, sender: str, fields: dict) -> None:
        seq[key] = seq.get(key, 0) + 1
        out.append((key, wire.encode(msg_type, sender, seq[key], fields)))

    sched = Schedule.of(s)
    for inst in sched.instants():
        if inst.step > seconds * s.rates.physics_hz:
            break
        plant.advance(inst.step - plant.step)
        if inst.sensor:
            for r in s.robot_ids:
                sample = plant.sample(r)
                send(f"robot/{r}/sensor", "sensor", "plant", wire.sensor_fields(sample))
                (leader if r == s.leader.id else followers[r]).receive_sensor(sample)
        if inst.control:
            send("clock", "clock", "plant", {"step": plant.step, "t_s": plant.t_s})
            outs = [leader.step(inst.step), *(f.step(inst.step) for f in followers.values())]
            for o in outs:
                r = o.command.robot
                plant.receive_command(o.command)
                send(f"robot/{r}/cmd", "cmd", role[r], wire.command_fields(o.command, o.u))
                send(f"robot/{r}/share", "share", role[r], wire.share_fields(o.share, getattr(o, "rho", None)))
            if sched.share_delivered(inst.tick):
                for o in outs:
                    for i in listeners[o.share.robot]:
                        followers[i].receive_share(o.share)
    send("diag/plant", "diag", "plant", {"role": "plant", "body": plant.diagnostics()})
    return out


def _launcher_messages(s) -> list[tuple[str, bytes]]:
    """(key suffix, payload) of the ``start`` and ``stop`` messages the launcher builds for ``s``
    (``formation run``'s version 2 start, ``formation start``'s version 1 start without a scenario,
    and every stop reason it sends)."""
    roles = ["plant", "leader", *(f"agent/{f.id}" for f in s.followers), "plant/3-4", "monitor"]
    out = [
        ("ctl/start", wire.encode("start", "launcher", 1, start_fields(1.7e9, "wall", roles, s))),
        ("ctl/start", wire.encode("start", "launcher", 1, start_fields(1.7e9, "lockstep", roles, None), version=1)),
    ]
    for i, reason in enumerate(["end", "interrupted", "robot 3 diverged at t = 2.1 s\nits last command ..."]):
        out.append(("ctl/stop", wire.encode("stop", "launcher", i + 1, stop_fields(reason))))
    return out


def _team(name: str, controller: str, torque_robots: tuple[int, ...] = ()):
    data = {**tomllib.loads(dump_toml(load(name))), "controller": controller}
    for f in data.get("followers", []):
        if f["id"] in torque_robots:
            f["command"] = "torque"
    return parse(data, name)


@pytest.mark.parametrize(
    "team, controller, torque_robots, modes",
    [
        ("paper", "adfoftsmc", (), {"torque"}),
        ("paper", "soca", (), {"torque"}),
        ("paper", "dsmc", (), {"torque"}),
        ("turtlebot3", "adfoftsmc", (), {"velocity"}),
        ("turtlebot3", "soca", (), {"velocity"}),
        ("turtlebot3", "dsmc", (), {"velocity"}),
        ("turtlebot3", "adfoftsmc-paper", (3,), {"torque", "velocity"}),
    ],
)
def test_what_the_team_and_the_launcher_send_passes_the_pages_check(team, controller, torque_robots, modes):
    envelope, messages, keys = doc_schema()
    key_types = {k[0].strip("`"): k[1] for k in keys}
    s = _team(team, controller, torque_robots)
    sent = _team_messages(s, seconds=0.3) + _launcher_messages(s)
    seen, seen_modes, start_versions = set(), set(), set()
    for key, payload in sent:
        body = msgpack.unpackb(payload, raw=False)  # a bridge reads the map with any msgpack library
        pattern = re.sub(r"robot/-?\d+/", "robot/<id>/", key).replace("diag/plant", "diag/<role>")
        assert key_types[pattern] == body["type"], key
        assert doc_problems(body, envelope, messages) == [], (key, body)
        assert wire_checks.key_owner_ok(key, body["sender"], s.leader.id), key
        wire_checks.check_robot(key, body)
        if body["type"] in ("sensor", "cmd", "clock", "share"):
            wire_checks.check_stamp(body["type"], body, s.rates.physics_hz, s.rates.control_hz)
        assert wire.decode(payload, body["type"])[1] == wire.decode_reference(payload, body["type"])[1]
        seen.add(body["type"])
        if body["type"] == "cmd":
            seen_modes.add(body["mode"])
            assert ("v_mps" in body) == (body["mode"] == "velocity"), body
        if body["type"] == "start":
            start_versions.add(body["v"])
    assert seen == {"sensor", "cmd", "share", "clock", "diag", "start", "stop"}
    assert seen_modes == modes
    assert start_versions == {1, 2}


def test_the_pages_check_sees_a_velocity_command_without_its_set_points():
    envelope, messages, _ = doc_schema()
    fields = {"robot": 3, "step": 10, "t_s": 0.01, "tau": [0.0, 0.0], "mode": "velocity"}
    body = msgpack.unpackb(wire.encode("cmd", "agent/3", 1, {**fields, "v_mps": 0.1, "omega_radps": 0.5}))
    assert doc_problems(body, envelope, messages) == []
    del body["omega_radps"]
    assert doc_problems(body, envelope, messages) == ["missing omega_radps"]


def test_the_pages_check_sees_a_version_2_start_without_its_duration():
    envelope, messages, _ = doc_schema()
    body = msgpack.unpackb(wire.encode("start", "launcher", 1, start_fields(1.7e9, "wall", ["plant"], load("paper"))))
    assert doc_problems(body, envelope, messages) == []
    del body["duration_s"]
    assert doc_problems(body, envelope, messages) == ["missing duration_s"]


def test_the_pages_check_catches_what_the_decoder_rejects():
    envelope, messages, _ = doc_schema()
    body = msgpack.unpackb(wire.encode("sensor", "plant", 1, {"robot": 1, "step": 5, "t_s": 0.005, "state": [0.0] * 5}))
    assert doc_problems(body, envelope, messages) == []
    for bad in ({"state": [1e299, 0.0, 0.0, 0.0, 0.0]}, {"step": -1}, {"state": [0.0] * 4}, {"t_s": "x"}):
        assert doc_problems({**body, **bad}, envelope, messages), bad
        with pytest.raises(wire.WireError):
            wire.decode(msgpack.packb({**body, **bad}), "sensor")


# ---------------------------------------------------------------- the torque model, wheel order, initial pose


def _quiet_scenario(theta: float):
    """The paper's scenario without disturbance, the leader starting at heading ``theta``."""
    data = tomllib.loads(dump_toml(load("paper")))
    data["robot"]["disturbance_bound"] = 0.0
    data["leader"]["initial_pose"] = [0.25, 0.1, theta]
    return parse(data, "quiet")


def _page_params() -> dict[str, str]:
    """Symbol -> parameter key, as the torque-model section names them (`head_offset_m` = d, ...)."""
    text = PAGE.read_text()
    section = text[text.index("## The torque model") : text.index("## Time stamps")]
    return {sym: key for key, sym in re.findall(r"`(\w+)` = (\w)\b", section)}


def test_the_page_names_real_parameters():
    params = _page_params()
    assert set(params) == {"d", "R", "r", "m", "I"}
    assert set(params.values()) <= {f.name for f in fields(RobotParams)}


def _page_model(state: np.ndarray, tau: np.ndarray, p: RobotParams) -> tuple[float, float, np.ndarray]:
    """v', omega' and the head acceleration u, by the page's formulas (tau[0] right, tau[1] left)."""
    d, big_r, r, m, inertia = p.head_offset_m, p.half_width_m, p.wheel_radius_m, p.mass_kg, p.inertia_kgm2
    tau_r, tau_l = tau
    v_dot = (tau_r + tau_l) / (r * m)
    w_dot = big_r * (tau_r - tau_l) / (r * (inertia - m * d * d))
    c, s, v, w = math.cos(state[2]), math.sin(state[2]), state[3], state[4]
    u = np.array(
        [
            c * v_dot - d * s * w_dot - v * w * s - d * w * w * c,
            s * v_dot + d * c * w_dot + v * w * c - d * w * w * s,
        ]
    )
    return v_dot, w_dot, u


@pytest.mark.parametrize("tau", [(0.002, 0.0), (0.0, 0.002), (0.001, -0.0015), (-0.003, 0.001)])
def test_the_emulator_accelerates_as_the_page_says(tau):
    s = _quiet_scenario(theta=0.7)
    r = s.leader.id
    p = s.params(r)
    plant = PlantCore(s)
    k = plant.robots.index(r)
    before = plant.states[k].copy()
    plant.receive_command(WheelCommand(r, 0, 0.0, np.array(tau)))
    plant.advance(1)
    h = 1.0 / s.rates.physics_hz
    v_dot, w_dot, _ = _page_model(before, np.array(tau), p)
    # from rest, with torques held, v and omega grow linearly: one RK4 step gives them exactly
    assert plant.states[k, 3] == pytest.approx(v_dot * h, rel=1e-12)
    assert plant.states[k, 4] == pytest.approx(w_dot * h, rel=1e-12)


def test_a_larger_tau0_turns_the_robot_counter_clockwise_so_index_0_is_the_right_wheel():
    # REP 103: z up, yaw counter-clockwise positive. A differential-drive robot whose right wheel
    # pushes harder than its left turns to its left, i.e. counter-clockwise.
    s = _quiet_scenario(theta=0.0)
    r = s.leader.id
    for tau, turn in [((0.002, 0.001), +1), ((0.001, 0.002), -1)]:
        plant = PlantCore(s)
        k = plant.robots.index(r)
        plant.receive_command(WheelCommand(r, 0, 0.0, np.array(tau)))
        plant.advance(50)
        assert math.copysign(1.0, plant.states[k, 2]) == turn and plant.states[k, 4] * turn > 0
        assert (plant.states[k, 1] - s.initial_pose(r)[1]) * turn > 0  # the head point swings to that side


def test_the_page_inverts_the_agents_torques():
    # the agents compute tau for a head acceleration; the page's forward model must give it back
    rng = np.random.default_rng(7)
    p = RobotParams()
    for _ in range(200):
        state = np.array([0.0, 0.0, rng.uniform(-4, 4), rng.uniform(-1, 1), rng.uniform(-3, 3)])
        u = rng.uniform(-5, 5, size=2)
        tau = torques_for_acceleration(state, u, p)
        assert _page_model(state, tau, p)[2] == pytest.approx(u, abs=1e-9)


def test_initial_pose_is_the_head_point():
    # spinning in place (tau_R = -tau_L) keeps the axle centre still; the head point circles it at d.
    theta0 = 0.7
    s = _quiet_scenario(theta=theta0)
    r = s.leader.id
    d = s.params(r).head_offset_m
    plant = PlantCore(s)
    k = plant.robots.index(r)
    x0, y0, _ = s.initial_pose(r)
    assert list(plant.states[k, :3]) == [x0, y0, theta0]
    axle = np.array([x0 - d * math.cos(theta0), y0 - d * math.sin(theta0)])
    for _ in range(8):  # commanded every 50 ms: the watchdog (which would brake it) never trips
        plant.receive_command(WheelCommand(r, plant.step, plant.t_s, np.array([0.001, -0.001])))
        plant.advance(50)
    x, y, th = plant.states[k, :3]
    assert abs(th - theta0) > 0.5  # it did turn
    assert np.array([x - d * math.cos(th), y - d * math.sin(th)]) == pytest.approx(axle, abs=1e-12)
