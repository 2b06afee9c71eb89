"""Scenario files: the built-ins, the TOML round trip, and rejection of bad files with clear messages."""

from __future__ import annotations

import dataclasses
import math
import tomllib

import pytest

from formation import scenario as sc
from formation.config import ScenarioError
from formation.controllers.adfoftsmc import AdfoftsmcGains
from formation.controllers.baselines import SocaGains
from formation.tools.cli.main import main as cli_main

FOLLOWER2 = "id = 2\ninitial_pose = [-0.25, 0.5, 0.0]\noffset_m = [-0.375, 0.2165]\nhears = [1]"
FOLLOWER3 = "id = 3\ninitial_pose = [-0.50, 0.45, 0.0]\noffset_m = [-0.5, 0.0]\nhears = [1]"


def edit(text: str, old: str, new: str) -> str:
    assert text.count(old) == 1, f"{old!r} must occur once in paper.toml"
    return text.replace(old, new)


def write(tmp_path, text: str, name: str = "bad.toml"):
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


# ---------------------------------------------------------------- built-ins


def test_builtin_paper_scenario(paper):
    assert paper.name == "paper" and paper.source == "paper.toml"
    assert (paper.duration_s, paper.seed, paper.controller) == (15.0, 1, "adfoftsmc")
    assert dataclasses.astuple(paper.rates) == (1000, 1000, 1000, 1000)
    assert paper.robot_ids == (1, 2, 3, 4, 5, 6)
    assert paper.robot.inertia_kgm2 == 1.7e-4
    assert [f.offset_m for f in paper.followers] == [
        (-0.125, 0.2165),
        (-0.375, 0.2165),
        (-0.5, 0.0),
        (-0.375, -0.2165),
        (-0.125, -0.2165),
    ]
    assert [f.initial_pose[:2] for f in paper.followers] == [
        (0.1, 0.4),
        (-0.25, 0.5),
        (-0.5, 0.45),
        (-0.4, -0.3),
        (-0.1, -0.4),
    ]
    assert paper.leader.initial_pose == (0.25, 0.0, 0.0)
    assert set(paper.gains) == {"soca", "dsmc", "adfoftsmc", "adfoftsmc-paper"}
    assert paper.gains["soca"] == SocaGains(k_p=6.0, k_v=4.0)
    assert paper.control_ticks == 15000


def test_builtin_100hz_scenario(paper100, paper):
    assert paper100.name == "paper-100hz"
    assert dataclasses.astuple(paper100.rates) == (1000, 100, 100, 100)
    assert paper100.control_ticks == 1500
    assert paper100.followers == paper.followers and paper100.gains == paper.gains


@pytest.mark.parametrize("name", sc.BUILTIN)
def test_dump_toml_round_trips(name):
    s = sc.load(name)
    text = sc.dump_toml(s)
    back = sc.parse(tomllib.loads(text), "again.toml")
    assert back == dataclasses.replace(s, source="again.toml")
    assert s.to_toml() == text


def test_round_trip_keeps_overrides_and_non_default_gains(tmp_path, paper_text):
    text = edit(paper_text, FOLLOWER3, FOLLOWER3 + "\nmass_kg = 0.05\nmax_torque_Nm = 0.01")
    text = edit(text, "id = 6\n", "id = 6\nhead_offset_m = 0.05\n")
    text = edit(
        text,
        "order = 0.78\ngamma = 10.0\n\n[gains.adfoftsmc-paper]",
        'order = 0.78\ngamma = 10.0\nboundary_layer = 0.2\nswitching = "sign"\nmemory_s = 2.5\n\n'
        "[gains.adfoftsmc-paper]",
    )
    s = sc.load(write(tmp_path, text, "custom.toml"))
    assert s.follower(3).params.mass_kg == 0.05 and s.follower(3).params.max_torque_Nm == 0.01
    assert s.follower(2).params.mass_kg == 0.032
    assert s.leader.params.head_offset_m == 0.05
    g = s.gains["adfoftsmc"]
    assert (g.boundary_layer, g.switching, g.memory_s) == (0.2, "sign", 2.5)
    back = sc.parse(tomllib.loads(sc.dump_toml(s)), "again.toml")
    assert back == dataclasses.replace(s, source="again.toml")


def test_round_trip_of_a_multiline_description(tmp_path, paper_text):
    # a TOML multi-line string is a valid description; writing it back must give valid TOML
    text = edit(
        paper_text,
        'description = "Paper Section 4: 5 followers + leader, Fig. 2 graph, 1 kHz everywhere"',
        'description = """first line\nsecond line\twith a tab"""',
    )
    s = sc.load(write(tmp_path, text, "multiline.toml"))
    assert s.description == "first line\nsecond line\twith a tab"
    back = sc.parse(tomllib.loads(sc.dump_toml(s)), "again.toml")
    assert back == dataclasses.replace(s, source="again.toml")


def test_missing_gain_tables_take_defaults(tmp_path, paper_text):
    start = paper_text.index("# Gains of each law")
    s = sc.load(write(tmp_path, paper_text[:start], "nogains.toml"))
    assert s.gains["adfoftsmc"] == AdfoftsmcGains()


def test_with_overrides(paper):
    s = paper.with_overrides(controller="dsmc", duration_s=2, seed=5)
    assert (s.controller, s.duration_s, s.seed, s.control_ticks) == ("dsmc", 2.0, 5, 2000)
    with pytest.raises(ScenarioError, match="unknown law"):
        paper.with_overrides(controller="pid")
    with pytest.raises(ScenarioError, match="whole number of control periods"):
        paper.with_overrides(duration_s=0.0015)
    with pytest.raises(ScenarioError, match="positive"):
        paper.with_overrides(duration_s=-1.0)


