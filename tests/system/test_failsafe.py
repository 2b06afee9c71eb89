"""Fail-safe robots and truthful failures: a killed launcher leaves nothing running and the robots
brake; a diverging law stops the run with exit 4, naming robot and time; a run stopped early is
never "ok"; bad input is one line; a second launcher in a namespace refuses to start."""

from __future__ import annotations

import dataclasses
import math
import signal
import socket
import time

import psutil
import pytest

from formation import scenario as scenario_mod
from formation.net import wire
from formation.net.bus import Bus, make_config
from formation.tools.cli.main import main as cli_main
from tests.procs import LauncherProcess, Reaper, alive, child_with, free_port, fresh_namespace, read_json

pytestmark = pytest.mark.network

START_TIMEOUT_S = 60.0


@pytest.fixture
def reaper():
    r = Reaper()
    try:
        yield r
    finally:
        r.cleanup()


def _write(tmp_path, s, name="s.toml"):
    path = tmp_path / name
    path.write_text(s.to_toml())
    return path


def _diverging(duration_s: float = 5.0):
    """SOCA with absurd gains and no torque limit: blows up within a few hundredths of a second."""
    s = scenario_mod.load("paper-100hz").with_overrides(controller="soca", duration_s=duration_s)
    p = dataclasses.replace(s.robot, max_torque_Nm=math.inf)
    return dataclasses.replace(
        s,
        gains={**s.gains, "soca": dataclasses.replace(s.gains["soca"], k_p=2000.0, k_v=1000.0)},
        robot=p,
        leader=dataclasses.replace(s.leader, params=p),
        followers=tuple(dataclasses.replace(f, params=p) for f in s.followers),
    )


def test_a_killed_launcher_leaves_no_process_and_the_robots_brake(tmp_path, reaper):
    ns = fresh_namespace("kill9")
    run = LauncherProcess(["--duration", "60", "--no-rerun"], tmp_path, ns, reaper)
    assert run.wait_for("[run] started", START_TIMEOUT_S), run.output
    kids = run.children()
    assert len(kids) >= 4
    time.sleep(1.0)
    run.proc.send_signal(signal.SIGKILL)  # no teardown, no stop message
    gone, left = psutil.wait_procs(kids, timeout=15.0)
    assert not alive(left), f"still running after the launcher died: {[p.pid for p in alive(left)]}"
    plant = read_json(tmp_path / "diag" / "plant.json")
    assert plant["launcher_lost"] in ("its liveliness token vanished", "its pipe closed")
    assert plant["halted"].startswith("the launcher is gone")
    assert plant["at_rest_s"] is not None and plant["at_rest_s"] - plant["halted_at_s"] < 2.0


def test_a_diverging_law_stops_the_run_with_its_exit_code_naming_robot_and_time(tmp_path, reaper):
    path = _write(tmp_path, _diverging())
    ns = fresh_namespace("diverge")
    out = tmp_path / "run"
    run = LauncherProcess(["--scenario", str(path), "--clock", "lockstep", "--no-rerun"], out, ns, reaper)
    rc = run.wait(120)
    text = run.output
    assert rc == 4, text
    assert "Traceback" not in text, text
    assert "diverged: robot " in text and " at t = " in text, text
    m = read_json(out / "metrics.json")
    assert m["run"]["exit"] == "diverged"
    d = m["run"]["diverged"]
    assert d["robot"] in (1, 2, 3, 4, 5, 6) and 0.0 <= d["t_s"] < 1.0
    assert "n/a" in text or "RMSE" in text  # the summary line is printed, null indices and all
    assert not reaper.survivors()


def test_a_stop_from_outside_ends_the_run_early_and_it_is_not_ok(tmp_path, reaper):
    port = free_port()
    ns = fresh_namespace("forged")
    run = LauncherProcess(["--duration", "30", "--no-rerun", "--port", str(port)], tmp_path, ns, reaper)
    assert run.wait_for("[run] started", START_TIMEOUT_S), run.output
    time.sleep(2.0)
    with Bus("intruder", ns, make_config([], [f"tcp/127.0.0.1:{port}"])) as bus:
        time.sleep(1.0)
        payload = wire.encode("stop", "launcher", 1, {"reason": "forged"})  # claims to be the launcher
        bus.session.put(bus.keys.stop, payload)
        time.sleep(0.5)
    rc = run.wait(60)
    assert rc == 1, run.output
    m = read_json(tmp_path / "metrics.json")
    assert m["run"]["exit"] == "failed"
    assert "ended early" in m["run"]["failure"]
    plant = read_json(tmp_path / "diag" / "plant.json")
    assert plant["sim_time_s"] < 29.0 and plant["halted"]


def test_a_second_launcher_in_the_same_namespace_refuses_to_start(tmp_path, reaper):
    port = free_port()
    ns = fresh_namespace("twice")
    # a launcher already in the namespace, on the same mesh (it connects to the new launcher's port)
    config = make_config([], [f"tcp/127.0.0.1:{port}"])
    # retry the connection every 100 ms (the default backs off to seconds): it must be in before start
    config.insert_json5("connect/retry", '{"period_init_ms": 100, "period_max_ms": 100, "period_increase_factor": 1}')
    with Bus("launcher", ns, config) as other:
        other.declare_alive()
        run = LauncherProcess(["--duration", "5", "--no-rerun", "--port", str(port)], tmp_path, ns, reaper)
        rc = run.wait(90)
    assert rc == 2, run.output
    last = run.output.strip().splitlines()[-1]  # the launcher's own error: one line
    assert last.startswith("formation run: ") and "already has a launcher" in last, run.output
    assert not any("Traceback" in x for x in run.output.splitlines() if x.startswith(("[run]", "formation")))
    time.sleep(1.0)
    assert not reaper.survivors()


