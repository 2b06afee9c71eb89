"""metrics.json as the launcher merges it: every process's refusals per reason and per sender."""

from __future__ import annotations

import json

import pytest

from formation import scenario as scenario_mod
from formation.tools.launcher.launcher import Child, Launcher
from formation.tools.launcher.merge import merge_results


@pytest.fixture(scope="module")
def s():
    return scenario_mod.load("paper-100hz").with_overrides(duration_s=0.5)


def _launcher(s, out):
    launcher = Launcher(s, out, "lockstep", echo=False)
    launcher.children = [Child(r, [], out / "logs" / f"{r}.log") for r in launcher.roles()]
    return launcher


def test_refusals_per_sender_of_every_process_reach_metrics_json(s, tmp_path):
    launcher = _launcher(s, tmp_path)
    (tmp_path / "diag").mkdir()
    plant = {"rejected": {"wrong_sender": 3}, "rejected_by_sender": {"agent/2": {"wrong_sender": 3}}}
    agent = {
        "rejected": {"garbage": 2, "future_step": 1},
        "rejected_by_sender": {"?": {"garbage": 2}, "plant": {"future_step": 1}},
    }
    (tmp_path / "diag" / "plant.json").write_text(json.dumps(plant))
    (tmp_path / "diag" / "agent-1.json").write_text(json.dumps(agent))
    (tmp_path / "diag" / "agent-2.json").write_text(json.dumps({"rejected": {"garbage": 1}}))  # no per-sender map
    monitor = {"rejected": {"bad_stamp": 1}, "rejected_by_sender": {"leader": {"bad_stamp": 1}}}
    (tmp_path / "metrics.json").write_text(json.dumps({"monitor": monitor, "events": []}))
    merge_results(launcher, 1.0)
    net = json.loads((tmp_path / "metrics.json").read_text())["network"]
    assert net["rejected"]["plant"] == {"wrong_sender": 3}
    assert net["rejected_by_sender"]["plant"] == {"agent/2": {"wrong_sender": 3}}
    assert net["rejected_by_sender"]["agent-1"] == {"?": {"garbage": 2}, "plant": {"future_step": 1}}
    assert net["rejected_by_sender"]["monitor"] == {"leader": {"bad_stamp": 1}}
    # a process that wrote no per-sender figures (an older bridge) gets an empty map, not a missing key
    assert net["rejected_by_sender"]["agent-2"] == {} and net["rejected"]["agent-2"] == {"garbage": 1}
