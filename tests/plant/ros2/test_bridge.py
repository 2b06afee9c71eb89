"""The ROS 2 bridge's team-side rules, without Zenoh: stamping, which samples go out, command handling,
the brake reasons and the latency matching (plant/ros2/bridge_logic.py, bridge_stats.py, bridge_options.py)."""

from __future__ import annotations

import math

import pytest

from formation.errors import BadInput
from formation.options import ProcessOptions
from formation.plant.ros2.bridge_logic import (
    APPLIED,
    OLDER,
    TORQUE_REFUSED,
    BrakeLatch,
    CommandHold,
    LatencyMatch,
    OdomWatch,
    SampleGate,
    stamp,
)
from formation.plant.ros2.bridge_options import Ros2BridgeOptions
from formation.plant.ros2.bridge_stats import RobotFigures, process_realtime

T0 = 1_700_000_000.0  # wall clock, epoch s: float64 keeps about 0.2 us here


def vel_cmd(step: int, v: float = 0.1, omega: float = 0.2, physics_hz: int = 500) -> dict:
    return {"robot": 3, "step": step, "t_s": step / physics_hz, "mode": "velocity", "v_mps": v, "omega_radps": omega}


def test_stamp_is_the_true_instant_and_the_floor_step():
    step, t_s = stamp(T0 + 0.0335, T0, 500)
    assert t_s == pytest.approx(0.0335, abs=1e-6)
    assert step == 16  # floor(0.0335 * 500) = floor(16.75): off the grid, in the step it falls in
    assert stamp(1000.35, 1000.0, 1000)[0] == 350  # an instant on the grid gets its own step despite rounding
    assert stamp(T0 - 0.001, T0, 500) is None  # measured before the start: not a sample of the run
    assert stamp(math.nan, T0, 500) is None


def test_sample_gate_thins_to_the_sensor_rate_and_keeps_order():
    g = SampleGate(physics_hz=500, sensor_hz=50, end_step=500)  # a 1 s run, 20 ms sensor periods
    assert g.admit(T0 - 0.01, T0) is None
    assert g.admit(T0 + 0.005, T0) == (2, pytest.approx(0.005, abs=1e-6))
    assert g.admit(T0 + 0.012, T0) is None  # same 20 ms period: thinned
    assert g.admit(T0 + 0.004, T0) is None  # older than the last one sent
    assert g.admit(T0 + 0.021, T0)[0] == 10
    assert g.admit(T0 + 1.0, T0) is None  # at the end step: the run is over
    assert dict(g.counters) == {"before_start": 1, "thinned": 1, "not_newer": 1, "after_end": 1}
    # odometry slower than sensor_hz goes out as it comes: every 33 ms sample is in a new period
    slow = SampleGate(500, 50, 10_000)
    assert all(slow.admit(T0 + k / 30, T0) is not None for k in range(1, 60))


def test_command_hold_keeps_the_newest_refuses_torque_and_goes_stale():
    h = CommandHold(timeout_s=0.5)
    assert h.setpoint(T0 + 0.1, T0) is None  # nothing yet: brake
    assert h.offer(vel_cmd(50, 0.1, 0.2)) == APPLIED
    assert h.setpoint(T0 + 0.12, T0) == (0.1, 0.2)
    assert h.offer(vel_cmd(40, 0.9, 0.9)) == OLDER  # older than the newest applied: ignored
    assert h.offer({"robot": 3, "step": 60, "t_s": 0.12, "mode": "torque", "tau": [0.01, 0.0]}) == TORQUE_REFUSED
    assert h.setpoint(T0 + 0.3, T0) == (0.1, 0.2)
    assert h.setpoint(T0 + 0.61, T0) is None  # its tick (0.1 s) is more than 0.5 s ago: stale, brake
    assert h.setpoint(T0 + 0.7, T0) is None
    assert h.offer(vel_cmd(350, 0.05, 0.0)) == APPLIED
    assert h.setpoint(T0 + 0.71, T0) == (0.05, 0.0)
    assert dict(h.counters) == {"applied": 2, "older": 1, "torque_refused": 1, "watchdog_trips": 1}
    assert h.is_stale_on_arrival(vel_cmd(10), T0 + 0.6, T0)
    assert not h.is_stale_on_arrival(vel_cmd(200), T0 + 0.6, T0)


def test_odom_watch_reports_silence_once_and_the_return():
    w = OdomWatch(timeout_s=0.3, since_wall_s=T0)
    assert w.update(T0 + 0.2) is None
    assert w.update(T0 + 0.31) == "silent"  # a robot that never sent is silent too
    assert w.update(T0 + 0.5) is None and w.silent
    w.arrived(T0 + 0.6)
    assert w.update(T0 + 0.61) == "back"
    assert w.update(T0 + 0.95) == "silent"
    assert w.silences == 2


