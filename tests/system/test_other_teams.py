"""Nothing assumes six robots, the paper's graph or its rates."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from formation.simulation import simulate
from formation.tools.experiments.scenario_gen import team
from formation.tools.launcher.launcher import Launcher


def test_a_generated_team_of_ten_with_cycles_converges_in_process():
    s = team(9, seed=4).with_overrides(duration_s=12.0, controller="adfoftsmc")
    # make followers 2 and 3 hear each other too: a cycle, so the Jacobi coupling really iterates
    fs = [dataclasses.replace(f, hears=(*f.hears, 3 if f.id == 2 else 2)) if f.id in (2, 3) else f for f in s.followers]
    s = dataclasses.replace(s, followers=tuple(fs))
    assert len(s.robot_ids) == 10
    assert 3 in s.follower(2).hears and 2 in s.follower(3).hears
    rec = simulate(s)
    assert rec.E[-100:].max() < 0.15 * rec.E[0]


@pytest.mark.network
def test_odd_rates_and_a_small_team_run_networked_in_lockstep_exactly(tmp_path):
    """Three robots; physics 600 Hz, control 100 Hz, sensors 150 Hz (not a multiple: the plant's clock
    message paces the controllers), shares 50 Hz (every other tick)."""
    base = team(2, seed=2)
    rates = dataclasses.replace(base.rates, physics_hz=600, control_hz=100, sensor_hz=150, share_hz=50)
    s = dataclasses.replace(base, rates=rates).with_overrides(duration_s=2.0, controller="dsmc")
    launcher = Launcher(s, tmp_path, "lockstep", echo=False, extra_args={"monitor": ["--no-rerun"]})
    assert launcher.run() == 0, launcher.failure
    m = json.loads((tmp_path / "metrics.json").read_text())
    ref = simulate(s)
    assert m["samples"] == 300  # 2 s at 150 Hz
    for k, v in ref.metrics()["indices"]["paper"].items():
        assert m["indices"]["paper"][k] == pytest.approx(v, rel=1e-9)
    assert np.array_equal(np.load(tmp_path / "ground_truth.npz")["states"], ref.states)
