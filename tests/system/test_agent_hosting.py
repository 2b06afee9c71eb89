"""Several agents in one process (``formation agent --robots``, the launcher's ``agents_per_process``):
a lockstep run over Zenoh equals the in-process simulation for any grouping, faults included, in a
mesh of peers and through a router with clients."""

from __future__ import annotations

import numpy as np
import pytest

from formation import scenario as scenario_mod
from formation.options import RecordingOptions
from formation.simulation import simulate
from formation.tools.launcher.launcher import Launcher
from tests.procs import fresh_namespace, processes_of, read_json

pytestmark = pytest.mark.network


def _faulty_team():
    # share losses and delays on every link: each hosted agent's own injector must make the same draws
    return scenario_mod.load("paper-100hz").with_overrides(duration_s=1.5, loss=0.2, latency_ms=15.0, seed=3)


@pytest.mark.parametrize(
    ("per_process", "topology", "agent_processes"),
    [(1, "mesh", 5), (2, "mesh", 3), (5, "mesh", 1), (2, "router", 3)],
)
def test_lockstep_equals_simulation_for_any_grouping(tmp_path, per_process, topology, agent_processes):
    s = _faulty_team()
    ns = fresh_namespace("hosting")
    launcher = Launcher(
        s,
        tmp_path,
        "lockstep",
        namespace=ns,
        echo=False,
        recording=RecordingOptions(enabled=False),
        agents_per_process=per_process,
        topology=topology,
    )
    try:
        assert launcher.run() == 0, launcher.failure
    finally:
        assert processes_of(ns) == []
    agents = [c for c in launcher.children if c.role.startswith("agent")]
    assert len(agents) == agent_processes
    ref = simulate(scenario_mod.load(tmp_path / "scenario.toml"))
    with np.load(tmp_path / "ground_truth.npz") as gt:
        np.testing.assert_array_equal(gt["states"], ref.states)
    # bit-equal states: every command of every hosted agent was the simulation's, tick by tick
    with np.load(tmp_path / "timeseries.npz") as ts:  # the monitor's view of the same run
        np.testing.assert_array_equal(ts["states"], ref.states)
    m = read_json(tmp_path / "metrics.json")
    # every hosted agent reported on its own: its diagnostics and its share links' fault counters
    assert sorted(m["network"]["input_age_ms"]) == [f"agent-{f.id}" for f in s.followers]
    shares = [c for name, c in m["network"]["links"].items() if name.startswith("share:")]
    assert sum(c["dropped_random"] for c in shares) > 0 and sum(c["delayed"] for c in shares) > 0
