"""Process faults as experiments (wall clock): a killed agent restarted mid-run rejoins and the
formation recovers; a frozen one resumes; ``--restart agents`` restarts an agent that crashed. The
events are in metrics.json (and, through the launcher's diag, in the monitor's)."""

from __future__ import annotations

import signal
import time

import pytest

from formation import scenario as scenario_mod
from tests.procs import LauncherProcess, Reaper, child_with, fresh_namespace, read_json

pytestmark = pytest.mark.network

START_TIMEOUT_S = 60.0
RECOVERED_E = 0.5  # m: a 6 s run of paper-100hz ends near 0.1 m; a robot left braked keeps E above this


@pytest.fixture
def reaper():
    r = Reaper()
    try:
        yield r
    finally:
        r.cleanup()


def _with_faults(tmp_path, rows: str, duration_s: float = 6.0):
    s = scenario_mod.load("paper-100hz").with_overrides(duration_s=duration_s)
    path = tmp_path / "faults.toml"
    path.write_text(s.to_toml() + rows)
    assert scenario_mod.load(path).process_faults  # the table is read
    return path


def _kinds(m):
    return [ev.get("kind") for ev in m["events"]]


def test_an_agent_killed_and_restarted_rejoins_and_the_formation_recovers(tmp_path, reaper):
    path = _with_faults(
        tmp_path,
        '\n[[process_faults]]\nrole = "agent/3"\nat_s = 2.0\naction = "kill"\nduration_s = 1.0\nrestart = true\n',
    )
    out = tmp_path / "run"
    run = LauncherProcess(["--scenario", str(path), "--no-rerun"], out, fresh_namespace("pfkill"), reaper)
    rc = run.wait(120)
    assert rc == 0, run.output
    m = read_json(out / "metrics.json")
    assert m["run"]["exit"] == "ok"
    assert m["run"]["restarts"] == {"agent/3": 1}
    kinds = _kinds(m)
    assert "process_kill" in kinds and "process_restart" in kinds
    kill = next(ev for ev in m["events"] if ev.get("kind") == "process_kill")
    assert kill["robot"] == 3 and 1.8 < kill["t_s"] < 3.0
    assert m["realtime"]["watchdog_trips"]["3"] >= 1  # robot 3 was braked while its agent was down
    assert m["final_E"] < RECOVERED_E, m["final_E"]
    log = (out / "logs" / "agent-3.log").read_text()
    assert "rejoins the run" in log


def test_a_frozen_agent_resumes(tmp_path, reaper):
    path = _with_faults(
        tmp_path, '\n[[process_faults]]\nrole = "agent/2"\nat_s = 1.5\naction = "freeze"\nduration_s = 1.0\n'
    )
    out = tmp_path / "run"
    run = LauncherProcess(["--scenario", str(path), "--no-rerun"], out, fresh_namespace("pffreeze"), reaper)
    rc = run.wait(120)
    assert rc == 0, run.output
    m = read_json(out / "metrics.json")
    assert "process_freeze" in _kinds(m) and "process_resume" in _kinds(m)
    assert m["realtime"]["watchdog_trips"]["2"] >= 1  # 1 s without commands: the watchdog braked it
    assert m["final_E"] < RECOVERED_E, m["final_E"]


def test_the_restart_policy_restarts_a_crashed_agent(tmp_path, reaper):
    out = tmp_path / "run"
    ns = fresh_namespace("pfpolicy")
    run = LauncherProcess(["--duration", "6", "--no-rerun", "--restart", "agents"], out, ns, reaper)
    assert run.wait_for("[run] started", START_TIMEOUT_S), run.output
    time.sleep(2.5)
    agent = child_with(ns, "--robot", "4")
    assert agent is not None
    agent.send_signal(signal.SIGKILL)  # a crash, as far as the launcher knows
    rc = run.wait(120)
    assert rc == 0, run.output
    m = read_json(out / "metrics.json")
    assert m["run"]["exit"] == "ok" and m["run"]["restarts"] == {"agent/4": 1}
    assert "process_crash" in _kinds(m) and "process_restart" in _kinds(m)
    assert m["final_E"] < RECOVERED_E, m["final_E"]
