"""The team across hosts, rehearsed on one machine: three Linux network namespaces joined by veth
pairs, a Zenoh router in the middle, the plant, the agents (one process hosting all five) with the
leader, and the monitor each in their own namespace, connecting to the router only.

    ns hub   : formation router, formation plant, formation start   10.203.1.1 / 10.203.2.1
    ns team  : formation leader, formation agent --robots 1-5       10.203.1.2 (veth to hub)
    ns watch : formation monitor                                    10.203.2.2 (veth to hub)

The addresses exist only inside the namespaces the test creates (each namespace has its own
routing table), so nothing reaches the host's network; the namespaces (and their veths) are deleted
at the end, also on failure. Needs root and iproute2.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import time
import uuid
from pathlib import Path

import pytest

from tests.procs import Reaper, alive, fresh_namespace

pytestmark = [
    pytest.mark.network,
    pytest.mark.skipif(
        not hasattr(os, "geteuid") or os.geteuid() != 0 or shutil.which("ip") is None,
        reason="creating network namespaces needs root and iproute2 (ip netns)",
    ),
]

PORT = 7447
RUN_S = 4.0
CONVERGED_E = 0.5  # m; E(0) of paper-100hz is 2.03 m, a 4 s wall-clock run ends far below this


def ip(*args: str) -> None:
    subprocess.run(["ip", *args], check=True, capture_output=True, text=True)


@pytest.fixture
def namespaces():
    """Three namespaces, hub joined to team and to watch by a veth pair each; deleted afterwards."""
    tag = uuid.uuid4().hex[:6]
    hub, team, watch = f"fh-{tag}-hub", f"fh-{tag}-team", f"fh-{tag}-watch"
    made = []
    try:
        for ns in (hub, team, watch):
            ip("netns", "add", ns)
            made.append(ns)
            ip("netns", "exec", ns, "ip", "link", "set", "lo", "up")
        for k, other in ((1, team), (2, watch)):
            # both ends are created inside the test's namespaces: nothing appears in the host's
            ip("link", "add", f"h{k}", "netns", hub, "type", "veth", "peer", "name", f"s{k}", "netns", other)
            ip("netns", "exec", hub, "ip", "addr", "add", f"10.203.{k}.1/24", "dev", f"h{k}")
            ip("netns", "exec", other, "ip", "addr", "add", f"10.203.{k}.2/24", "dev", f"s{k}")
            ip("netns", "exec", hub, "ip", "link", "set", f"h{k}", "up")
            ip("netns", "exec", other, "ip", "link", "set", f"s{k}", "up")
        yield {"hub": hub, "team": team, "watch": watch}
    finally:
        for ns in made:  # deleting a namespace deletes its end of a veth, and so the pair
            subprocess.run(["ip", "netns", "del", ns], capture_output=True)


def client_config(path: Path, router: str) -> Path:
    path.write_text(
        json.dumps(
            {"mode": "client", "connect": {"endpoints": [router]}, "scouting": {"multicast": {"enabled": False}}}
        )
    )
    return path


def test_team_across_three_network_namespaces_converges_through_a_router(tmp_path, namespaces):
    reaper = Reaper()
    ns_run = fresh_namespace("netns")
    reaper.track_namespace(ns_run)
    out = tmp_path / "run"
    out.mkdir()
    hub_side = client_config(tmp_path / "hub.json5", f"tcp/10.203.1.1:{PORT}")
    team_side = client_config(tmp_path / "team.json5", f"tcp/10.203.1.1:{PORT}")
    watch_side = client_config(tmp_path / "watch.json5", f"tcp/10.203.2.1:{PORT}")
    formation = [sys.executable, "-m", "formation.tools.cli.main"]
    common = ["--scenario", "paper-100hz", "--duration", str(RUN_S), "--namespace", ns_run, "--clock", "wall"]
    procs: list[subprocess.Popen] = []

    def start(ns: str, name: str, *args: str) -> subprocess.Popen:
        log = open(tmp_path / f"{name}.log", "w")  # noqa: SIM115 - closed with the process
        p = subprocess.Popen(
            ["ip", "netns", "exec", namespaces[ns], *formation, *args],
            stdout=log,
            stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL,
            start_new_session=True,
        )
        procs.append(p)
        reaper.track(p.pid)
        return p

    try:
        start("hub", "router", "router", "--listen", f"tcp/10.203.1.1:{PORT}", "--listen", f"tcp/10.203.2.1:{PORT}")
        time.sleep(1.0)
        plant = start(
            "hub", "plant", "plant", *common, "--zenoh-config", str(hub_side), "--out", str(out),
            "--ground-truth", str(out / "ground_truth.npz"),
        )  # fmt: skip
        team = [
            start("team", "leader", "leader", *common, "--zenoh-config", str(team_side), "--out", str(out)),
            start("team", "agents", "agent", "--robots", "1-5", *common, "--zenoh-config", str(team_side),
                  "--out", str(out)),
        ]  # fmt: skip
        monitor = start(
            "watch", "monitor", "monitor", *common, "--zenoh-config", str(watch_side), "--out", str(out), "--no-rerun"
        )
        roles = "plant,leader,agent/1,agent/2,agent/3,agent/4,agent/5,monitor"
        starter = start(
            "hub", "start", "start", "--namespace", ns_run, "--roles", roles, "--clock", "wall",
            "--zenoh-config", str(hub_side), "--timeout", "60",
        )  # fmt: skip
        assert starter.wait(timeout=90) == 0, (tmp_path / "start.log").read_text()
        for p in (plant, *team, monitor):
            assert p.wait(timeout=RUN_S + 60) == 0, [f.read_text()[-2000:] for f in tmp_path.glob("*.log")]
        m = json.loads((out / "metrics.json").read_text())
        plant_diag = json.loads((out / "diag" / "plant.json").read_text())
        assert m["final_E"] < CONVERGED_E
        assert plant_diag["commands_applied"] and all(n > 0 for n in plant_diag["commands_applied"].values())
        # reported, not asserted: the loop latency across namespaces (sample out of the plant in hub ->
        # router -> agent in team -> router -> command applied in hub)
        print(
            f"\nloop latency across namespaces: p50 {plant_diag['loop_latency_ms_p50']:.2f} ms, "
            f"p99 {plant_diag['loop_latency_ms_p99']:.2f} ms; final E {m['final_E']:.3f} m"
        )
        assert plant_diag["loop_latency_ms_p50"] is not None
    finally:
        for p in procs:  # the router last: it is the hub every other process talks through
            if p.poll() is None and p is not procs[0]:
                p.terminate()
        for p in procs[1:]:
            try:
                p.wait(timeout=10)
            except subprocess.TimeoutExpired:
                p.kill()
        if procs and procs[0].poll() is None:
            procs[0].terminate()
            try:
                procs[0].wait(timeout=10)
            except subprocess.TimeoutExpired:
                procs[0].kill()
        reaper.cleanup()
    assert alive(reaper.procs.values()) == []