def test_brake_latch_keeps_the_first_reason_for_good():
    latch = BrakeLatch()
    assert not latch.tripped
    assert latch.trip("stop from launcher: end", T0 + 5)
    assert not latch.trip("end of run", T0 + 6)
    assert latch.reason == "stop from launcher: end" and latch.since_wall_s == T0 + 5


def test_latency_match_finds_the_sample_a_command_answers():
    m = LatencyMatch()
    m.published(16, measured_wall_s=T0 + 0.0335, published_wall_s=T0 + 0.034)
    m.published(33, measured_wall_s=T0 + 0.067, published_wall_s=T0 + 0.068)
    # tick 10 (step 10) runs on the first sample with step >= 10: the one of step 16
    assert m.answered(10, arrived_wall_s=T0 + 0.037) == (T0 + 0.0335, T0 + 0.034)
    # tick 20 answers step 33's sample; a command that arrived before that sample went out ran on its deadline
    assert m.answered(20, arrived_wall_s=T0 + 0.060) is None
    assert m.answered(20, arrived_wall_s=T0 + 0.070) == (T0 + 0.067, T0 + 0.068)
    assert m.answered(40, arrived_wall_s=T0 + 0.09) is None  # no sample for it yet


def test_figures_count_overruns_against_the_usual_gap_not_the_sensor_period():
    f = RobotFigures(sensor_hz=50)
    t = T0
    for _ in range(30):  # odometry at 30 Hz against a 50 Hz sensor rate: slower, but no overrun
        t += 1 / 30
        f.published(t - 0.001, t)
    assert f.overruns == 0
    f.published(t + 0.2, t + 0.2)  # a 200 ms gap
    assert f.overruns == 1
    f.answered(T0, T0 + 0.001, T0 + 0.004, T0 + 0.005)
    s = process_realtime({3: f, 4: RobotFigures(50)}, elapsed_s=1.2, watchdog_trips=2)
    assert s["samples_published"] == 31 and s["overruns"] == 1 and s["watchdog_trips"] == 2
    assert s["achieved_sensor_hz"] == 0.0  # the slowest robot's rate: robot 4 published nothing
    assert s["loop_latency_ms_p50"] == pytest.approx(3.0, abs=1e-3)
    assert s["odom_to_twist_ms_p50"] == pytest.approx(5.0, abs=1e-3)
    assert s["lateness_ms_p50"] == pytest.approx(1.0, abs=1e-3)


def test_options_role_namespaces_and_one_line_errors():
    o = Ros2BridgeOptions(ProcessOptions(), robots=(3, 4))
    assert o.role == "plant/3-4"
    assert o.namespace(3) == "/robot3"
    assert o.ros_connect == ("tcp/127.0.0.1:7447",)  # rmw_zenoh's router by default
    for kwargs, text in [
        ({"robots": ()}, "--robots"),
        ({"robots": (3,), "pose_source": "gps"}, "--pose-source 'gps'"),
        ({"robots": (3,), "twist": "fast"}, "--twist 'fast'"),
        ({"robots": (3,), "ros_domain": 300}, "--ros-domain 300"),
        ({"robots": (3, 4), "namespace_pattern": "robot"}, "share a namespace"),
        ({"robots": (3,), "namespace_pattern": "robot{nr}"}, "use {id}"),
        ({"robots": (3,), "odom_timeout_s": 0.0}, "--odom-timeout"),
    ]:
        with pytest.raises(BadInput, match=text.replace("{", r"\{").replace("}", r"\}").replace("(", r"\(")):
            Ros2BridgeOptions(ProcessOptions(), **kwargs)
    with pytest.raises(BadInput, match="wall clock only"):
        Ros2BridgeOptions(ProcessOptions(clock="lockstep"), robots=(3,))


def test_cli_refuses_bad_values_in_one_line(capsys):
    from formation.tools.cli.commands.ros2 import main

    assert main(["bridge", "ros2", "--robots", "3,x", "--namespace", "n"]) == 2
    assert main(["bridge", "ros2", "--robots", "3", "--ros-connect", "localhost:7447"]) == 2
    assert main(["bridge", "ros2", "--robots", "3", "--ros-domain", "999"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [
        "formation bridge ros2: --robots '3,x': expected comma-separated robot ids, e.g. 3,4",
        "formation bridge ros2: --ros-connect 'localhost:7447': expected a Zenoh endpoint such as tcp/127.0.0.1:7447",
        "formation bridge ros2: --ros-domain 999: expected 0..232",
    ]
