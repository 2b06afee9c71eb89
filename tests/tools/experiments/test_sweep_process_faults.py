"""``formation sweep`` over process-fault variants: the spec's expansion, the refusal in-process and
in lockstep, and one wall-clock networked point whose fault really happens."""

from __future__ import annotations

import json
import textwrap

import pytest

from formation import scenario as scenario_mod
from formation.config import ScenarioError
from formation.tools.experiments.sweep import load_spec, point_scenario, run_sweep

VARIANTS = """
    base = "paper-100hz"
    duration_s = {duration}
    controllers = ["dsmc"]
    seeds = [1]

    [[process_faults]]
    name = "none"
    faults = []

    [[process_faults]]
    name = "freeze-3"
    faults = [{{ role = "agent/3", at_s = 0.5, action = "freeze", duration_s = 0.3 }}]
"""


def write(tmp_path, text, name="spec.toml"):
    p = tmp_path / name
    p.write_text(textwrap.dedent(text))
    return p


def test_each_grid_point_runs_once_per_variant_with_its_faults(tmp_path):
    spec = load_spec(write(tmp_path, VARIANTS.format(duration=2.0)))
    points = spec.points()
    assert [p.process_faults for p in points] == ["none", "freeze-3"]
    assert len({p.id for p in points}) == 2 and "pf-freeze-3" in points[1].id
    base = scenario_mod.load(spec.base)
    none, freeze = (point_scenario(base, spec, p) for p in points)
    assert none.process_faults == ()
    (fault,) = freeze.process_faults
    assert (fault.role, fault.at_s, fault.action, fault.duration_s) == ("agent/3", 0.5, "freeze", 0.3)
    assert "[[process_faults]]" in freeze.to_toml()  # a resumed sweep tells the variants apart


@pytest.mark.parametrize(
    "variants, message",
    [
        ('[[process_faults]]\nname = "x"\nfaults = [{ role = "agent/9", at_s = 1.0, action = "kill" }]', "agent/9"),
        ('[[process_faults]]\nname = "x"\nfaults = [{ role = "agent/3", at_s = 1.0, action = "nap" }]', "nap"),
        ('[[process_faults]]\nname = "x"\n', "needs name and faults"),
        ('[[process_faults]]\nname = "a b"\nfaults = []', "letters, digits"),
        ('[[process_faults]]\nname = "x"\nfaults = []\n[[process_faults]]\nname = "x"\nfaults = []', "another"),
    ],
)
def test_a_bad_variant_is_one_line_naming_the_file(tmp_path, variants, message):
    path = write(tmp_path, 'base = "paper-100hz"\ncontrollers = ["dsmc"]\n' + variants)
    with pytest.raises(ScenarioError) as info:
        load_spec(path)
    text = str(info.value)
    assert str(path) in text and message in text and "\n" not in text


def test_in_process_and_lockstep_sweeps_refuse_process_faults(tmp_path):
    spec = write(tmp_path, VARIANTS.format(duration=0.5))
    for networked in (False, True):
        with pytest.raises(ScenarioError, match=r"variants need --clock wall") as info:
            run_sweep(spec, tmp_path / "out", networked=networked)
        assert "\n" not in str(info.value)
    assert not (tmp_path / "out" / "runs").exists()  # nothing ran


def test_a_base_scenarios_process_faults_are_refused_in_process_not_ignored(tmp_path):
    base = scenario_mod.load("paper-100hz").to_toml()
    base += '\n[[process_faults]]\nrole = "agent/2"\nat_s = 0.2\naction = "freeze"\nduration_s = 0.1\n'
    (tmp_path / "base.toml").write_text(base)
    spec = write(tmp_path, 'base = "base.toml"\nduration_s = 0.5\ncontrollers = ["dsmc"]\n')
    with pytest.raises(ScenarioError, match=r"base scenario's \[\[process_faults\]\] .* need --clock wall"):
        run_sweep(spec, tmp_path / "out")


@pytest.mark.network
def test_one_wall_clock_point_with_a_frozen_agent(tmp_path, capsys):
    spec = write(
        tmp_path,
        VARIANTS.format(duration=2.0).replace('name = "none"\n    faults = []\n\n    [[process_faults]]\n', ""),
    )
    assert [p.process_faults for p in load_spec(spec).points()] == ["freeze-3"]
    assert run_sweep(spec, tmp_path / "out", clock="wall") == 0
    (point,) = load_spec(spec).points()
    m = json.loads((tmp_path / "out" / "runs" / point.id / "metrics.json").read_text())
    kinds = [(e.get("kind"), e.get("role")) for e in m["events"]]
    assert ("process_freeze", "agent/3") in kinds and ("process_resume", "agent/3") in kinds, kinds
    rows = (tmp_path / "out" / "results.csv").read_text().splitlines()
    assert "process_faults" in rows[0].split(",") and ",freeze-3," in rows[1]
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert summary["groups"][0]["process_faults"] == "freeze-3"
