"""Admission: what a receiver refuses (owner, robot, stamps, schedule, start), and how it counts it."""

from __future__ import annotations

import logging
import threading
import time

import pytest

from formation import scenario as scenario_mod
from formation.net import wire
from formation.net.admission import Admission, Rejections, plants_cover
from formation.net.bus import Bus, make_config
from formation.net.ports import free_port
from formation.net.wire import Envelope, WireError

NS = "formation/t"
NOW = 1_700_000_000.0


@pytest.fixture(scope="module")
def s():
    return scenario_mod.load("paper-100hz").with_overrides(duration_s=5.0)  # 1000 Hz physics, 100 Hz control


def env(msg_type: str, sender: str) -> Envelope:
    return Envelope(msg_type, sender, 1, NOW)


def cmd(robot: int, step: int) -> dict:
    return {"robot": robot, "step": step, "t_s": step / 1000, "mode": "torque", "tau": [0.0, 0.0]}


def sensor(robot: int, step: int) -> dict:
    return {"robot": robot, "step": step, "t_s": step / 1000, "state": [0.0] * 5}


def share(robot: int, step: int) -> dict:
    z = [0.0, 0.0]
    return {"robot": robot, "step": step, "t_s": step / 1000, "z": z, "vel": z, "u": z, "S": z, "rho": z, "hops": 0}


def reason(adm: Admission, key: str, msg_type: str, sender: str, fields: dict) -> str | None:
    try:
        adm.check(f"{NS}/{key}", msg_type, env(msg_type, sender), fields)
    except WireError as exc:
        assert exc.sender == sender  # every refusal names who sent it
        return str(exc.reason)
    return None


def test_only_the_owner_of_a_key_may_put_on_it(s):
    plant = Admission(s, "wall", "plant", now=lambda: NOW)
    agent = Admission(s, "wall", "agent/1", now=lambda: NOW)
    leader = s.leader.id
    assert reason(plant, "robot/3/cmd", "cmd", "agent/3", cmd(3, 0)) is None
    assert reason(plant, "robot/3/cmd", "cmd", "agent/2", cmd(3, 0)) == "wrong_sender"
    assert reason(plant, "robot/3/cmd", "cmd", "leader", cmd(3, 0)) == "wrong_sender"
    assert reason(plant, f"robot/{leader}/cmd", "cmd", "leader", cmd(leader, 0)) is None
    assert reason(plant, f"robot/{leader}/cmd", "cmd", f"agent/{leader}", cmd(leader, 0)) == "wrong_sender"
    # a share claiming another sender, on the leader's key and on a follower's
    assert reason(agent, f"robot/{leader}/share", "share", "agent/2", share(leader, 0)) == "wrong_sender"
    assert reason(agent, "robot/2/share", "share", "agent/3", share(2, 0)) == "wrong_sender"
    assert reason(agent, "robot/1/sensor", "sensor", "plant", sensor(1, 0)) is None
    assert reason(agent, f"robot/{leader}/sensor", "sensor", "plant", sensor(leader, 0)) is None
    assert reason(agent, f"robot/{leader}/share", "share", "leader", share(leader, 0)) is None
    assert reason(agent, "robot/1/sensor", "sensor", "plant/1-2", sensor(1, 0)) is None
    assert reason(agent, "robot/1/sensor", "sensor", "plant/2", sensor(1, 0)) == "wrong_sender"
    assert reason(agent, "robot/1/sensor", "sensor", "agent/1", sensor(1, 0)) == "wrong_sender"
    assert reason(agent, "ctl/stop", "stop", "agent/2", {"reason": "x"}) == "wrong_sender"
    assert reason(agent, "ctl/stop", "stop", "launcher", {"reason": "x"}) is None
    assert reason(agent, "diag/agent/2", "diag", "agent/2", {"role": "agent/2", "body": {}}) is None
    assert reason(agent, "diag/agent/2", "diag", "agent/2", {"role": "agent/3", "body": {}}) == "wrong_sender"
    assert reason(agent, "diag/agent/2", "diag", "agent/3", {"role": "agent/3", "body": {}}) == "wrong_sender"


