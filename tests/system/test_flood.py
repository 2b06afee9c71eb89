"""A flood of garbage on every key of a wall-clock run: the team keeps its loop and converges.

A flooder process (``python -m formation.tools.bench.flood flood``, started here and ended by its
pid) listens on a port of its own; every process of the run connects to it, and it puts 10 000
random payloads per second, round-robin on every key of the namespace (each robot's sensor, cmd and
share, the clock, ctl/start, ctl/stop, every role's diag), for the whole run. The monitor hears all
of them but the clock's; an agent the five keys it subscribes. The bound on the final formation
error is generous (a clean 8 s run ends near 0.1-0.3 m on this machine, a diverged one far above)."""

from __future__ import annotations

import subprocess
import sys
import time

import pytest

from formation import scenario as scenario_mod
from formation.tools.launcher.launcher import Launcher
from tests.procs import Reaper, free_port, fresh_namespace, kill_all, processes_of, read_json

pytestmark = pytest.mark.network

RATE = 10_000  # msg/s, all keys together
DURATION_S = 8.0
CONVERGED_E = 0.5  # m


@pytest.fixture
def reaper():
    r = Reaper()
    try:
        yield r
    finally:
        r.cleanup()


def test_a_garbage_flood_on_every_key_leaves_the_run_converging(tmp_path, reaper):
    s = scenario_mod.load("paper-100hz").with_overrides(duration_s=DURATION_S, seed=2)
    ns = fresh_namespace("flood")
    reaper.track_namespace(ns)
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    flooder = subprocess.Popen(
        [sys.executable, "-m", "formation.tools.bench.flood", "flood", endpoint, ns, "paper-100hz", str(RATE), "600"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    fp = reaper.track(flooder.pid)
    try:
        time.sleep(1.0)  # listening before the team connects
        extra = {role: ["--connect", endpoint] for role in ("plant", "leader", "agent", "monitor")}
        launcher = Launcher(s, tmp_path, "wall", namespace=ns, echo=False, extra_args=extra)
        t0 = time.monotonic()
        try:
            rc = launcher.run()
        finally:
            for c in launcher.children:
                if c.proc is not None and c.proc.poll() is None:
                    c.proc.kill()
                    c.proc.wait(5)
        wall = time.monotonic() - t0
        assert flooder.poll() is None, "the flooder died"
    finally:
        kill_all([fp] if fp is not None else [])
    assert rc == 0, launcher.failure
    assert not processes_of(ns)
    m = read_json(tmp_path / "metrics.json")
    assert m["run"]["exit"] == "ok" and m["monitor"]["complete"]
    assert m["final_E"] < CONVERGED_E, m["final_E"]
    monitor = m["monitor"]["rejected"]
    # the monitor hears 27 of the 28 keys: at least half the nominal flood over the run's duration
    assert monitor.get("garbage", 0) >= 0.5 * RATE * DURATION_S, (monitor, wall)
    for name in ["plant", "leader", *(f"agent-{f.id}" for f in s.followers)]:
        got = read_json(tmp_path / "diag" / f"{name}.json")["rejected"]
        assert got.get("garbage", 0) > 0 and set(got) == {"garbage"}, (name, got)
    assert not reaper.survivors()
