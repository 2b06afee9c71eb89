"""How the launcher groups agents into processes and picks the topology."""

from __future__ import annotations

import pytest

from formation import scenario as scenario_mod
from formation.errors import BadInput
from formation.tools.cli.options import robot_ranges
from formation.tools.experiments.scenario_gen import team
from formation.tools.launcher.grouping import MAX_PROCESSES, agent_groups, group_role, hosted_roles
from formation.tools.launcher.launcher import Launcher


def test_small_teams_get_one_agent_per_process_and_large_ones_stay_within_the_process_budget():
    assert agent_groups([1, 2, 3, 4, 5], None) == [(1,), (2,), (3,), (4,), (5,)]
    groups = agent_groups(list(range(1, 101)), None)
    assert len(groups) + 3 <= MAX_PROCESSES
    assert [r for g in groups for r in g] == list(range(1, 101))
    assert agent_groups([1, 2, 3], 2) == [(1, 2), (3,)]
    with pytest.raises(BadInput, match="--agents-per-process 0"):
        agent_groups([1, 2], 0)


def test_a_hosting_process_declares_one_role_per_agent():
    assert group_role((3,)) == "agent/3" and hosted_roles("agent/3") == ["agent/3"]
    assert group_role((1, 2, 7)) == "agents/1-2-7"
    assert hosted_roles("agents/1-2-7") == ["agent/1", "agent/2", "agent/7"]


def test_launcher_argv_of_a_hosting_process_and_the_router_topology(tmp_path):
    s = team(30)
    la = Launcher(s, tmp_path, "lockstep", agents_per_process=10)
    assert la.topology == "mesh"  # 6 processes
    roles = la.roles()
    assert roles[2] == "agents/" + "-".join(str(r) for r in range(1, 11))
    argv = la._argv(roles[2])
    assert argv[3] == "agent" and argv[argv.index("--robots") + 1] == ",".join(str(r) for r in range(1, 11))
    many = Launcher(s, tmp_path, "lockstep", agents_per_process=1)
    assert many.topology == "router"  # 33 processes: no full mesh
    argv = many._argv("agent/4")
    assert "--zenoh-config" in argv and "--connect" not in argv
    assert '"client"' in (tmp_path / "zenoh-client.json5").read_text()
    assert Launcher(scenario_mod.load("paper-100hz"), tmp_path, "wall").topology == "mesh"


def test_robot_ranges():
    assert robot_ranges("1-3,7", "--robots") == (1, 2, 3, 7)
    for bad in ("1-", "3-1", "a", "1,1"):
        with pytest.raises(BadInput, match="--robots"):
            robot_ranges(bad, "--robots")


def test_run_agents_per_process_reaches_the_launcher_and_the_pre_flight_counts_its_processes(monkeypatch, tmp_path):
    """``formation run --agents-per-process N``: the option, the launcher's groups, and the number
    of processes the pre-flight check is given (as grouped, not one per robot)."""
    from formation import api
    from formation.tools.cli.main import build_parser
    from formation.tools.cli.options import run_options
    from formation.tools.launcher import launcher as launcher_mod

    args = build_parser().parse_args(["run", "--scenario", "paper-100hz", "--agents-per-process", "3"])
    options = run_options(args)
    assert options.agents_per_process == 3
    checked = []

    def fake_check(scenario, clock, processes, say=print, pacing=None):
        checked.append(processes)
        raise SystemExit(0)  # stop before anything starts

    monkeypatch.setattr(launcher_mod, "check_pacing", fake_check)
    try:
        api.run(options.scenario.load(), tmp_path / "run", "wall", agents_per_process=options.agents_per_process)
    except SystemExit:
        pass
    assert checked == [5]  # plant, leader, monitor and two agent processes (3 + 2 followers)