def test_the_robot_field_is_the_keys_and_a_robot_of_the_scenario(s):
    adm = Admission(s, "wall", "monitor", now=lambda: NOW)
    assert reason(adm, "robot/3/cmd", "cmd", "agent/3", cmd(2, 0)) == "wrong_robot"
    assert reason(adm, "robot/99/sensor", "sensor", "plant", sensor(99, 0)) == "wrong_robot"


def test_step_and_t_s_must_agree(s):
    adm = Admission(s, "wall", "plant", now=lambda: NOW)
    assert reason(adm, "robot/3/cmd", "cmd", "agent/3", {**cmd(3, 10), "t_s": 0.011}) == "bad_stamp"
    assert reason(adm, "robot/3/cmd", "cmd", "agent/3", {**cmd(3, 10), "t_s": 0.010}) is None
    adm = Admission(s, "wall", "agent/3", now=lambda: NOW)
    assert reason(adm, "robot/3/sensor", "sensor", "plant", {**sensor(3, 10), "t_s": 0.0109}) is None
    assert reason(adm, "robot/3/sensor", "sensor", "plant", {**sensor(3, 10), "t_s": 0.0111}) == "bad_stamp"


def test_lockstep_the_plant_accepts_no_command_beyond_its_step(s):
    adm = Admission(s, "lockstep", "plant")
    assert reason(adm, "robot/3/cmd", "cmd", "agent/3", cmd(3, 0)) is None
    assert reason(adm, "robot/3/cmd", "cmd", "agent/3", cmd(3, 10)) == "future_step"
    adm.known_step(10)
    assert reason(adm, "robot/3/cmd", "cmd", "agent/3", cmd(3, 10)) is None
    assert reason(adm, "robot/3/cmd", "cmd", "agent/3", cmd(3, 11)) == "future_step"
    adm.known_step(5)  # never backwards
    assert reason(adm, "robot/3/cmd", "cmd", "agent/3", cmd(3, 10)) is None


def test_lockstep_a_controller_accepts_one_control_period_past_its_tick(s):
    adm = Admission(s, "lockstep", "agent/1")
    # before its first tick only tick 0 can exist
    assert reason(adm, "robot/1/sensor", "sensor", "plant", sensor(1, 0)) is None
    assert reason(adm, "robot/1/sensor", "sensor", "plant", sensor(1, 10)) == "future_step"
    adm.known_step(0)  # about to send the command of tick 0: the plant's sample of tick 1 may come
    assert reason(adm, "robot/1/sensor", "sensor", "plant", sensor(1, 10)) is None
    assert reason(adm, "robot/2/share", "share", "agent/2", share(2, 10)) is None
    assert reason(adm, "robot/1/sensor", "sensor", "plant", sensor(1, 20)) == "future_step"
    assert reason(adm, "robot/1/sensor", "sensor", "plant", sensor(1, 10**9)) == "future_step"


def test_lockstep_the_monitor_admits_any_step_up_to_the_end_of_the_run(s):
    adm = Admission(s, "lockstep", "monitor")
    last = s.control_ticks * s.rates.steps(s.rates.control_hz)
    # messages on different keys may overtake each other by many ticks: only the end bounds them
    assert reason(adm, "robot/1/cmd", "cmd", "agent/1", cmd(1, 500)) is None
    assert reason(adm, "robot/1/sensor", "sensor", "plant", sensor(1, 20)) is None
    assert reason(adm, "robot/1/sensor", "sensor", "plant", sensor(1, last)) is None
    assert reason(adm, "robot/1/sensor", "sensor", "plant", sensor(1, last + 10)) == "future_step"


def test_wall_clock_one_control_period_of_tolerance_and_nothing_after_the_end(s):
    now = [NOW]
    adm = Admission(s, "wall", "agent/1", now=lambda: now[0])
    assert reason(adm, "robot/1/sensor", "sensor", "plant", sensor(1, 10)) is None  # not started yet
    assert reason(adm, "robot/1/sensor", "sensor", "plant", sensor(1, 11)) == "future_step"
    adm.started(NOW - 1.0)  # one second into the run: step 1000, plus 10 steps of clock tolerance
    assert reason(adm, "robot/1/sensor", "sensor", "plant", sensor(1, 1010)) is None
    assert reason(adm, "robot/1/sensor", "sensor", "plant", sensor(1, 1011)) == "future_step"
    now[0] = NOW + 3600.0  # long after the 5 s run: its last step is the newest
    assert reason(adm, "robot/1/sensor", "sensor", "plant", sensor(1, 5000)) is None
    assert reason(adm, "robot/1/sensor", "sensor", "plant", sensor(1, 5010)) == "future_step"


