"""The launcher's warning when a robot side sends wire contract version 1 messages."""

from __future__ import annotations

from formation.net import wire
from formation.tools.launcher.wire_versions import EVENT_KIND, RobotSideVersions, robot_of_sensor_key


def sample(robot: int, sender: str, version: int, step: int = 0) -> bytes:
    fields = {"robot": robot, "step": step, "t_s": step / 1000, "state": [0.0] * 5}
    return wire.encode("sensor", sender, step + 1, fields, sent_s=1.7e9, version=version)


def key(robot: int) -> str:
    return f"formation/ns/robot/{robot}/sensor"


def test_one_line_and_one_event_per_version_1_robot_side():
    lines: list[str] = []
    watch = RobotSideVersions((1, 2, 3, 4), lines.append)
    watch.on_sample(sample(1, "plant/1-2", 2), key(1))
    watch.on_sample(sample(3, "plant/3-4", 1, step=5), key(3))
    watch.on_sample(sample(4, "plant/3-4", 1, step=5), key(4))  # the same robot side: no second line
    watch.on_sample(sample(3, "plant/3-4", 1, step=6), key(3))
    assert not watch.done
    watch.on_sample(sample(2, "plant/1-2", 2), key(2))
    assert watch.done
    assert len(lines) == 1 and lines[0].startswith("WARNING: plant/3-4 sends wire contract version 1")
    assert [(e["kind"], e["role"], e["robot"], e["version"], e["t_s"]) for e in watch.events] == [
        (EVENT_KIND, "plant/3-4", 3, 1, 0.005)
    ]
    assert watch.versions == {"plant/1-2": 2, "plant/3-4": 1}


def test_a_version_2_team_gives_no_warning():
    lines: list[str] = []
    watch = RobotSideVersions((1, 2), lines.append)
    for r in (1, 2):
        watch.on_sample(sample(r, "plant", wire.SENT_VERSION), key(r))
    assert watch.done and not lines and not watch.events


def test_garbage_and_forged_senders_neither_warn_nor_count_as_seen():
    lines: list[str] = []
    watch = RobotSideVersions((3,), lines.append)
    watch.on_sample(b"\x00garbage", key(3))
    watch.on_sample(sample(3, "agent/3", 1), key(3))  # not the key's owner
    watch.on_sample(sample(4, "plant", 1), key(3))  # another robot's sample on robot 3's key
    assert not lines and not watch.done
    assert robot_of_sensor_key("formation/ns/robot/x/sensor") is None
    assert robot_of_sensor_key("formation/ns/robot/3/cmd") is None


def test_the_processes_send_version_2():
    assert wire.SENT_VERSION == wire.SCHEMA_VERSION == 2
    env, _ = wire.decode(wire.encode("stop", "launcher", 1, {"reason": "end"}))
    assert env.version == 2
