"""``formation leader``'s main: the leader's core in a control loop; its diagnostics always written."""

from __future__ import annotations

import contextlib
import json

import pytest

from formation.leader import leader
from formation.options import LeaderOptions, ProcessOptions, ScenarioChoice
from formation.team import LeaderCore
from tests.fakes import FakeShell


class FakeLoop:
    """Stands in for ControlLoop: ends as the test says."""

    outcome: object = 0

    def __init__(self, shell, core):
        assert isinstance(core, LeaderCore)

    def run(self):
        if isinstance(self.outcome, Exception):
            raise self.outcome
        return self.outcome

    def diagnostics(self):
        return {"ticks": 0}


@pytest.fixture(autouse=True)
def fakes(monkeypatch, tmp_path):
    def open_shell(role, process):
        shell = FakeShell(process.scenario.load(), role)
        shell.options = ProcessOptions(out=tmp_path)
        return contextlib.nullcontext(shell)

    monkeypatch.setattr(leader, "setup_logging", lambda role: None)
    monkeypatch.setattr(leader, "ProcessShell", open_shell)
    monkeypatch.setattr(leader, "ControlLoop", FakeLoop)


def _options() -> LeaderOptions:
    return LeaderOptions(ProcessOptions(scenario=ScenarioChoice("paper-100hz", duration_s=1.0)))


def test_the_leader_runs_its_core_and_returns_the_loops_exit_code(monkeypatch, tmp_path):
    monkeypatch.setattr(FakeLoop, "outcome", 3)
    assert leader.main(_options()) == 3
    assert json.loads((tmp_path / "diag" / "leader.json").read_text()) == {"ticks": 0}


def test_diagnostics_are_written_when_the_loop_fails(monkeypatch, tmp_path):
    monkeypatch.setattr(FakeLoop, "outcome", RuntimeError("lost the bus"))
    with pytest.raises(RuntimeError, match="lost the bus"):
        leader.main(_options())
    assert json.loads((tmp_path / "diag" / "leader.json").read_text()) == {"ticks": 0}
