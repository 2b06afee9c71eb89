"""reproduce's table: the paper's columns only beside the paper's experiment, and the sampling stated."""

from __future__ import annotations

import dataclasses

import pytest

from formation import scenario as scenario_mod
from formation.tools.experiments.reproduce import CONTROLLERS, is_papers_team, markdown, table
from formation.tools.experiments.scenario_gen import team


def _results() -> dict:
    idx = {"RMSE": 0.5, "ISE": 1000.0, "ITSE": 100.0, "ITAE": 200.0, "IAE": 900.0}
    m = {
        "indices": {"paper": idx, "integral": idx},
        "final_E": 0.1,
        "settling_time_s": 3.0,
        "max_abs_u_mps2": 4.0,
        "u_total_variation_mps2": 100.0,
        "max_abs_torque_Nm": 1.0,
    }
    return {c: m for c in CONTROLLERS}


@pytest.mark.parametrize("name", ["paper", "paper-100hz"])
def test_the_papers_experiment_gets_table_1_beside(name):
    s = scenario_mod.load(name)
    assert is_papers_team(s)
    text = markdown(table(_results()), s, 1.0 / s.rates.sensor_hz)
    assert text.startswith("# Table 1 reproduced") and "| soca | paper |" in text


def test_another_team_gets_no_paper_columns_and_its_own_rate():
    s = team(9, control_hz=100)
    assert not is_papers_team(s)
    text = markdown(table(_results()), s, 0.01)
    assert "Table 1 reproduced" not in text and "| paper |" not in text and "(1." not in text
    assert "E sampled at 100 Hz; converted: integral / 1 ms" in text


def test_the_paper_cut_short_is_not_table_1():
    s = scenario_mod.load("paper").with_overrides(duration_s=5.0)
    assert not is_papers_team(s)
    assert not is_papers_team(dataclasses.replace(scenario_mod.load("paper"), followers=team(5).followers))
