"""A bridge written from the wire contract alone (examples/bridge_template.py) drives the leader."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from formation import scenario as scenario_mod
from tests.procs import Reaper, formation_cmd, free_port, fresh_namespace

pytestmark = pytest.mark.network
BRIDGE = Path(__file__).resolve().parents[2] / "examples" / "bridge_template.py"


def test_the_template_bridge_takes_the_leaders_place(tmp_path):
    s = scenario_mod.load("paper-100hz").with_overrides(duration_s=5.0)
    ns, port = fresh_namespace("bridge"), free_port()
    reaper = Reaper()
    reaper.track_namespace(ns)
    run = bridge = None
    try:
        run = subprocess.Popen(
            [
                *formation_cmd(),
                "run",
                "--duration",
                "5",
                "--bridge",
                str(s.leader.id),
                "--port",
                str(port),
                "--namespace",
                ns,
                "--out",
                str(tmp_path),
                "--no-rerun",
            ],
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
        )
        reaper.track(run.pid)
        bridge = subprocess.Popen(
            [
                sys.executable,
                str(BRIDGE),
                "--robot",
                str(s.leader.id),
                "--namespace",
                ns,
                "--connect",
                f"tcp/127.0.0.1:{port}",
                "--duration",
                "5",
            ]
        )
        reaper.track(bridge.pid)
        out, _ = run.communicate(timeout=120)
        assert run.returncode == 0, out
        assert "waiting for plant/6 (started elsewhere)" in out
        assert bridge.wait(timeout=30) == 0
        m = json.loads((tmp_path / "metrics.json").read_text())
        assert m["samples"] == 500
        ts = np.load(tmp_path / "timeseries.npz")
        leader = list(ts["robot_ids"]).index(s.leader.id)
        # the bridged leader followed its reference (x = 0.25 + 0.25 t) to within a few centimetres
        assert abs(ts["states"][-1, leader, 0] - (0.25 + 0.25 * ts["time"][-1])) < 0.1
        assert m["final_E"] < 0.5 * ts["E"][0]
        # the emulator ran only the followers
        assert (tmp_path / "diag" / "plant-1-2-3-4-5.json").exists()
    finally:
        for p in (run, bridge):
            if p is not None and p.poll() is None:
                p.kill()
        reaper.cleanup()
        assert not reaper.survivors()
