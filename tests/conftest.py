"""Shared fixtures: the built-in scenarios, the paper scenario's text, cached simulation runs."""

from __future__ import annotations

import pytest

from formation import scenario as scenario_mod
from formation.simulation import simulate

LAW_NAMES = ("soca", "dsmc", "adfoftsmc", "adfoftsmc-paper")


@pytest.fixture(scope="session")
def paper():
    return scenario_mod.load("paper")


@pytest.fixture(scope="session")
def paper100():
    return scenario_mod.load("paper-100hz")


@pytest.fixture(scope="session")
def paper_text() -> str:
    return scenario_mod.read_text("paper")[0]


@pytest.fixture(scope="session")
def runs_100hz(paper100):
    """15 s runs of every law on paper-100hz (seed 1), computed once per session on demand."""
    cache: dict[str, object] = {}

    def get(law: str):
        if law not in cache:
            cache[law] = simulate(paper100.with_overrides(controller=law, duration_s=15.0, seed=1))
        return cache[law]

    return get
