"""The built-in TurtleBot3 team: every law converges within the robots' limits in velocity mode, the
paper-literal law converges too but rides its yaw-acceleration limit, and a lockstep run of the
processes (velocity commands over the wire, or a mixed team of torque and velocity robots) equals the
in-process simulation to the bit."""

from __future__ import annotations

import dataclasses
import math
import tomllib

import numpy as np
import pytest

from formation import scenario as scenario_mod
from formation.hardware_report import verdict
from formation.simulation import simulate
from formation.tools.launcher.launcher import Launcher
from tests.procs import Reaper, fresh_namespace, processes_of, read_json


@pytest.fixture(scope="module")
def runs():
    s = scenario_mod.load("turtlebot3")
    return {law: simulate(s.with_overrides(controller=law)) for law in ("soca", "dsmc", "adfoftsmc", "adfoftsmc-paper")}


@pytest.mark.parametrize("law", ["soca", "dsmc", "adfoftsmc"])
def test_every_law_converges_within_the_limits(law, runs):
    rec = runs[law]
    m = rec.metrics()
    assert m["final_E"] < 0.02 * rec.E[0]  # from 3.4 m to a few centimetres
    assert m["settling_time_s"] is not None and m["settling_time_s"] < 15.0
    hw = m["hardware"]
    assert hw["limits_declared"] and hw["within_limits"], verdict(hw)
    assert hw["rates_achieved_hz"]["control"] == pytest.approx(50.0)
    assert verdict(hw).startswith("would this run on hardware? yes")


def test_the_paper_literal_law_converges_but_rides_its_limits(runs):
    m = runs["adfoftsmc-paper"].metrics()
    hw = m["hardware"]
    assert hw["within_limits"]  # the agent keeps it there...
    assert m["final_E"] < 0.05 * runs["adfoftsmc-paper"].E[0]
    # ...but it asks for tens of times the allowed yaw acceleration and sits at that limit most of the run
    assert hw["peak_demanded_yaw_accel_radps2"] > 30 * hw["allowed_yaw_accel_radps2"]
    assert min(t["yaw_accel"] for r, t in hw["time_at_limit_s"].items() if r != "6") > 0.5 * m["duration_s"]
    worst_other = max(runs[law].metrics()["indices"]["integral"]["ISE"] for law in ("soca", "dsmc", "adfoftsmc"))
    assert m["indices"]["integral"]["ISE"] > 2 * worst_other


def test_a_torque_commanded_turtlebot_is_reported_beyond_its_limits():
    """Torque mode enforces no speed or acceleration limit: the report says a real robot would refuse."""
    s = scenario_mod.load("turtlebot3").with_overrides(duration_s=4.0, controller="soca")
    s = dataclasses.replace(s, agent=dataclasses.replace(s.agent, command="torque"))
    hw = simulate(s).metrics()["hardware"]
    assert not hw["within_limits"]
    assert verdict(hw).startswith("would this run on hardware? no: robot ")
    assert hw["peak_demanded_yaw_accel_radps2"] > hw["allowed_yaw_accel_radps2"]


def _mixed(torque_robots: tuple[int, ...]):
    """The turtlebot3 team with ``torque_robots`` sending wheel torques, the others velocities."""
    data = tomllib.loads(scenario_mod.dump_toml(scenario_mod.load("turtlebot3").with_overrides(duration_s=2.0)))
    for f in data["followers"]:
        if f["id"] in torque_robots:
            f["command"] = "torque"
    return scenario_mod.parse(data, "turtlebot3-mixed")


@pytest.mark.network
@pytest.mark.parametrize("torque_robots", [(), (3, 5)], ids=["velocity", "mixed torque and velocity"])
def test_lockstep_velocity_commands_equal_the_simulation(tmp_path, torque_robots):
    s = _mixed(torque_robots)
    assert {r for r in s.robot_ids if s.command(r) == "torque"} == set(torque_robots)
    reaper = Reaper()
    ns = fresh_namespace("tb3")
    reaper.track_namespace(ns)
    launcher = Launcher(s, tmp_path, "lockstep", namespace=ns, echo=False)
    try:
        rc = launcher.run()
    finally:
        for c in launcher.children:
            if c.proc is not None and c.proc.poll() is None:
                c.proc.kill()
                c.proc.wait(5)
        reaper.cleanup()
    assert rc == 0, launcher.failure
    assert not processes_of(ns)
    ref = simulate(scenario_mod.load(tmp_path / "scenario.toml"))
    want, got = ref.metrics(), read_json(tmp_path / "metrics.json")
    for name, value in want["indices"]["paper"].items():
        assert math.isclose(got["indices"]["paper"][name], value, rel_tol=1e-9), name
    with np.load(tmp_path / "ground_truth.npz") as gt:
        np.testing.assert_array_equal(gt["states"], ref.states)  # to the bit
    assert got["hardware"]["commands"] == want["hardware"]["commands"]
    assert {r: c for r, c in got["hardware"]["commands"].items() if c == "torque"} == {
        str(r): "torque" for r in torque_robots
    }
    assert got["hardware"]["within_limits"] == want["hardware"]["within_limits"]
    assert got["hardware"]["time_at_limit_s"] == want["hardware"]["time_at_limit_s"]
    agents = [read_json(f) for f in (tmp_path / "diag").glob("agent-*.json")]
    assert agents and all(a.get("rejected") == {} for a in agents)
