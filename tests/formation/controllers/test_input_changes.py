"""A change of the input set after start does not become a spike in u (the Caputo memory restarts).

Under latency a follower's inputs may become usable at different ticks; e_i then jumps by the new
input's term, and without the restart the L1 scheme multiplies that jump by h^-a / Gamma(2-a)
(about 39 at 100 Hz).
"""

from __future__ import annotations

import dataclasses
import tomllib

import numpy as np
import pytest

from formation import scenario as sc
from formation.controllers import make_law
from formation.controllers.adfoftsmc import AdfoftsmcGains
from formation.controllers.adfoftsmc_paper import PaperGains
from formation.simulation import simulate
from formation.tools.experiments.scenario_gen import team

H = 0.01


def _cyclic_team(late_ms: float) -> sc.Scenario:
    """8 followers, each row a 2-cycle; 20 ms on every share link, ``late_ms`` on the links closing a cycle."""
    s = team(8)
    specs = list(s.followers)
    ids = [f.id for f in specs]
    for k in range(0, len(specs) - 1, 2):  # the first of each row also hears the second: a cycle
        specs[k] = dataclasses.replace(specs[k], hears=(*specs[k].hears, ids[k + 1]))
    s = dataclasses.replace(s, followers=tuple(specs), controller="adfoftsmc")
    text = s.with_overrides(duration_s=0.5, latency_ms=20.0).to_toml()
    for k in range(0, len(ids) - 1, 2):
        text += f'\n[[network.links]]\nchannel = "share"\nsender = {ids[k + 1]}\nreceiver = {ids[k]}\n'
        text += f"delay_ms = {late_ms}\n"
    return sc.parse(tomllib.loads(text), "cyclic-8")


def _peak_u(s: sc.Scenario) -> float:
    record = simulate(s)
    return float(np.linalg.norm(np.asarray(record.u), axis=2).max())


def test_a_late_input_on_a_cyclic_team_gives_no_start_up_spike():
    together = _peak_u(_cyclic_team(late_ms=20.0))  # every input usable from the same tick
    late = _peak_u(_cyclic_team(late_ms=30.0))  # the cycle-closing input one tick later
    # before the restart: 30.0 m/s^2 against 2.45; with it: 3.19
    assert together < 4.0
    assert late < 1.5 * together, (late, together)


@pytest.mark.parametrize("name,gains", [("adfoftsmc", AdfoftsmcGains()), ("adfoftsmc-paper", PaperGains())])
def test_the_law_restarts_its_memory_when_the_number_of_inputs_changes(name, gains):
    def run(kappa_after: float) -> tuple[float, object]:
        law = make_law(name, gains, 1.0, H)
        e, edot = np.array([0.2, -0.1]), np.zeros(2)
        for _ in range(20):
            law.kappa = 1.0
            law.step(e, edot, np.zeros(2), np.zeros(2))
        law.kappa = kappa_after  # a second input arrives: e jumps by its term
        out = law.step(e + np.array([0.3, 0.2]), edot, np.zeros(2), np.zeros(2))
        return float(np.abs(out.S).max()), law

    s_same, law_same = run(1.0)  # the same jump with no change of inputs: what the L1 scheme makes of it
    s_new, law_new = run(2.0)
    assert law_same.memory_restarts == 0 and law_new.memory_restarts == 1
    assert s_same > 10.0  # 39 x 0.3 on the x axis, plus the proportional terms
    assert s_new < 1.5  # alpha1 e + alpha2 sig^b(e) of the new error only


def test_clean_start_does_not_restart_the_memory(paper100):
    law = make_law("adfoftsmc", paper100.gains["adfoftsmc"], 2.0, H)
    for _ in range(5):
        law.kappa = 2.0
        law.step(np.array([0.1, 0.1]), np.zeros(2), np.zeros(2), np.zeros(2))
    assert law.memory_restarts == 0
