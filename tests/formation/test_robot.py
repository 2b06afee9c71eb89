"""Robot model (eqs. 5-14): linearising torques, the reduced dynamics, RK4, parameter checks."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from formation.config import ScenarioError, from_table
from formation.robot import (
    ParamArrays,
    RobotParams,
    derivative,
    head_acceleration,
    head_velocity,
    rk4_step,
    rk4_step_scalar,
    rk4_steps_scalar,
    scalar_params,
    torques_for_acceleration,
)

P = RobotParams()


def random_state(rng: np.random.Generator) -> np.ndarray:
    return np.array(
        [rng.uniform(-2, 2), rng.uniform(-2, 2), rng.uniform(-math.pi, math.pi), rng.uniform(-1, 1), rng.uniform(-6, 6)]
    )


def paper_matrices(theta: float, p: RobotParams):
    """M, J and B of eqs. (5)-(6) as printed, for an independent reduction."""
    c, s = math.cos(theta), math.sin(theta)
    m, d, inertia = p.mass_kg, p.head_offset_m, p.inertia_kgm2
    big_m = np.array([[m, 0, m * d * s], [0, m, -m * d * c], [m * d * s, -m * d * c, inertia]])
    j = np.array([[c, -d * s], [s, d * c], [0, 1]])
    b = np.array([[c, c], [s, s], [p.half_width_m, -p.half_width_m]]) / p.wheel_radius_m
    return big_m, j, b


def test_torques_give_back_the_commanded_head_acceleration():
    rng = np.random.default_rng(10)
    zero = np.zeros(3)
    for _ in range(500):
        state = random_state(rng)
        u = rng.uniform(-5, 5, size=2)
        tau = torques_for_acceleration(state, u, P)
        got = head_acceleration(state, tau, zero, P)
        np.testing.assert_allclose(got, u, rtol=1e-9, atol=1e-9 * np.abs(u).max())


def test_torques_give_back_u_for_other_parameters():
    rng = np.random.default_rng(11)
    p = RobotParams(head_offset_m=-0.1, half_width_m=0.2, wheel_radius_m=0.05, mass_kg=3.0, inertia_kgm2=0.5)
    for _ in range(100):
        state = random_state(rng)
        u = rng.uniform(-5, 5, size=2)
        got = head_acceleration(state, torques_for_acceleration(state, u, p), np.zeros(3), p)
        np.testing.assert_allclose(got, u, rtol=1e-9, atol=1e-12)


def test_derivative_matches_the_papers_matrices():
    # [v', w'] = (J^T M J)^-1 (J^T B tau - J^T Delta); x', y', theta' = J [v, w]
    rng = np.random.default_rng(12)
    for _ in range(200):
        state = random_state(rng)
        tau = rng.uniform(-1e-3, 1e-3, size=2)
        delta = rng.uniform(-0.025, 0.025, size=3)
        big_m, j, b = paper_matrices(state[2], P)
        mbar = j.T @ big_m @ j
        acc = np.linalg.solve(mbar, j.T @ b @ tau - j.T @ delta)
        expected = np.concatenate([j @ state[3:], acc])
        np.testing.assert_allclose(derivative(state, tau, delta, P), expected, rtol=1e-9, atol=1e-9)


def test_disturbance_enters_head_acceleration_as_in_eq_14():
    # delta = -H Mbar^-1 J^T Delta, whatever the torques
    rng = np.random.default_rng(13)
    for _ in range(100):
        state = random_state(rng)
        tau = rng.uniform(-1e-3, 1e-3, size=2)
        delta = rng.uniform(-0.025, 0.025, size=3)
        big_m, j, _ = paper_matrices(state[2], P)
        h = j[:2]
        expected = -h @ np.linalg.solve(j.T @ big_m @ j, j.T @ delta)
        got = head_acceleration(state, tau, delta, P) - head_acceleration(state, tau, np.zeros(3), P)
        np.testing.assert_allclose(got, expected, rtol=1e-7, atol=1e-9)


def test_head_velocity_is_eq_9():
    state = np.array([0.0, 0.0, math.pi / 2, 0.3, 2.0])
    # facing +y: forward speed along +y, yaw moves the head point towards -x by d w
    np.testing.assert_allclose(head_velocity(state, 0.04), [-0.04 * 2.0, 0.3], atol=1e-15)


def _integrate(state, tau, delta, p, h, T):
    for _ in range(int(round(T / h))):
        state = rk4_step(state, tau, delta, p, h)
    return state


def test_rk4_converges_at_fourth_order():
    s0 = np.array([0.1, -0.2, 0.3, 0.2, 1.5])
    tau = np.array([2e-4, -1e-4])
    delta = np.array([0.01, -0.02, 1e-4])
    ref = _integrate(s0, tau, delta, P, 1e-3, 1.0)
    errors = [np.abs(_integrate(s0, tau, delta, P, h, 1.0) - ref).max() for h in (0.05, 0.025, 0.0125)]
    orders = [math.log2(errors[k] / errors[k + 1]) for k in range(2)]
    for p in orders:
        assert 3.7 < p < 4.5, (errors, orders)
    assert errors[-1] < 1e-7


def test_rk4_keeps_a_robot_at_rest_without_inputs():
    s0 = np.array([0.3, -0.1, 1.0, 0.0, 0.0])
    out = _integrate(s0, np.zeros(2), np.zeros(3), P, 1e-3, 0.5)
    assert np.array_equal(out, s0)


def _stacked_params():
    return [
        P,
        dataclasses.replace(P, mass_kg=0.05, head_offset_m=0.03),
        dataclasses.replace(P, inertia_kgm2=3e-4, half_width_m=0.03, wheel_radius_m=0.025),
        dataclasses.replace(P, head_offset_m=-0.02),
    ]


def test_batched_derivative_equals_per_robot_calls():
    rng = np.random.default_rng(14)
    params = _stacked_params()
    states = np.array([random_state(rng) for _ in params])
    tau = rng.uniform(-1e-3, 1e-3, size=(len(params), 2))
    delta = rng.uniform(-0.025, 0.025, size=(len(params), 3))
    batch = derivative(states, tau, delta, ParamArrays.stack(params))
    assert batch.shape == (len(params), 5)
    for k, p in enumerate(params):
        np.testing.assert_allclose(batch[k], derivative(states[k], tau[k], delta[k], p), rtol=1e-14, atol=1e-14)


def test_batched_rk4_and_head_velocity_equal_per_robot_calls():
    rng = np.random.default_rng(15)
    params = _stacked_params()
    arrays = ParamArrays.stack(params)
    states = np.array([random_state(rng) for _ in params])
    tau = rng.uniform(-1e-3, 1e-3, size=(len(params), 2))
    delta = rng.uniform(-0.025, 0.025, size=(len(params), 3))
    batch = rk4_step(states, tau, delta, arrays, 1e-3)
    vel = head_velocity(states, arrays.head_offset_m)
    for k, p in enumerate(params):
        np.testing.assert_allclose(batch[k], rk4_step(states[k], tau[k], delta[k], p, 1e-3), rtol=1e-13, atol=1e-15)
        np.testing.assert_allclose(vel[k], head_velocity(states[k], p.head_offset_m), rtol=1e-14, atol=1e-15)


def test_scalar_rk4_equals_the_array_version_to_rounding():
    # The plant integrates small teams with rk4_step_scalar and large ones with rk4_step: the same
    # operations in the same order, so only the platform's sin/cos could make them differ (by an ulp).
    rng = np.random.default_rng(16)
    params = _stacked_params()
    arrays = ParamArrays.stack(params)
    for _ in range(200):
        states = np.array([random_state(rng) for _ in params])
        tau = rng.uniform(-0.1, 0.1, size=(len(params), 2))
        delta = rng.uniform(-0.025, 0.025, size=(len(params), 3))
        batch = rk4_step(states, tau, delta, arrays, 1e-3)
        rows = [
            rk4_step_scalar(states[k].tolist(), tau[k].tolist(), delta[k].tolist(), scalar_params(p), 1e-3)
            for k, p in enumerate(params)
        ]
        np.testing.assert_allclose(np.array(rows), batch, rtol=1e-15, atol=1e-17)


def test_written_out_rk4_over_several_steps_equals_one_step_at_a_time_exactly():
    # The plant's quiet stretches integrate with rk4_steps_scalar: it must give rk4_step_scalar's bits
    rng = np.random.default_rng(17)
    for p in _stacked_params():
        sp = scalar_params(p)
        for n in (1, 2, 10):
            state = random_state(rng).tolist()
            tau = rng.uniform(-0.1, 0.1, size=2).tolist()
            dists = rng.uniform(-0.025, 0.025, size=(n, 3)).tolist()
            one_at_a_time = state
            for dist in dists:
                one_at_a_time = rk4_step_scalar(one_at_a_time, tau, dist, sp, 1e-3)
            assert rk4_steps_scalar(state, tau, dists, sp, 1e-3) == one_at_a_time


def test_yaw_inertia_is_i_minus_m_d_squared():
    assert P.yaw_inertia == pytest.approx(1.7e-4 - 0.032 * 0.04**2, rel=1e-15)
    assert ParamArrays.stack([P]).yaw_inertia[0] == P.yaw_inertia


# ---------------------------------------------------------------- parameter checks


def test_default_parameters_pass_the_check():
    p = from_table(RobotParams, {}, "where")
    assert p == P


def test_zero_head_offset_is_rejected():
    with pytest.raises(ScenarioError, match=r"where: head_offset_m = 0\.0"):
        from_table(RobotParams, {"head_offset_m": 0.0}, "where")


def test_inertia_equal_to_m_d_squared_is_rejected():
    with pytest.raises(ScenarioError, match=r"where: inertia_kgm2") as info:
        from_table(RobotParams, {"inertia_kgm2": 0.032 * 0.04**2}, "where")
    assert "singular" in str(info.value)


@pytest.mark.parametrize(
    "key, value",
    [
        ("mass_kg", 0.0),
        ("mass_kg", -1.0),
        ("wheel_radius_m", math.inf),
        ("half_width_m", -0.01),
        ("disturbance_bound", -1.0),
        ("max_torque_Nm", 0.0),
    ],
)
def test_impossible_parameters_are_rejected_naming_the_key(key, value):
    with pytest.raises(ScenarioError, match=rf"where: {key} = "):
        from_table(RobotParams, {key: value}, "where")


def test_non_finite_head_offset_is_rejected():
    # every other length is required to be finite; d = inf makes Mbar's yaw entry -inf and eq. (12) 0/inf
    with pytest.raises(ScenarioError, match=r"where: head_offset_m"):
        from_table(RobotParams, {"head_offset_m": math.inf}, "where")
