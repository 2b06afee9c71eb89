"""The compiled physics (robot.rk4_block through Numba) gives the Python physics' bits, step by step and in runs."""

from __future__ import annotations

import numpy as np
import pytest

from formation import compiled_physics
from formation import scenario as scenario_mod
from formation.robot import rk4_steps_scalar
from formation.simulation import simulate

pytest.importorskip("numba")

FIELDS = ("t", "states", "errors", "t_control", "torques", "u", "S", "rho")


@pytest.fixture
def restore_setting():
    before = compiled_physics.enabled()
    yield
    compiled_physics.enable(before)


def _bits(a) -> np.ndarray:
    return np.ascontiguousarray(np.asarray(a, dtype=float)).view(np.int64)


def test_kernel_equals_the_scalar_physics_bit_for_bit():
    kernel = compiled_physics.kernel()
    rng = np.random.default_rng(7)
    robots, block_len, h = 6, 256, 1e-3
    block = rng.uniform(-2.0, 2.0, size=(robots, block_len, 3))
    rows = block.tolist()
    # the paper's robot (d, r, R, m, I - m d^2) and a TurtleBot3-sized one, perturbed per row
    base = np.array([[0.05, 0.0165, 0.0498, 0.032, 1.2e-5], [0.1, 0.033, 0.08, 1.0, 0.01]])
    for trial in range(60):
        params = base[trial % 2] * rng.uniform(0.8, 1.2, size=(robots, 5))
        states = rng.normal(size=(robots, 5)) * [2.0, 2.0, 4.0, 0.5, 3.0]
        taus = rng.normal(size=(robots, 2)) * 1e-3
        n = int(rng.integers(1, 60))
        pos = int(rng.integers(0, block_len - n))
        got = states.copy()
        kernel(got, taus, block, pos, n, params, h)
        want = [
            rk4_steps_scalar(states[k].tolist(), taus[k].tolist(), rows[k][pos : pos + n], tuple(params[k]), h)
            for k in range(robots)
        ]
        assert np.array_equal(_bits(got), _bits(want)), f"trial {trial}: compiled physics differs from Python's"


@pytest.mark.parametrize(
    ("name", "overrides"),
    [
        ("paper-100hz", {"duration_s": 3.0}),
        ("paper-100hz", {"duration_s": 3.0, "latency_ms": 20.0, "loss": 0.2}),  # deliveries between ticks
        ("turtlebot3", {"duration_s": 4.0}),  # velocity commands: the servo steps one at a time
    ],
)
def test_whole_runs_are_identical_with_and_without_it(restore_setting, name, overrides):
    s = scenario_mod.load(name).with_overrides(**overrides)
    assert compiled_physics.enable(False) is False
    python_run = simulate(s)
    assert compiled_physics.enable(True) is True
    compiled_run = simulate(s)
    for field in FIELDS:
        assert np.array_equal(_bits(getattr(python_run, field)), _bits(getattr(compiled_run, field))), field
    assert python_run.metrics() == compiled_run.metrics()


def test_switched_off_plants_use_the_python_physics(restore_setting):
    from formation.team.plant_core import PlantCore

    compiled_physics.enable(False)
    assert PlantCore(scenario_mod.load("paper"))._compiled is None
    compiled_physics.enable(True)
    assert PlantCore(scenario_mod.load("paper"))._compiled is not None