def _one_line_error(capsys, argv: list[str], *fragments: str) -> None:
    assert cli_main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    assert "Traceback" not in err
    for f in fragments:
        assert f in err, err


def test_bad_run_options_are_one_line_errors(tmp_path, capsys):
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        _one_line_error(capsys, ["run", "--port", str(port), "--out", str(tmp_path / "a")], f"--port {port}")
    blocker = tmp_path / "file"
    blocker.write_text("")
    _one_line_error(capsys, ["run", "--out", str(blocker / "sub")], "--out", "cannot write")
    _one_line_error(capsys, ["run", "--lockstep-timeout", "0", "--out", str(tmp_path / "b")], "--lockstep-timeout")
    _one_line_error(capsys, ["run", "--lockstep-timeout", "-1", "--out", str(tmp_path / "b")], "--lockstep-timeout")


def test_bad_scenarios_are_one_line_errors(tmp_path, capsys):
    s = scenario_mod.load("paper-100hz")
    text = s.to_toml()
    fast = tmp_path / "fast.toml"
    fast.write_text(text.replace("physics_hz = 1000", "physics_hz = 1000000"))
    _one_line_error(capsys, ["scenario", "check", str(fast)], "physics_hz", "100000 Hz")
    twin = dataclasses.replace(
        s, followers=(dataclasses.replace(s.followers[0], initial_pose=s.followers[1].initial_pose), *s.followers[1:])
    )
    _one_line_error(capsys, ["scenario", "check", str(_write(tmp_path, twin, "twin.toml"))], "same position")
    inf = tmp_path / "inf.toml"
    inf.write_text(text.replace("offset_m = [-0.125, 0.2165]", "offset_m = [inf, 0.2165]", 1))
    _one_line_error(capsys, ["scenario", "check", str(inf)], "offset_m", "finite")
    assert cli_main(["run", "--scenario", str(inf), "--out", str(tmp_path / "c")]) == 2


def test_process_faults_are_refused_in_lockstep(tmp_path, capsys):
    s = scenario_mod.load("paper-100hz")
    text = s.to_toml() + '\n[[process_faults]]\nrole = "agent/3"\nat_s = 1.0\naction = "freeze"\n'
    path = tmp_path / "pf.toml"
    path.write_text(text)
    _one_line_error(
        capsys,
        ["run", "--scenario", str(path), "--clock", "lockstep", "--out", str(tmp_path / "o")],
        "process_faults need --clock wall",
    )


def test_an_agent_whose_law_output_blows_up_reports_it_within_a_control_period(tmp_path, reaper):
    """The torque limit keeps the robot finite; the law's u is beyond the wire's range at once. The
    agent stops the run (exit 4) instead of sending what every receiver would refuse (a 20 s stall)."""
    s = scenario_mod.load("paper-100hz").with_overrides(controller="soca", duration_s=5.0)
    s = dataclasses.replace(s, gains={**s.gains, "soca": dataclasses.replace(s.gains["soca"], k_p=1e7)})
    path = _write(tmp_path, s)
    out = tmp_path / "run"
    t0 = time.monotonic()
    run = LauncherProcess(
        ["--scenario", str(path), "--clock", "lockstep", "--no-rerun"], out, fresh_namespace("law"), reaper
    )
    rc = run.wait(120)
    assert rc == 4, run.output
    assert time.monotonic() - t0 < 40.0  # not a lockstep timeout (20 s) after a refused command
    m = read_json(out / "metrics.json")
    d = m["run"]["diverged"]
    assert m["run"]["exit"] == "diverged" and d["what"] == "law output"
    assert d["robot"] in (1, 2, 3, 4, 5) and d["t_s"] <= 0.05  # the first ticks with a path to the leader
    assert any(ev.get("kind") == "diverged" for ev in m["events"])
    plant = read_json(out / "diag" / "plant.json")
    assert plant["halted"]  # the plant braked the robots


def test_a_killed_monitor_leaves_a_recording_that_verifies(tmp_path, reaper):
    from formation.tools.viewer.verify import verify

    ns = fresh_namespace("killmon")
    run = LauncherProcess(["--duration", "14"], tmp_path, ns, reaper)
    assert run.wait_for("[run] started", START_TIMEOUT_S), run.output
    time.sleep(12.0)  # past the recorder's first flush of a file-only recording (10 s)
    monitor = child_with(ns, "monitor")
    assert monitor is not None
    monitor.send_signal(signal.SIGKILL)
    assert run.wait(90) == 1  # a run without its monitor is failed, not ok
    verify(tmp_path / "recording.rrd")  # raises when rerun rrd verify refuses it
    m = read_json(tmp_path / "metrics.json")
    assert m["run"]["recording"].startswith("repaired")
