"""The command line on a user's mistakes: one line, never a traceback or a page of usage; output
directories never mix two runs; a closed pipe is not an error."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from formation.tools.cli import main as cli
from formation.tools.cli.parser import one_line
from tests.procs import formation_cmd


def _run(capsys, *argv: str) -> tuple[int, str, str]:
    try:
        rc = cli.main(list(argv))
    except SystemExit as exc:  # argparse's exit, through OneLineParser.error
        rc = exc.code
    out, err = capsys.readouterr()
    return rc, out, err


def test_a_controller_typo_is_one_line_naming_the_choices(capsys):
    rc, _, err = _run(capsys, "run", "--controller", "sokka")
    assert rc == 2
    assert err.count("\n") == 1 and "usage" not in err
    assert err.startswith("formation run: unknown controller 'sokka' (choose from ")
    for law in ("soca", "dsmc", "adfoftsmc", "adfoftsmc-paper"):
        assert law in err
    assert "did you mean soca?" in err


def test_a_missing_controller_module_is_one_line(capsys):
    rc, _, err = _run(capsys, "simulate", "--controller", "no_such_pkg:Law", "--out", "x")
    assert rc == 2 and err.count("\n") == 1
    assert "unknown controller 'no_such_pkg:Law': no module named 'no_such_pkg'" in err


@pytest.mark.parametrize(
    ("argv", "expected"),
    [
        (["simulat"], "formation: unknown command 'simulat' (choose from "),
        (["bench", "cores"], "formation bench: unknown choice 'cores' (choose from core, loop, monitor"),
        (["simulate"], "formation simulate: the following arguments are required: --out"),
        (["run", "--clock", "lock"], "formation run: unknown clock 'lock' (choose from wall, lockstep)"),
        (["run", "--duration", "five"], "formation run: argument --duration: invalid float value: 'five'"),
    ],
)
def test_usage_mistakes_are_one_line(capsys, argv, expected):
    rc, _, err = _run(capsys, *argv)
    assert rc == 2 and err.count("\n") == 1 and "usage:" not in err
    assert err.startswith(expected), err


def test_a_directory_given_as_scenario_file_is_one_line(capsys, tmp_path):
    rc, _, err = _run(capsys, "simulate", "--scenario", str(tmp_path), "--out", str(tmp_path / "out"))
    assert rc == 2 and err == f"formation simulate: {tmp_path}: Is a directory\n"


def test_one_line_leaves_other_messages_alone():
    assert one_line("argument --x: expected one argument") == "argument --x: expected one argument"


def test_help_still_prints_the_full_usage(capsys):
    rc, out, _ = _run(capsys, "run", "--help")
    assert rc == 0 and "usage: formation run" in out and "--overwrite" in out


def test_simulate_refuses_a_non_empty_out_and_overwrite_clears_it(capsys, tmp_path):
    out = tmp_path / "runs" / "mix"
    out.mkdir(parents=True)
    (out / "recording.rrd").write_text("an older run's recording")
    args = ["simulate", "--scenario", "paper-100hz", "--duration", "0.5", "--controller", "soca", "--out", str(out)]
    rc, _, err = _run(capsys, *args)
    assert rc == 2 and err.count("\n") == 1 and "--overwrite" in err and str(out) in err
    assert (out / "recording.rrd").exists() and not (out / "metrics.json").exists()
    rc, printed, _ = _run(capsys, *args, "--overwrite")
    assert rc == 0 and not (out / "recording.rrd").exists()
    assert json.loads((out / "metrics.json").read_text())["controller"] == "soca"
    assert "soca" in (out / "scenario.toml").read_text()  # the run's own scenario, not an old one
    # the console says which convention its indices are in
    assert "ISE" in printed and "[paper convention: sums over 1 ms samples; E at 100 Hz]" in printed


def test_sweep_resumes_its_own_directory_and_refuses_another(capsys, tmp_path):
    spec = tmp_path / "spec.toml"
    spec.write_text('base = "paper-100hz"\nduration_s = 0.5\ncontrollers = ["soca"]\nseeds = [1]\n')
    other = tmp_path / "other"
    other.mkdir()
    (other / "notes.txt").write_text("not a sweep")
    rc, _, err = _run(capsys, "sweep", str(spec), "--out", str(other), "--jobs", "1")
    assert rc == 2 and "not empty" in err and (other / "notes.txt").exists()
    out = tmp_path / "sweep"
    assert _run(capsys, "sweep", str(spec), "--out", str(out), "--jobs", "1")[0] == 0
    rc, printed, _ = _run(capsys, "sweep", str(spec), "--out", str(out), "--jobs", "1")
    assert rc == 0 and "(1 already in" in printed  # resumed: the point was not run again


def test_a_bad_sweep_base_names_the_key(capsys, tmp_path):
    spec = tmp_path / "spec.toml"
    spec.write_text('base = "paper-100hzz"\n')
    rc, _, err = _run(capsys, "sweep", str(spec), "--out", str(tmp_path / "s"))
    assert rc == 2 and err.count("\n") == 1
    assert f"{spec}: base = 'paper-100hzz': neither a built-in scenario" in err


def test_a_closed_pipe_is_no_traceback():
    """`formation scenario generate ... | head -1`: the reader leaves early; no BrokenPipeError."""
    cmd = formation_cmd() + ["scenario", "generate", "--followers", "400"]
    producer = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    assert producer.stdout is not None
    first = producer.stdout.readline()
    producer.stdout.close()  # like head -1 exiting
    _, err = producer.communicate(timeout=60)
    assert first.startswith(b"#") or first.strip()
    assert b"Traceback" not in err and b"BrokenPipe" not in err, err.decode()
    assert producer.returncode in (0, cli.EXIT_BROKEN_PIPE)


def test_the_robot_example_is_a_valid_scenario(capsys):
    """docs/scenario.md's own-robot example: accepted, velocity-commanded, its limits declared."""
    from tests.procs import REPO

    path = REPO / "examples" / "robots" / "my_robot.toml"
    rc, out, err = _run(capsys, "scenario", "check", str(path))
    assert rc == 0 and "ok (3 followers, leader 4, controller soca" in out, err
    from formation import scenario as scenario_mod

    s = scenario_mod.load(path)
    assert s.agent.command == "velocity" and s.robot.max_speed_mps == 1.0 and s.rates.control_hz == 50


