"""Formation-error indices (eq. 37, Table 1) in the "paper" and "integral" conventions."""

from __future__ import annotations

import math

import numpy as np
import pytest

from formation.metrics import PAPER_TABLE1, indices, settling_time, total_error, total_variation

KEYS = ("ISE", "ITSE", "ITAE", "IAE")


def smooth_E(dt: float, T: float = 15.0) -> np.ndarray:
    t = np.arange(int(round(T / dt))) * dt
    return 2.0 * np.exp(-0.8 * t) + 0.1 + 0.05 * np.sin(t)


def test_total_error_sums_absolute_components_over_followers():
    errors = np.array([[[0.1, -0.2], [-0.3, 0.4], [0.0, -0.5]], [[0.0, 0.0], [1.0, -1.0], [0.25, 0.25]]])
    np.testing.assert_allclose(total_error(errors), [1.5, 2.5])


@pytest.mark.parametrize("dt", [1e-3, 1e-2])
def test_integral_convention_is_sum_times_dt(dt):
    E = smooth_E(dt)
    t = np.arange(E.size) * dt
    got = indices(E, dt)["integral"]
    assert got["ISE"] == pytest.approx(np.sum(E**2) * dt, rel=1e-12)
    assert got["ITSE"] == pytest.approx(np.sum(t * E**2) * dt, rel=1e-12)
    assert got["ITAE"] == pytest.approx(np.sum(t * np.abs(E)) * dt, rel=1e-12)
    assert got["IAE"] == pytest.approx(np.sum(np.abs(E)) * dt, rel=1e-12)


def test_integral_convention_approximates_the_integrals():
    # E = exp(-t): ISE = (1 - e^-2T)/2, IAE = 1 - e^-T, ITAE = 1 - (1 + T) e^-T
    dt, T = 1e-4, 10.0
    t = np.arange(int(round(T / dt))) * dt
    got = indices(np.exp(-t), dt)["integral"]
    assert got["ISE"] == pytest.approx((1 - math.exp(-2 * T)) / 2, rel=1e-3)
    assert got["IAE"] == pytest.approx(1 - math.exp(-T), rel=1e-3)
    assert got["ITAE"] == pytest.approx(1 - (1 + T) * math.exp(-T), rel=1e-3)
    assert got["ITSE"] == pytest.approx(0.25, rel=1e-3)


@pytest.mark.parametrize("dt", [1e-3, 1e-2])
def test_paper_convention_is_integral_over_one_millisecond(dt):
    got = indices(smooth_E(dt), dt)
    for k in KEYS:
        assert got["paper"][k] == pytest.approx(got["integral"][k] / 1e-3, rel=1e-12)
    assert got["paper"]["RMSE"] == got["integral"]["RMSE"]


@pytest.mark.parametrize("dt", [1e-3, 1e-2])
def test_rmse_squared_times_n_is_paper_ise(dt):
    E = smooth_E(dt)
    got = indices(E, dt)
    n = E.size * dt / 1e-3  # 15 000 one-millisecond samples in 15 s
    assert n == pytest.approx(15000)
    assert got["paper"]["RMSE"] ** 2 * n == pytest.approx(got["paper"]["ISE"], rel=1e-12)
    assert got["paper"]["RMSE"] == pytest.approx(math.sqrt(np.mean(E**2)), rel=1e-12)


def test_table1_printed_rmse_and_ise_satisfy_the_convention():
    for row in PAPER_TABLE1.values():
        assert row["RMSE"] ** 2 * 15000 == pytest.approx(row["ISE"], rel=1e-3)


def test_paper_convention_does_not_depend_on_the_sample_rate():
    fast = indices(smooth_E(1e-3), 1e-3)["paper"]
    slow = indices(smooth_E(1e-2), 1e-2)["paper"]
    for k in ("RMSE", *KEYS):
        assert slow[k] == pytest.approx(fast[k], rel=2e-2), k
    # a naive sum over 100 Hz samples would be ten times smaller
    assert np.sum(smooth_E(1e-2) ** 2) < 0.2 * fast["ISE"]


def test_settling_time_is_the_first_time_after_which_E_stays_in_band():
    dt = 0.5
    E = np.array([5.0, 4.0, 0.5, 2.0, 1.0, 0.5, 0.4])
    # index 3 is the last sample above the band; E == band counts as inside
    assert settling_time(E, dt, band=1.0) == pytest.approx(2.0)
    assert settling_time(E, dt, band=0.35) is None  # the last sample is still above
    assert settling_time(E, dt, band=10.0) == 0.0
    assert settling_time(np.array([3.0, 2.0, 1.0]), 0.1, band=1.5) == pytest.approx(0.2)


def test_total_variation():
    u = np.array([[0.0, 1.0], [1.0, 1.0], [-1.0, 0.0]])
    assert total_variation(u) == pytest.approx(1.0 + 0.0 + 2.0 + 1.0)
    assert total_variation(u[:1]) == 0.0
