"""Processes started by hand (as on several hosts) and started with ``formation start``."""

from __future__ import annotations

import json
import subprocess

import numpy as np
import pytest

from formation import scenario as scenario_mod
from formation.simulation import simulate
from tests.procs import Reaper, formation_cmd, free_port, fresh_namespace

pytestmark = pytest.mark.network


def test_processes_started_by_hand_run_the_lockstep_team_exactly(tmp_path):
    ns = fresh_namespace("hand")
    port = free_port()
    reaper = Reaper()
    reaper.track_namespace(ns)
    common = ["--namespace", ns, "--clock", "lockstep", "--duration", "1", "--seed", "3"]
    connect = ["--connect", f"tcp/127.0.0.1:{port}"]
    s = scenario_mod.load("paper-100hz").with_overrides(duration_s=1.0, seed=3)
    procs = []
    try:
        procs.append(
            subprocess.Popen(
                [
                    *formation_cmd(),
                    "plant",
                    *common,
                    "--listen",
                    f"tcp/127.0.0.1:{port}",
                    "--out",
                    str(tmp_path),
                    "--ground-truth",
                    str(tmp_path / "gt.npz"),
                ]
            )
        )
        for f in s.followers:
            procs.append(subprocess.Popen([*formation_cmd(), "agent", "--robot", str(f.id), *common, *connect]))
        procs.append(subprocess.Popen([*formation_cmd(), "leader", *common, *connect]))
        procs.append(
            subprocess.Popen([*formation_cmd(), "monitor", *common, *connect, "--out", str(tmp_path), "--no-rerun"])
        )
        for p in procs:
            reaper.track(p.pid)
        roles = ",".join(["plant", "leader", *(f"agent/{f.id}" for f in s.followers), "monitor"])
        start = subprocess.run(
            [*formation_cmd(), "start", "--namespace", ns, "--clock", "lockstep", *connect, "--roles", roles],
            capture_output=True,
            text=True,
            timeout=90,
        )
        assert start.returncode == 0, start.stdout + start.stderr
        codes = [p.wait(timeout=90) for p in procs]
        assert codes == [0] * len(procs)
        m = json.loads((tmp_path / "metrics.json").read_text())
        ref = simulate(s)
        for k, v in ref.metrics()["indices"]["paper"].items():
            assert m["indices"]["paper"][k] == pytest.approx(v, rel=1e-9)
        assert np.array_equal(np.load(tmp_path / "gt.npz")["states"], ref.states)
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
        reaper.cleanup()
        assert not reaper.survivors()


def test_start_names_the_roles_that_never_came(tmp_path):
    ns = fresh_namespace("hand")
    out = subprocess.run(
        [*formation_cmd(), "start", "--namespace", ns, "--roles", "plant,agent/9", "--timeout", "3"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert out.returncode == 1
    assert "agent/9" in out.stdout and "plant" in out.stdout