def test_a_start_must_list_every_role_and_a_t0_close_to_now(s):
    adm = Admission(s, "wall", "agent/1", now=lambda: NOW)
    roles = ["plant", "leader", *(f"agent/{f.id}" for f in s.followers), "monitor"]

    def start(**changes):
        return reason(
            adm, "ctl/start", "start", "launcher", {"t0_wall_s": NOW + 1, "clock": "wall", "roles": roles, **changes}
        )

    assert start() is None
    assert start(roles=[]) == "bad_start"
    assert start(roles=[r for r in roles if r != "agent/2"]) == "bad_start"
    assert start(roles=[r for r in roles if r != "plant"]) == "bad_start"
    assert start(t0_wall_s=NOW - 25.0) == "bad_start"
    assert start(t0_wall_s=NOW + 25.0) == "bad_start"
    split = [r for r in roles if r != "plant"] + ["plant/1-2", "plant/3-4-5-6"]
    assert start(roles=split) is None
    assert plants_cover(["plant/1-2"], (1, 2, 3)) == [3]
    assert reason(adm, "ctl/start", "start", "agent/1", {"t0_wall_s": NOW, "clock": "wall", "roles": roles}) == (
        "wrong_sender"
    )


def test_rejections_are_counted_per_reason_and_sender_and_logged_rate_limited(caplog):
    rej = Rejections("plant", period_s=3600.0)
    with caplog.at_level(logging.WARNING, logger="formation.net.admission"):
        for _ in range(100):
            rej.count("wrong_sender", "agent/2", "robot/3/cmd")
        rej.count("garbage", None, "x")
        rej.count("wrong_sender", "intruder", "robot/3/cmd")
    assert rej.reasons() == {"wrong_sender": 101, "garbage": 1}
    assert rej.senders() == {"agent/2": {"wrong_sender": 100}, "?": {"garbage": 1}, "intruder": {"wrong_sender": 1}}
    assert len(caplog.records) == 3  # the first of each (reason, sender), nothing more within the period
    rej.period_s = 0.0
    with caplog.at_level(logging.WARNING, logger="formation.net.admission"):
        rej.count("wrong_sender", "agent/2", "robot/3/cmd")
    assert "rejected 103 message(s) in the last" in caplog.records[-1].getMessage()
    assert "wrong_sender 102" in caplog.records[-1].getMessage()


def test_the_bus_refuses_by_size_and_first_byte_before_decoding_and_applies_admission(s):
    port = free_port()
    got = []
    with (
        Bus("plant", "t", make_config([f"tcp/127.0.0.1:{port}"], [])) as sub,
        Bus("agent/2", "t", make_config([], [f"tcp/127.0.0.1:{port}"])) as pub,
    ):
        sub.admission = Admission(s, "lockstep", "plant")
        sub.subscribe(sub.keys.cmd(3), "cmd", lambda e, f: got.append(f["step"]))
        seen = threading.Event()
        sub.watch_alive(lambda role, up: seen.set() if role == "agent/2" and up else None)
        pub.declare_alive()
        assert seen.wait(10.0)
        raw = pub.session.declare_publisher(pub.keys.cmd(3))
        for payload in (
            b"",
            b"\x93\x01\x02\x03",  # a msgpack array
            b"\x81" + b"\x00" * 5000,  # starts like a map, longer than any command
            wire.encode("cmd", "agent/2", 1, cmd(3, 0)),  # not agent 2's key
            wire.encode("cmd", "agent/3", 2, cmd(3, 10)),  # beyond the plant's step 0
            wire.encode("cmd", "agent/3", 3, cmd(3, 0)),  # the one valid command
        ):
            raw.put(payload)
        deadline = time.monotonic() + 10.0
        while sub.rejections.total() < 5 and time.monotonic() < deadline:
            time.sleep(0.02)
        time.sleep(0.1)
    assert got == [0]
    assert sub.rejected_by_sender() == {
        "?": {"garbage": 3},
        "agent/2": {"wrong_sender": 1},
        "agent/3": {"future_step": 1},
    }
