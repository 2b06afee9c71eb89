"""``formation agent``'s main: the hosted followers checked, one core each, diagnostics always written."""

from __future__ import annotations

import contextlib
import json

import pytest

from formation.agents import agent
from formation.errors import BadInput
from formation.options import AgentOptions, ProcessOptions, ScenarioChoice
from formation.team import FollowerCore
from tests.fakes import FakeShell


class FakeHost:
    """Stands in for AgentHost: ends as the test says, reports one diagnostics dict per hosted agent."""

    outcome: object = 0

    def __init__(self, shell, cores, role_of):
        assert all(isinstance(c, FollowerCore) for c in cores)
        self.cores, self.role_of = cores, role_of

    def run(self):
        if isinstance(self.outcome, Exception):
            raise self.outcome
        return self.outcome

    def diagnostics(self):
        return {self.role_of(c.robot): {"robot": c.robot} for c in self.cores}


@pytest.fixture
def shells(monkeypatch, tmp_path):
    """The shells main opened (a FakeShell writing into tmp_path, as a context manager)."""
    opened: list[FakeShell] = []

    def open_shell(role, process, scenario):
        shell = FakeShell(scenario, role)
        shell.options = ProcessOptions(out=tmp_path)
        opened.append(shell)
        return contextlib.nullcontext(shell)

    monkeypatch.setattr(agent, "setup_logging", lambda role: None)
    monkeypatch.setattr(agent, "ProcessShell", open_shell)
    monkeypatch.setattr(agent, "AgentHost", FakeHost)
    return opened


def _options(**robots) -> AgentOptions:
    return AgentOptions(ProcessOptions(scenario=ScenarioChoice("paper-100hz", duration_s=1.0)), **robots)


def _diag(tmp_path) -> dict[str, object]:
    return {p.name: json.loads(p.read_text()) for p in sorted((tmp_path / "diag").glob("*.json"))}


def test_hosted_agents_get_a_core_each_and_a_diagnostics_file_each(shells, tmp_path, monkeypatch):
    monkeypatch.setattr(FakeHost, "outcome", 7)
    assert agent.main(_options(robots=(1, 2))) == 7  # the host's exit code
    assert [s.role for s in shells] == ["agents/1-2"]
    assert _diag(tmp_path) == {"agent-1.json": {"robot": 1}, "agent-2.json": {"robot": 2}}


def test_diagnostics_are_written_when_the_loop_fails(shells, tmp_path, monkeypatch):
    monkeypatch.setattr(FakeHost, "outcome", RuntimeError("lost the bus"))
    with pytest.raises(RuntimeError, match="lost the bus"):
        agent.main(_options(robot=3))
    assert [s.role for s in shells] == ["agent/3"]
    assert _diag(tmp_path) == {"agent-3.json": {"robot": 3}}


def test_a_robot_that_is_not_a_follower_is_refused_before_a_shell_opens(shells):
    leader = ScenarioChoice("paper-100hz").load().leader.id
    with pytest.raises(BadInput, match=f"robot {leader} is not a follower of"):
        agent.main(_options(robots=(1, leader)))
    assert shells == []