# ---------------------------------------------------------------- bad files

UNREACHABLE = (FOLLOWER2, FOLLOWER2.replace("hears = [1]", "hears = [3]"))

# (old text, new text, fragments the message must contain besides the file name)
BAD = {
    "unknown-top-level-key": ("seed = 1\n", "seed = 1\nbogus = 3\n", ["bogus", "3", "unknown key"]),
    "unknown-rates-key": ("share_hz = 1000", "share_hz = 1000\nturbo_hz = 5", ["rates.turbo_hz", "5", "unknown key"]),
    "unknown-follower-key": ("hears = [6]", 'hears = [6]\ncolour = "red"', ["followers[0].colour", "'red'"]),
    "unknown-soca-key": ("k_v = 4.0", "k_v = 4.0\nk_i = 1.0", ["gains.soca.k_i", "1.0", "unknown key"]),
    "missing-duration": ("duration_s = 15.0\n", "", ["duration_s", "missing required key"]),
    "follower-without-hears": ("hears = [6]\n", "", ["followers[0]", "hears", "missing required key"]),
    "seed-is-a-string": ("seed = 1\n", 'seed = "one"\n', ["seed", "'one'", "integer"]),
    "fractional-rate": ("physics_hz = 1000", "physics_hz = 1.5", ["rates.physics_hz", "1.5", "integer"]),
    "negative-rate": ("sensor_hz = 1000", "sensor_hz = -100", ["rates.sensor_hz", "-100", "positive"]),
    "control-not-dividing-physics": ("control_hz = 1000", "control_hz = 300", ["rates.control_hz", "300", "divide"]),
    "duplicate-id": ("id = 2\n", "id = 1\n", ["followers[1].id", "1", "duplicate"]),
    "unknown-sender": ("hears = [3]", "hears = [99]", ["followers[4].hears", "99", "not in the scenario"]),
    "unreachable": (*UNREACHABLE, ["follower(s) 2, 3, 4, 5", "no directed path"]),
    "negative-disturbance": (
        "disturbance_bound = 0.025",
        "disturbance_bound = -1",
        ["robot.disturbance_bound", "-1", ">= 0"],
    ),
    "nan": ("mass_kg = 0.032", "mass_kg = nan", ["robot.mass_kg", "nan", "NaN"]),
    "nan-in-pose": (
        "initial_pose = [0.10, 0.4, 0.0]",
        "initial_pose = [0.10, nan, 0.0]",
        ["followers[0].initial_pose", "nan"],
    ),
    "nan-in-offset": (
        "offset_m = [-0.125, 0.2165]",
        "offset_m = [-0.125, nan]",
        ["followers[0].offset_m", "nan"],
    ),
    "inf-in-offset": (
        "offset_m = [-0.5, 0.0]",
        "offset_m = [inf, 0.0]",
        ["followers[2].offset_m", "inf", "must be finite"],
    ),
    "bad-gain": ("k_p = 6.0\nk_v = 4.0", "k_p = -6.0\nk_v = 4.0", ["gains.soca.k_p", "-6.0", "> 0"]),
    "unknown-controller": ('controller = "adfoftsmc"', 'controller = "pid"', ["controller", "'pid'", "unknown law"]),
    "invalid-toml": ("seed = 1\n", "seed = = 1\n", ["not valid TOML", "line 10"]),
}


def _bad_file(tmp_path, paper_text, case):
    old, new, fragments = BAD[case]
    if case == "unreachable":  # 2 hears 3 and 3 hears 2: nothing reaches 2..5 from the leader
        text = edit(edit(paper_text, old, new), FOLLOWER3, FOLLOWER3.replace("hears = [1]", "hears = [2]"))
    else:
        text = edit(paper_text, old, new)
    return write(tmp_path, text, f"{case}.toml"), fragments


@pytest.mark.parametrize("case", list(BAD))
def test_bad_file_is_rejected_naming_file_key_and_value(tmp_path, paper_text, case):
    path, fragments = _bad_file(tmp_path, paper_text, case)
    with pytest.raises(ScenarioError) as info:
        sc.load(path)
    msg = str(info.value)
    assert msg.startswith(str(path)), msg
    for fragment in fragments:
        assert fragment in msg, (fragment, msg)


def test_missing_file_is_a_scenario_error(tmp_path):
    with pytest.raises(ScenarioError, match="no such scenario file"):
        sc.load(tmp_path / "nothing.toml")


def test_cli_check_accepts_a_good_file(tmp_path, paper_text, capsys):
    path = write(tmp_path, paper_text, "good.toml")
    assert cli_main(["scenario", "check", str(path)]) == 0
    assert f"{path}: ok" in capsys.readouterr().out


@pytest.mark.parametrize("case", ["unknown-rates-key", "negative-disturbance", "invalid-toml"])
def test_cli_check_rejects_a_bad_file_with_exit_code_2(tmp_path, paper_text, capsys, case):
    path, fragments = _bad_file(tmp_path, paper_text, case)
    assert cli_main(["scenario", "check", str(path)]) == 2
    err = capsys.readouterr().err
    assert str(path) in err
    for fragment in fragments:
        assert fragment in err


def test_cli_show_prints_a_loadable_file(tmp_path, capsys, paper):
    assert cli_main(["scenario", "show", "paper"]) == 0
    out = capsys.readouterr().out
    s = sc.load(write(tmp_path, out, "shown.toml"))
    assert s == dataclasses.replace(paper, source=str(tmp_path / "shown.toml"))
    assert s.agent.max_accel_mps2 == math.inf  # infinity is written and read back
    assert s.robot.max_torque_Nm == 0.1  # the built-ins' torque limit is finite
