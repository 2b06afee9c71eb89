"""[[process_faults]] in scenario files: strict reading, round trip; and the other new scenario checks."""

from __future__ import annotations

import pytest

from formation import scenario as sc
from formation.config import ScenarioError
from formation.process_faults import ProcessFault

BASE = sc.load("paper-100hz").to_toml()


def _load(tmp_path, extra: str, text: str = BASE):
    path = tmp_path / "s.toml"
    path.write_text(text + extra)
    return sc.load(path)


def test_process_faults_are_read_sorted_and_written_back(tmp_path):
    s = _load(
        tmp_path,
        '\n[[process_faults]]\nrole = "leader"\nat_s = 3.0\naction = "freeze"\nduration_s = 0.5\n'
        '\n[[process_faults]]\nrole = "agent/3"\nat_s = 1.0\naction = "kill"\nrestart = true\n',
    )
    assert s.process_faults == (
        ProcessFault("agent/3", 1.0, "kill", 1.0, True),
        ProcessFault("leader", 3.0, "freeze", 0.5, False),
    )
    assert s.process_faults[0].end_s == 2.0
    again = _load(tmp_path, "", s.to_toml())
    assert again.process_faults == s.process_faults


@pytest.mark.parametrize(
    "row, fragment",
    [
        ('role = "agent/9"\nat_s = 1.0\naction = "kill"', "not a role of the team"),
        ('role = "plant"\nat_s = 1.0\naction = "kill"', "not a role of the team"),
        ('role = "agent/3"\nat_s = 1.0\naction = "pause"', "unknown action"),
        ('role = "agent/3"\nat_s = -1.0\naction = "kill"', "must be >= 0"),
        ('role = "agent/3"\nat_s = 1.0\naction = "kill"\nduration_s = 0.0', "must be > 0"),
        ('role = "agent/3"\nat_s = 1.0\naction = "freeze"\nrestart = true', "only a killed process is restarted"),
        ('role = "agent/3"\nat_s = 1.0\naction = "kill"\nwhen = 2', "unknown key"),
        ('at_s = 1.0\naction = "kill"', "missing required key 'role'"),
    ],
)
def test_bad_process_faults_are_refused_naming_the_key(tmp_path, row, fragment):
    with pytest.raises(ScenarioError, match="process_faults") as exc:
        _load(tmp_path, f"\n[[process_faults]]\n{row}\n")
    assert fragment in str(exc.value)


def test_overlapping_faults_of_one_role_are_refused(tmp_path):
    rows = (
        '\n[[process_faults]]\nrole = "agent/3"\nat_s = 1.0\naction = "freeze"\nduration_s = 2.0\n'
        '\n[[process_faults]]\nrole = "agent/3"\nat_s = 2.0\naction = "kill"\n'
    )
    with pytest.raises(ScenarioError, match="overlaps process_faults"):
        _load(tmp_path, rows)


def test_a_rate_above_the_sane_bound_is_refused(tmp_path):
    with pytest.raises(ScenarioError, match="above 100000 Hz"):
        _load(tmp_path, "", BASE.replace("physics_hz = 1000", "physics_hz = 1000000"))


def test_two_robots_at_the_same_initial_position_are_refused(tmp_path):
    text = BASE.replace("initial_pose = [-0.25, 0.5, 0.0]", "initial_pose = [0.1, 0.4, 1.0]", 1)
    with pytest.raises(ScenarioError, match="robot 2 starts at the same position as followers"):
        _load(tmp_path, "", text)


def test_a_non_finite_offset_is_refused(tmp_path):
    text = BASE.replace("offset_m = [-0.125, 0.2165]", "offset_m = [inf, 0.2165]", 1)
    with pytest.raises(ScenarioError, match="offset_m.*must be finite"):
        _load(tmp_path, "", text)
