"""The launcher without starting a run: children's command lines, roles, refused options, exit codes."""

from __future__ import annotations

import argparse
import json
import sys

import numpy as np
import pytest

from formation import scenario as scenario_mod
from formation.config import ScenarioError
from formation.errors import BadInput, LockstepTimeout, PlantDiverged, RunFailed
from formation.options import RecordingOptions
from formation.tools.cli import main as cli
from formation.tools.launcher.launcher import Launcher
from formation.tools.launcher.merge import metrics_from_ground_truth


@pytest.fixture(scope="module")
def s():
    return scenario_mod.load("paper-100hz").with_overrides(duration_s=0.5)


def _value(argv, flag):
    return argv[argv.index(flag) + 1]


def test_children_get_the_runs_scenario_namespace_and_their_own_arguments(s, tmp_path):
    la = Launcher(
        s,
        tmp_path,
        "lockstep",
        namespace="ns-x",
        listen_port=7777,
        lockstep_timeout_s=2.5,
        recording=RecordingOptions(enabled=False),
        extra_args={"agent/3": ["--seed", "9"]},
    )
    assert la.roles() == ["plant", "leader", *[f"agent/{f.id}" for f in s.followers], "monitor"]
    plant, agent3, monitor = la._argv("plant"), la._argv("agent/3"), la._argv("monitor")
    for argv in (plant, agent3, monitor):
        assert argv[:3] == [sys.executable, "-m", "formation.tools.cli.main"]
        assert _value(argv, "--scenario") == str(tmp_path / "scenario.toml")
        assert _value(argv, "--namespace") == "ns-x" and _value(argv, "--clock") == "lockstep"
        assert _value(argv, "--connect") == "tcp/127.0.0.1:7777"
        assert float(_value(argv, "--lockstep-timeout")) == 2.5
    assert _value(plant, "--ground-truth") == str(tmp_path / "ground_truth.npz")
    assert _value(agent3, "--robot") == "3" and agent3[-2:] == ["--seed", "9"]
    assert "--no-rerun" in monitor and "--no-rerun" not in plant
    # every child's command line is one the CLI accepts
    parser = cli.build_parser()
    for role in la.roles():
        parser.parse_args(la._argv(role)[3:])


def test_a_bridge_takes_its_robots_out_of_the_emulator(s, tmp_path):
    la = Launcher(s, tmp_path, "wall", bridged=(3, 4))
    assert la.roles()[0] == "plant/1-2-5-6" and la.external_roles() == ["plant/3-4"]
    assert _value(la._argv("plant/1-2-5-6"), "--robots") == "1,2,5,6"
    with pytest.raises(BadInput, match="--bridge 9: not a robot"):
        Launcher(s, tmp_path, "wall", bridged=(9,))
    with pytest.raises(BadInput, match="--bridge needs --clock wall"):
        Launcher(s, tmp_path, "lockstep", bridged=(3,))


@pytest.mark.parametrize(
    "argv, message",
    [
        (["run", "--rerun-serve", "9000", "--rerun-connect", "rerun+http://x"], "not both"),
        (["run", "--bridge", "3,x"], "--bridge '3,x'"),
        (["run", "--lockstep-timeout", "0"], "--lockstep-timeout 0"),
        (["run", "--port", "70000"], "--port 70000"),
        (["plant", "--robots", "1,1"], "named twice"),
        (["run", "--scenario", "no-such-scenario"], "no-such-scenario"),
    ],
)
def test_bad_options_are_refused_with_one_line_and_exit_2(argv, message, capsys):
    assert cli.main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1 and err.startswith(f"formation {argv[0]}: ")


@pytest.mark.parametrize(
    "exc, code",
    [
        (RunFailed("a child died"), 1),
        (BadInput("bad value"), 2),
        (ScenarioError("f.toml: key"), 2),
        (LockstepTimeout("tick 3 waited"), 3),
        (PlantDiverged("robot 4"), 4),
        (KeyboardInterrupt(), 130),
    ],
)
def test_each_failure_has_its_exit_code(exc, code, capsys):
    def handler(args):
        raise exc

    args = argparse.Namespace(command="x", _commands={"x": handler})
    assert cli.run_command(args) == code
    assert capsys.readouterr().err.startswith("formation x: ")


def test_metrics_from_the_plants_ground_truth_when_the_monitor_is_missing(s, tmp_path):
    from formation.simulation import simulate

    ref = simulate(s)
    order = [5, 0, 1, 2, 3, 4]  # the plant may list its robots in another order
    np.savez(
        tmp_path / "ground_truth.npz", time=ref.t, states=ref.states[:, order], robot_ids=np.array(s.robot_ids)[order]
    )
    m = metrics_from_ground_truth(tmp_path, s)
    assert m["indices"] == ref.metrics()["indices"] and m["max_abs_torque_Nm"] is None
    assert "ground_truth.npz" in m["source"]
    json.dumps(m)
