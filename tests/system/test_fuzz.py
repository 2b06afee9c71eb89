"""100 000 random and mutated messages into a live lockstep team: nothing dies, nothing changes.

A fuzzer process (tests/system/fuzzer.py, ended by its pid) listens on a port of its own; every
process of a paper-100hz lockstep run connects to it. Once the run's first sample is out it puts
100 000 payloads, every one built to be invalid, round-robin on every robot key, ctl/start,
ctl/stop and three diag keys. The run must end ok with every process's exit code 0, its ground truth
bit-identical to ``simulate`` of its scenario (a clean lockstep run's), and the monitor, which
subscribes to every one of those keys, must have refused every payload it was sent."""

from __future__ import annotations

import json
import subprocess
import sys
import time

import numpy as np
import pytest

from formation import scenario as scenario_mod
from formation.simulation import simulate
from formation.tools.launcher.launcher import Launcher
from tests.procs import REPO, Reaper, free_port, fresh_namespace, kill_all, processes_of, read_json

pytestmark = pytest.mark.network

COUNT = 100_000
RATE = 25_000  # msg/s: the fuzz lasts about 4 s
DURATION_S = 15.0  # simulated; its lockstep run outlasts the fuzz by seconds on this machine (3 s at 10 s)


@pytest.fixture
def reaper():
    r = Reaper()
    try:
        yield r
    finally:
        r.cleanup()


def test_a_lockstep_team_under_100000_invalid_messages_runs_unchanged(tmp_path, reaper):
    s = scenario_mod.load("paper-100hz").with_overrides(duration_s=DURATION_S, seed=4, controller="dsmc")
    ns = fresh_namespace("fuzz")
    reaper.track_namespace(ns)
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    fuzzer = subprocess.Popen(
        [sys.executable, "-m", "tests.system.fuzzer", endpoint, ns, str(COUNT), str(RATE), "1"],
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        cwd=REPO,
        text=True,
    )
    fp = reaper.track(fuzzer.pid)
    try:
        extra = {role: ["--connect", endpoint] for role in ("plant", "leader", "agent", "monitor")}
        launcher = Launcher(s, tmp_path, "lockstep", namespace=ns, echo=False, extra_args=extra)
        try:
            rc = launcher.run()
        finally:
            for c in launcher.children:
                if c.proc is not None and c.proc.poll() is None:
                    c.proc.kill()
                    c.proc.wait(5)
        run_end_wall_s = time.time()
        out, _ = fuzzer.communicate(timeout=60)
    finally:
        kill_all([fp] if fp is not None else [])
    report = json.loads(out.strip().splitlines()[-1])
    assert "sent" in report, report
    assert rc == 0, launcher.failure
    assert all(c.proc.returncode == 0 for c in launcher.children), [
        (c.role, c.proc.returncode) for c in launcher.children
    ]
    assert not processes_of(ns)
    sent = sum(report["sent"].values())
    assert sent == COUNT
    late_s = report["done_wall_s"] - run_end_wall_s
    assert late_s < 0, f"the run ended {late_s:.1f} s before the fuzz did: lengthen DURATION_S"
    ref = simulate(scenario_mod.load(tmp_path / "scenario.toml"))
    with np.load(tmp_path / "ground_truth.npz") as gt:
        assert np.array_equal(gt["states"], ref.states), "the fuzz changed the trajectory"
        assert np.array_equal(gt["time"], ref.t)
    m = read_json(tmp_path / "metrics.json")
    assert m["run"]["exit"] == "ok" and m["monitor"]["complete"]
    refused = sum(m["monitor"]["rejected"].values())
    assert refused == sent, f"the monitor refused {refused} of {sent}: {m['monitor']['rejected']}"
    plant = read_json(tmp_path / "diag" / "plant.json")["rejected"]
    cmd_and_ctl = sum(n for k, n in report["sent"].items() if k.endswith("/cmd") or "/ctl/" in k)
    assert sum(plant.values()) == cmd_and_ctl, plant
    assert not reaper.survivors()
