"""The process shell: a context manager, its options and start checks (the inbox: test_inbox.py)."""

from __future__ import annotations

import signal

import pytest

from formation import scenario as scenario_mod
from formation.errors import BadInput
from formation.net.shell import ProcessShell, role_file
from formation.net.wire import Envelope
from formation.options import ProcessOptions, ScenarioChoice, ZenohOptions


@pytest.fixture
def keep_signals():
    old = {sig: signal.getsignal(sig) for sig in (signal.SIGINT, signal.SIGTERM)}
    yield
    for sig, handler in old.items():
        signal.signal(sig, handler)


def test_the_shell_is_a_context_manager_that_closes_its_session(keep_signals, tmp_path):
    options = ProcessOptions(
        scenario=ScenarioChoice("paper-100hz", duration_s=1.0), namespace="shell-test", out=tmp_path
    )
    with ProcessShell("agent/3", options) as shell:
        assert shell.scenario.duration_s == 1.0 and not shell.stopping
        shell.request_stop("test")
        assert shell.stopping and shell.inbox.stopped
        assert shell.wait_start(timeout_s=5.0) is None  # stopped: no start
        path = shell.write_json("diag/agent-3.json", {"x": 1})
        assert path == tmp_path / "diag" / "agent-3.json" and path.read_text().strip() == '{\n  "x": 1\n}'
    assert shell.bus._closed
    shell.close()  # idempotent


def test_a_bad_scenario_is_refused_before_a_session_opens(keep_signals, tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[run]\nduration_s = -1\n")
    with pytest.raises(ValueError, match="bad.toml"):
        ProcessShell("leader", ProcessOptions(scenario=ScenarioChoice(bad), zenoh=ZenohOptions(connect=("x",))))


def test_options_refuse_a_bad_clock_and_timeout():
    with pytest.raises(BadInput, match="clock 'fast'"):
        ProcessOptions(clock="fast")
    with pytest.raises(BadInput, match="lockstep-timeout"):
        ProcessOptions(lockstep_timeout_s=0.0)
    assert role_file("agent/3") == "agent-3" and role_file("plant/3-4") == "plant-3-4"


def test_the_shell_refuses_a_start_with_another_clock(keep_signals):
    s = scenario_mod.load("paper-100hz")
    with ProcessShell("leader", ProcessOptions(namespace="shell-clock", clock="lockstep"), s) as shell:
        shell._on_start(Envelope("start", "launcher", 1, 0.0), {"t0_wall_s": 0.0, "clock": "wall", "roles": []})
        with pytest.raises(BadInput, match="--clock lockstep but the run started with wall"):
            shell.wait_start(timeout_s=5.0)
