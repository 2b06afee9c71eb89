"""Formation laws: closed-loop convergence, the integer-order limit, adaptation, determinism."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from formation.controllers import LAWS, make_law
from formation.controllers.adfoftsmc import Adfoftsmc, AdfoftsmcGains
from formation.controllers.adfoftsmc_paper import AdfoftsmcPaper, PaperGains
from formation.controllers.base import terminal
from formation.controllers.baselines import Dsmc, DsmcGains, Soca, SocaGains
from formation.simulation import simulate

B = 7 / 9

# ---------------------------------------------------------------- closed loop, paper-100hz, 15 s

# final E and the worst E over the last 3 s, as fractions of E(0); SOCA has a disturbance noise floor
BOUNDS = {"soca": 0.25, "dsmc": 0.1, "adfoftsmc": 0.1, "adfoftsmc-paper": 0.1}


@pytest.mark.parametrize("law", list(BOUNDS))
def test_every_law_converges_on_paper_100hz(runs_100hz, law):
    record = runs_100hz(law)
    E = record.E
    assert E.shape == (1500,)
    assert np.all(np.isfinite(E))
    assert E[0] == pytest.approx(2.0255, abs=1e-3)  # the paper's initial positions
    assert E[-1] < BOUNDS[law] * E[0]
    assert E[-300:].max() < BOUNDS[law] * E[0]
    assert np.median(E[-300:]) < 0.5 * E[:300].mean()


def test_leaky_adaptation_stays_within_bounds_in_closed_loop(runs_100hz, paper100):
    rho = runs_100hz("adfoftsmc").rho
    rho_max = paper100.gains["adfoftsmc"].rho_max
    assert rho.min() >= 0.0
    assert rho.max() <= rho_max
    assert rho.max() > 0.1  # the adaptation did something


def test_paper_adaptation_goes_negative_in_closed_loop(runs_100hz):
    rho = runs_100hz("adfoftsmc-paper").rho
    assert rho.min() < 0.0


def _short(paper100, law: str, seed: int):
    return simulate(paper100.with_overrides(controller=law, duration_s=3.0, seed=seed))


def test_same_seed_gives_bitwise_identical_runs(paper100):
    a = _short(paper100, "adfoftsmc", 7)
    b = _short(paper100, "adfoftsmc", 7)
    for name in ("states", "errors", "torques", "u", "S", "rho"):
        assert np.array_equal(getattr(a, name), getattr(b, name)), name


def test_different_seeds_give_different_runs(paper100):
    a = _short(paper100, "adfoftsmc", 7)
    b = _short(paper100, "adfoftsmc", 8)
    assert np.array_equal(a.states[0], b.states[0])  # same start
    assert not np.array_equal(a.states, b.states)
    assert np.abs(a.states[-1, :, :2] - b.states[-1, :, :2]).max() > 1e-6


# ---------------------------------------------------------------- ADFOFTSMC, integer-order limit


def hand_terminal(e: np.ndarray, eps: float) -> tuple[np.ndarray, np.ndarray]:
    """sig^b(e) and its slope, with the documented C1 patch l1 e + l2 sig^2(e) for |e| < eps."""
    l1 = (2 - B) * eps ** (B - 1)
    l2 = (B - 1) * eps ** (B - 2)
    a = np.abs(e)
    inside = a < eps
    value = np.where(inside, l1 * e + l2 * a * e, np.sign(e) * a**B)
    slope = np.where(inside, l1 + 2 * l2 * a, B * np.maximum(a, eps) ** (B - 1))
    return value, slope


def random_inputs(n: int, seed: int):
    rng = np.random.default_rng(seed)
    e = rng.uniform(-0.6, 0.6, size=(n, 2))
    e[::17] *= 1e-4  # some samples inside the terminal patch
    edot = rng.uniform(-0.5, 0.5, size=(n, 2))
    coupling = rng.uniform(-2, 2, size=(n, 2))
    nbr = rng.uniform(0, 1, size=(n, 2))
    return e, edot, coupling, nbr


def test_order_one_equals_the_integer_order_formula(paper100):
    g = dataclasses.replace(paper100.gains["adfoftsmc"], order=1.0)
    h, kappa = 0.01, 2.0
    law = make_law("adfoftsmc", g, kappa, h)
    phi = max(0.05, (g.rho_max + g.eta) * h / (0.5 - g.k_s * h))
    eps = 0.2 * phi
    rho = np.full(2, g.rho0)
    saturated = inside = 0
    for e, edot, coupling, nbr in zip(*random_inputs(400, 30)):
        term, slope = hand_terminal(e, g.terminal_patch)
        S = edot + g.alpha1 * e + g.alpha2 * term
        sat = np.clip(S / phi, -1, 1)
        u = (coupling - (g.alpha1 + g.alpha2 * slope) * edot - g.k_s * S - (rho + g.eta) * sat) / kappa
        out = law.step(e, edot, coupling, nbr)
        np.testing.assert_allclose(out.S, S, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(out.u, u, rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(out.rho, rho, rtol=1e-12, atol=1e-15)
        assert np.array_equal(out.u_shared, out.u)
        saturated += int(np.sum(np.abs(S) > phi))
        inside += int(np.sum(np.abs(S) < phi))
        rho = np.clip(rho + h * g.gamma * (np.maximum(np.abs(S) - eps, 0) - g.leakage * rho), 0, g.rho_max)
    assert saturated > 50 and inside > 50  # both branches of sat() were exercised
    assert rho.max() > 0.5  # and the adaptive gain moved


def _smooth_run(order: float, paper) -> np.ndarray:
    g = dataclasses.replace(paper.gains["adfoftsmc"], order=order)
    h = 1e-3
    law = make_law("adfoftsmc", g, 2.0, h)
    e0, w = np.array([0.4, -0.3]), np.array([2.0, 3.0])
    us = []
    for k in range(2000):
        t = k * h
        e = e0 * np.cos(w * t)  # e'(0) = 0: Caputo's D^a e(0) = 0 agrees with the measured e'
        edot = -e0 * w * np.sin(w * t)
        out = law.step(e, edot, np.array([0.3 * math.sin(t), 0.2]), np.array([0.1, 0.2]))
        us.append(out.u)
    return np.array(us)


def test_fractional_law_is_continuous_at_order_one(paper):
    u1 = _smooth_run(1.0, paper)
    scale = np.abs(u1).max()
    near = np.abs(_smooth_run(0.999, paper) - u1).max() / scale
    far = np.abs(_smooth_run(0.78, paper) - u1).max() / scale
    assert near < 0.05
    assert far > 0.3


# ---------------------------------------------------------------- adaptation laws


def test_leaky_adaptation_is_projected_onto_zero_rho_max():
    g = AdfoftsmcGains(gamma=50.0, rho_max=2.0)
    law = Adfoftsmc(g, 1.0, 0.01)
    big = np.array([3.0, -3.0])
    rhos = []
    for _ in range(200):
        rhos.append(law.step(big, np.zeros(2), np.zeros(2), np.zeros(2)).rho)
    rhos.append(law.rho)
    rhos = np.array(rhos)
    assert rhos.max() == g.rho_max  # reached the cap ...
    assert np.all(rhos <= g.rho_max)  # ... and never passed it
    assert np.all(np.diff(rhos[:, 0]) >= 0)
    # with S inside the dead zone only the leakage acts: rho decays towards 0 and stays >= 0
    law2 = Adfoftsmc(dataclasses.replace(g, order=1.0, leakage=5.0), 1.0, 0.01)
    law2.rho = np.full(2, g.rho_max)
    for _ in range(2000):
        law2.step(np.zeros(2), np.zeros(2), np.zeros(2), np.zeros(2))
        assert np.all(law2.rho >= 0.0)
    assert np.all(law2.rho < 1e-3)


def test_leaky_adaptation_ignores_s_inside_the_dead_zone():
    g = AdfoftsmcGains(order=1.0)
    law = Adfoftsmc(g, 1.0, 0.01)
    s_small = 0.5 * law.eps  # order 1 with e = 0: S = edot
    for _ in range(100):
        law.step(np.zeros(2), np.full(2, s_small), np.zeros(2), np.zeros(2))
    assert np.array_equal(law.rho, np.zeros(2))


@pytest.mark.parametrize("which", ["paper-law", "adfoftsmc-with-paper-adaptation"])
def test_paper_adaptation_goes_negative_when_neighbours_slide_worse(which):
    h, kappa, gamma = 0.01, 2.0, 10.0
    if which == "paper-law":
        law = AdfoftsmcPaper(PaperGains(order=1.0, gamma=gamma), kappa, h)
    else:
        law = Adfoftsmc(AdfoftsmcGains(order=1.0, gamma=gamma, adaptation="paper"), kappa, h)
    e, edot = np.array([0.01, -0.02]), np.array([0.0, 0.01])
    nbr = np.array([5.0, 8.0])  # neighbours' |S_j| large
    expected = np.zeros(2)
    for _ in range(50):
        out = law.step(e, edot, np.zeros(2), nbr)
        expected += h * 2 * gamma * (kappa * np.abs(out.S) - nbr)
    np.testing.assert_allclose(law.rho, expected, rtol=1e-12)
    assert np.all(law.rho < -10.0)


# ---------------------------------------------------------------- the other laws, one step


def test_paper_law_is_u_eq_minus_rho_sign_s_and_shares_u_eq():
    g = PaperGains(order=1.0, rho0=0.7)
    h, kappa = 0.01, 2.0
    law = AdfoftsmcPaper(g, kappa, h)
    for e, edot, coupling, nbr in zip(*random_inputs(50, 31)):
        term, slope = hand_terminal(e, g.terminal_patch)
        S = edot + g.alpha1 * e + g.alpha2 * term
        rho = law.rho.copy()
        u_eq = (coupling - (g.alpha1 + g.alpha2 * slope) * edot) / kappa
        out = law.step(e, edot, coupling, nbr)
        np.testing.assert_allclose(out.S, S, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(out.u_shared, u_eq, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(out.u, u_eq - rho * np.sign(S), rtol=1e-12, atol=1e-12)


def test_soca_step():
    law = Soca(SocaGains(k_p=6.0, k_v=4.0), 2.0, 0.01)
    out = law.step(np.array([0.1, -0.2]), np.array([0.3, 0.1]), np.array([1.0, -1.0]), np.zeros(2))
    np.testing.assert_allclose(out.u, [(1.0 - 0.6 - 1.2) / 2, (-1.0 + 1.2 - 0.4) / 2])
    assert np.array_equal(out.u_shared, out.u)


def test_dsmc_step():
    law = Dsmc(DsmcGains(lam=2.5, k=1.0), 2.0, 0.01)
    e, edot = np.array([0.1, -0.2]), np.array([-0.3, 0.05])
    out = law.step(e, edot, np.array([1.0, -1.0]), np.zeros(2))
    s = edot + 2.5 * e  # [-0.05, -0.45]
    np.testing.assert_allclose(out.S, s)
    np.testing.assert_allclose(out.u, [(1.0 + 0.75 + 1.0) / 2, (-1.0 - 0.125 + 1.0) / 2])


def test_boundary_layer_is_tied_to_the_control_rate():
    g = AdfoftsmcGains()
    phi_1k, eps_1k = g.widths(1e-3)
    phi_100, eps_100 = g.widths(1e-2)
    assert phi_1k == pytest.approx(0.05)
    assert phi_100 == pytest.approx(5.2 * 0.01 / (0.5 - 0.02))
    assert eps_1k == pytest.approx(0.2 * phi_1k) and eps_100 == pytest.approx(0.2 * phi_100)
    assert AdfoftsmcGains(boundary_layer=0.3, dead_zone=0.01).widths(1e-2) == (0.3, 0.01)


def test_terminal_term_is_odd_real_and_c1_at_the_patch():
    patch = 1e-3
    e = np.array([-0.5, 0.5])
    value, slope = terminal(e, B, patch)
    np.testing.assert_allclose(value, [-(0.5**B), 0.5**B])
    np.testing.assert_allclose(slope, [B * 0.5 ** (B - 1)] * 2)
    lo_v, lo_s = terminal(np.array([patch * (1 - 1e-9), -patch * (1 - 1e-9)]), B, patch)
    hi_v, hi_s = terminal(np.array([patch * (1 + 1e-9), -patch * (1 + 1e-9)]), B, patch)
    np.testing.assert_allclose(lo_v, hi_v, rtol=1e-6)
    np.testing.assert_allclose(lo_s, hi_s, rtol=1e-6)
    v0, s0 = terminal(np.zeros(2), B, patch)
    assert np.array_equal(v0, np.zeros(2)) and np.all(np.isfinite(s0))


def test_law_registry():
    assert set(LAWS) == {"soca", "dsmc", "adfoftsmc", "adfoftsmc-paper"}
    for name, (gains_cls, law_cls) in LAWS.items():
        law = make_law(name, gains_cls(), 2.0, 0.01)
        assert isinstance(law, law_cls) and law.name == name and law.kappa == 2.0


def test_an_effort_budget_caps_every_laws_acceleration():
    import dataclasses as _dc

    from formation import scenario as _sc
    from formation.simulation import simulate as _simulate

    for law in ("soca", "dsmc", "adfoftsmc", "adfoftsmc-paper"):
        s = _sc.load("paper-100hz").with_overrides(controller=law, duration_s=3.0)
        free = _simulate(s)
        capped = _simulate(_dc.replace(s, agent=_dc.replace(s.agent, max_accel_mps2=2.0)))
        assert np.linalg.norm(free.u, axis=-1).max() > 2.0  # the cap has something to do
        assert np.linalg.norm(capped.u, axis=-1).max() <= 2.0 + 1e-12
        assert sum(d.get("saturated_steps", 0) for d in capped.extra["faults"].values()) > 0
