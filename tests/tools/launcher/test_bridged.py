"""Pre-flight of bridged robots: a ROS 2 bridge's robots must be velocity-commanded."""

from __future__ import annotations

import subprocess
import sys
import tomllib

import pytest

from formation.errors import BadInput
from formation.scenario import dump_toml, load, parse
from formation.tools.launcher.launcher import Launcher


def _turtlebot3(torque_robots: tuple[int, ...]):
    data = tomllib.loads(dump_toml(load("turtlebot3")))
    for f in data["followers"]:
        if f["id"] in torque_robots:
            f["command"] = "torque"
    return parse(data, "tb3-mixed.toml")


def test_a_velocity_team_behind_the_ros2_bridge_passes(tmp_path):
    la = Launcher(_turtlebot3(()), tmp_path, "wall", bridged=(3, 4), bridge_cmd="ros2")
    assert la.bridge_cmd == "ros2"


def test_a_torque_commanded_bridged_robot_is_refused_naming_it_and_the_fix(tmp_path):
    with pytest.raises(BadInput) as err:
        Launcher(_turtlebot3((4,)), tmp_path, "wall", bridged=(3, 4), bridge_cmd="ros2")
    text = str(err.value)
    assert "\n" not in text
    assert "robot 4 is torque-commanded in tb3-mixed.toml" in text and "robot 3" not in text
    assert '[agent] command = "velocity"' in text


def test_a_torque_commanded_emulated_robot_is_no_concern_of_the_bridge(tmp_path):
    # robot 5 sends torques to the emulator; only robots 3 and 4 are behind the bridge
    Launcher(_turtlebot3((5,)), tmp_path, "wall", bridged=(3, 4), bridge_cmd="ros2")


def test_a_hand_started_bridge_is_not_checked(tmp_path):
    # without --bridge-cmd the robot side may be any bridge (the template takes torques)
    Launcher(load("paper-100hz"), tmp_path, "wall", bridged=(3, 4))


def test_formation_run_refuses_a_torque_team_behind_the_ros2_bridge_in_one_line(tmp_path):
    p = subprocess.run(
        [sys.executable, "-m", "formation.tools.cli.main", "run", "--scenario", "paper-100hz", "--bridge", "3,4",
         "--bridge-cmd", "ros2", "--out", str(tmp_path / "run"), "--no-rerun"],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert p.returncode == 2, p.stderr
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1, p.stderr
    assert "robots 3, 4 are torque-commanded in paper-100hz" in lines[0] and 'command = "velocity"' in lines[0]
    assert "Traceback" not in p.stdout + p.stderr
