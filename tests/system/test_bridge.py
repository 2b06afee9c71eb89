"""A bridge written from the wire contract alone (examples/bridge_template.py) drives the leader, or two
followers from one process (its diagnostics reach metrics.json over Zenoh); a run whose bridge never
comes says so in one line, without a traceback."""

from __future__ import annotations

import json
import re
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from formation import scenario as scenario_mod
from tests.procs import REPO, Reaper, formation_cmd, free_port, fresh_namespace

pytestmark = pytest.mark.network
BRIDGE = REPO / "examples" / "bridge_template.py"


def _run_with_template(tmp_path: Path, ids: str, duration_s: float = 5.0):
    """``formation run --bridge IDS`` and the template bridge for IDS; returns (launcher output, rc, bridge rc)."""
    ns, port = fresh_namespace("bridge"), free_port()
    reaper = Reaper()
    reaper.track_namespace(ns)
    run = bridge = None
    try:
        run = subprocess.Popen(
            [*formation_cmd(), "run", "--duration", str(duration_s), "--bridge", ids, "--port", str(port),
             "--namespace", ns, "--out", str(tmp_path), "--no-rerun"],
            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
        )  # fmt: skip
        reaper.track(run.pid)
        scenario_file = tmp_path / "scenario.toml"
        deadline = time.monotonic() + 30
        while not scenario_file.exists() and time.monotonic() < deadline:
            time.sleep(0.05)
        bridge = subprocess.Popen(
            [sys.executable, str(BRIDGE), "--robots", ids, "--scenario", str(scenario_file), "--namespace", ns,
             "--connect", f"tcp/127.0.0.1:{port}"],
            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
        )  # fmt: skip
        reaper.track(bridge.pid)
        out, _ = run.communicate(timeout=120)
        bridge_out, _ = bridge.communicate(timeout=30)
        return out, run.returncode, bridge.returncode, bridge_out
    finally:
        for p in (run, bridge):
            if p is not None and p.poll() is None:
                p.kill()
        reaper.cleanup()
        assert not reaper.survivors()


def test_the_template_bridge_takes_the_leaders_place(tmp_path):
    s = scenario_mod.load("paper-100hz")
    out, rc, bridge_rc, bridge_out = _run_with_template(tmp_path, str(s.leader.id))
    assert rc == 0, out
    assert "waiting for plant/6 (started elsewhere)" in out
    assert bridge_rc == 0, bridge_out
    assert "plant/6 braked and done" in bridge_out
    m = json.loads((tmp_path / "metrics.json").read_text())
    # every instant of the 5 s run, but for the last few a busy machine may end before the monitor
    # assembled them (the bridge's samples come through one more process)
    assert 490 <= m["samples"] <= 500, m["samples"]
    ts = np.load(tmp_path / "timeseries.npz")
    leader = list(ts["robot_ids"]).index(s.leader.id)
    # The bridged leader followed its reference (x = 0.25 + 0.25 t): to within a few centimetres, unless
    # its commands came late on a busy machine and the bridge's watchdog braked it (fail safe), which
    # costs it ground (up to 0.19 m seen here with two cores loaded)
    brakes = int(re.search(r"watchdog brakes: robot \d+ (\d+)", bridge_out).group(1))
    lag_m = abs(ts["states"][-1, leader, 0] - (0.25 + 0.25 * ts["time"][-1]))
    assert lag_m < (0.1 if brakes == 0 else 0.5), (lag_m, bridge_out)
    assert m["final_E"] < 0.5 * ts["E"][0]
    # the emulator ran only the followers
    assert (tmp_path / "diag" / "plant-1-2-3-4-5.json").exists()


def test_one_template_process_serves_robots_3_and_4(tmp_path):
    out, rc, bridge_rc, bridge_out = _run_with_template(tmp_path, "3,4", duration_s=8.0)
    assert rc == 0, out
    assert "waiting for plant/3-4 (started elsewhere)" in out
    assert bridge_rc == 0 and "plant/3-4 braked and done (end of run" in bridge_out, bridge_out
    m = json.loads((tmp_path / "metrics.json").read_text())
    ts = np.load(tmp_path / "timeseries.npz")
    assert m["final_E"] < 0.5 * ts["E"][0], (m["final_E"], ts["E"][0])
    assert (tmp_path / "diag" / "plant-1-2-5-6.json").exists()
    assert m["network"]["rejected"].get("agent-3", {}) == {}  # its samples passed every agent's checks
    # its minimal diag, collected over Zenoh by the launcher, is in the run directory and in metrics.json
    diag = json.loads((tmp_path / "diag" / "plant-3-4.json").read_text())
    assert diag["kind"] == "bridge-template" and diag["final"] and diag["collected_over"] == "zenoh"
    rates = m["hardware"]["rates_achieved_hz"]
    assert set(rates["sensor_by_robot"]) == {"1", "2", "3", "4", "5", "6"}
    for r in ("3", "4"):  # 100 Hz sensing from the stand-in robots (generous: a loaded machine is late)
        assert 50 < diag["robots"][r]["achieved_sensor_hz"] <= 101 and rates["sensor_by_robot"][r] > 50
    assert m["realtime"]["achieved_sensor_hz"] == min(rates["sensor_by_robot"].values())
    assert m["network"]["rejected"]["plant-3-4"] == {}


def test_a_forgotten_bridge_is_one_clear_line_and_no_traceback(tmp_path, monkeypatch, capsys):
    """``formation run --bridge 3,4`` with nothing started: the launcher says what to start, then fails
    in one line (the 60 s wait is shortened here)."""
    from formation import api
    from formation.errors import RunFailed
    from formation.tools.launcher import launcher as launcher_mod

    monkeypatch.setattr(launcher_mod, "READY_TIMEOUT_S", 10.0)
    s = scenario_mod.load("paper-100hz").with_overrides(duration_s=2.0)
    with pytest.raises(RunFailed) as exc:
        api.run(s, tmp_path, bridge=(3, 4), recording=None, echo=False, namespace=fresh_namespace("nobridge"))
    text = str(exc.value)
    assert "not ready after 10 s: " in text
    assert "plant/3-4 (no bridge declared it: start one, or give --bridge-cmd ros2)" in text
    assert "\n" not in text and "Traceback" not in text and "ValueError" not in text
    console = capsys.readouterr().out
    assert "start the bridge, e.g.: formation bridge ros2 --robots 3,4 --scenario" in console
    assert "Traceback" not in console