if __name__ == "__main__":
    sys.exit(pytest.main([__file__, "-q"]))


def test_bench_secure_takes_its_options_from_formation_bench(capsys, monkeypatch):
    from formation.tools.bench import secure

    calls: list[dict] = []
    monkeypatch.setattr(secure, "bench_secure", lambda **kw: calls.append(kw))
    assert _run(capsys, "bench", "secure", "--pings", "40", "--rate-hz", "50")[0] == 0
    assert secure.main(["--rounds", "2"]) == 0  # `python -m formation.tools.bench.secure` is the same command
    assert calls == [{"n": 40, "rate_hz": 50.0}, {"rounds": 2}]  # what is not given: bench_secure's defaults


def test_every_error_type_is_a_formation_error_with_its_exit_code():
    """run_command maps failures to exit codes in one place: each type below is a FormationError."""
    from formation.config import ScenarioError
    from formation.errors import BadInput, RunFailed
    from formation.outdir import OutDirError
    from formation.plant.ros2.session import SessionError
    from formation.rundir import RunDirError
    from formation.tools.cli.commands.ros2 import OptionError
    from formation.tools.docs.tables import DocsTableError
    from formation.tools.viewer import ViewerError

    for bad in (ScenarioError, OutDirError, RunDirError, OptionError, DocsTableError):
        assert issubclass(bad, BadInput) and bad.exit_code == 2, bad
    for failed in (ViewerError, SessionError):
        assert issubclass(failed, RunFailed) and failed.exit_code == 1, failed


def test_a_failure_of_a_sub_command_names_it(capsys):
    rc, _, err = _run(capsys, "bridge", "ros2", "--robots", "3", "--ros-domain", "999")
    assert (rc, err) == (2, "formation bridge ros2: --ros-domain 999: expected 0..232\n")
    rc, _, err = _run(capsys, "snapshot", "x.rrd", "--png", "x.png", "--size", "big")
    assert (rc, err) == (2, "formation snapshot: --size 'big': expected WIDTHxHEIGHT, e.g. 1600x900\n")
