"""Bridged robots in the launcher: a ROS 2 bridge's robots must be velocity-commanded (pre-flight); a
hand-started bridge's diagnostics, collected over Zenoh, fill metrics.json like a spawned one's."""

from __future__ import annotations

import json
import subprocess
import sys
import time
import tomllib

import pytest

from formation.errors import BadInput
from formation.scenario import dump_toml, load, parse
from formation.tools.launcher.bridged import ExternalDiag
from formation.tools.launcher.launcher import Child, Launcher
from formation.tools.launcher.merge import merge_results
from tests.fakes import FakeBus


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


# ---------------------------------------------------------------- a hand-started bridge's figures


def _bridge_diag(final: bool = False) -> dict:
    """What ``formation bridge ros2`` publishes on diag/plant/3-4 (the fields the merge reads)."""
    robots = {"3": {"samples_published": 380, "achieved_sensor_hz": 25.4},
              "4": {"samples_published": 390, "achieved_sensor_hz": 26.1}}  # fmt: skip
    body = {"role": "plant/3-4", "kind": "ros2-bridge", "robots": robots, "samples_published": 770,
            "achieved_sensor_hz": 25.4, "overruns": 0, "lateness_ms_p50": 2.0, "lateness_ms_p99": 9.0,
            "lateness_ms_max": 12.0, "loop_latency_ms_p50": 3.8, "loop_latency_ms_p99": 20.0,
            "loop_latency_ms_max": 31.0, "watchdog_trips": 0, "commands_stale": 0, "rejected": {}}  # fmt: skip
    return {**body, "final": True} if final else body


def _bridged_launcher(tmp_path):
    s = load("turtlebot3").with_overrides(duration_s=1.0)
    la = Launcher(s, tmp_path, "wall", bridged=(3, 4), echo=False)
    la.children = [Child(r, [], tmp_path / "logs" / f"{r}.log") for r in la.roles()]
    return la


def test_a_hand_started_bridges_diagnostics_over_zenoh_fill_realtime_and_the_sensor_rates(tmp_path):
    la = _bridged_launcher(tmp_path)
    assert la.external_roles() == ["plant/3-4"]
    bus = FakeBus()
    la.external_diag = ExternalDiag(bus, la.external_roles())
    expect, handler = bus.subscribed[bus.keys.diag("plant/3-4")]
    assert expect == "diag"
    handler(None, {"role": "plant/3-4", "body": _bridge_diag()})
    (tmp_path / "diag").mkdir()
    emulator = {"robots": [1, 2, 5, 6], "samples_published": 50, "achieved_sensor_hz": 49.8, "overruns": 0,
                "lateness_ms_p50": 0.5, "lateness_ms_p99": 1.0, "loop_latency_ms_p50": 2.0, "rejected": {}}  # fmt: skip
    (tmp_path / "diag" / "plant-1-2-5-6.json").write_text(json.dumps(emulator))
    hardware = {"limits_declared": True, "rates_achieved_hz": {"sensor": 50.0, "control": 48.0}}
    (tmp_path / "metrics.json").write_text(json.dumps({"hardware": hardware, "events": []}))
    merge_results(la, 1.0)
    m = json.loads((tmp_path / "metrics.json").read_text())
    rt = m["realtime"]
    assert rt["achieved_sensor_hz"] == 25.4  # the slowest robot side: the bridge
    assert rt["loop_latency_ms_p50"] == 3.8 and rt["lateness_ms_p99"] == 9.0
    rates = m["hardware"]["rates_achieved_hz"]
    assert rates["sensor"] == 25.4 and rates["sensor_recorded"] == 50.0 and rates["control"] == 48.0
    assert rates["sensor_by_robot"] == {"1": 49.8, "2": 49.8, "3": 25.4, "4": 26.1, "5": 49.8, "6": 49.8}
    saved = json.loads((tmp_path / "diag" / "plant-3-4.json").read_text())
    assert saved["collected_over"] == "zenoh" and saved["robots"]["3"]["achieved_sensor_hz"] == 25.4


def test_odd_diagnostics_from_the_bus_are_counted_and_never_written(tmp_path):
    la = _bridged_launcher(tmp_path)
    bus = FakeBus()
    la.external_diag = ext = ExternalDiag(bus, la.external_roles())
    on_diag = bus.subscribed[bus.keys.diag("plant/3-4")][1]
    on_diag(None, {"role": "plant/3-4", "body": {**_bridge_diag(), "achieved_sensor_hz": float("nan")}})
    on_diag(None, {"role": "plant/3-4", "body": [1, 2]})  # not an object
    on_diag(None, {"role": "plant/3-4", "body": {"blob": "x" * 2_000_000}})  # far too large
    assert ext.dropped == 3 and not ext.latest
    # a plausible body whose robot keys are not ids: those entries are left out of the rates
    odd = _bridge_diag()
    odd["robots"] = {**odd["robots"], "three": {"achieved_sensor_hz": 1.0}, "7": {"achieved_sensor_hz": 1e300}}
    on_diag(None, {"role": "plant/3-4", "body": odd})
    (tmp_path / "metrics.json").write_text(json.dumps({"hardware": {"rates_achieved_hz": {"sensor": 50.0}}}))
    merge_results(la, 1.0)
    m = json.loads((tmp_path / "metrics.json").read_text())
    assert m["run"]["external_diag_refused"] == 3
    assert set(m["hardware"]["rates_achieved_hz"]["sensor_by_robot"]) == {"3", "4"}


def test_a_bridges_own_file_in_the_run_directory_is_kept(tmp_path):
    la = _bridged_launcher(tmp_path)
    bus = FakeBus()
    la.external_diag = ExternalDiag(bus, la.external_roles())
    bus.subscribed[bus.keys.diag("plant/3-4")][1](None, {"role": "plant/3-4", "body": _bridge_diag()})
    (tmp_path / "diag").mkdir()
    own = {**_bridge_diag(final=True), "brake_reason": "end of run"}
    (tmp_path / "diag" / "plant-3-4.json").write_text(json.dumps(own))
    la.external_diag.write(tmp_path)
    assert json.loads((tmp_path / "diag" / "plant-3-4.json").read_text()) == own


def test_waiting_for_the_final_diagnostics_ends_when_the_bridge_is_gone_with_them():
    bus = FakeBus()
    watch: list = []
    bus.watch_alive = watch.append
    ext = ExternalDiag(bus, ["plant/3-4"])
    on_diag, on_alive = bus.subscribed[bus.keys.diag("plant/3-4")][1], watch[0]
    on_diag(None, {"role": "plant/3-4", "body": _bridge_diag()})
    on_diag(None, {"role": "plant/9", "body": {"final": True}})  # another role's body on this key: ignored
    t = time.monotonic()
    ext.wait_final(timeout_s=0.3)  # still running: waits the whole timeout
    assert time.monotonic() - t >= 0.3
    on_diag(None, {"role": "plant/3-4", "body": _bridge_diag(final=True)})
    on_alive("plant/3-4", False)
    t = time.monotonic()
    ext.wait_final(timeout_s=5.0)
    assert time.monotonic() - t < 1.0 and ext.latest["plant/3-4"]["final"]
