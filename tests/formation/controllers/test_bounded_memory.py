"""The bounded fractional memory against the full one, in the law and in a whole run."""

from __future__ import annotations

import dataclasses

import pytest

from formation import scenario as scenario_mod
from formation.config import ScenarioError
from formation.metrics import INDICES
from formation.simulation import simulate


def with_memory(s, law: str, **changes):
    gains = dict(s.gains)
    gains[law] = dataclasses.replace(gains[law], **changes)
    return dataclasses.replace(s, gains=gains, controller=law)


@pytest.mark.parametrize("law", ["adfoftsmc", "adfoftsmc-paper"])
def test_bounded_memory_gives_the_full_memorys_indices_within_half_a_percent(law):
    base = scenario_mod.load("paper-100hz").with_overrides(duration_s=15.0, seed=1)
    full = simulate(with_memory(base, law)).metrics()
    bounded = simulate(with_memory(base, law, memory="bounded")).metrics()
    for conv in ("paper", "integral"):
        for k in INDICES:
            a, b = full["indices"][conv][k], bounded["indices"][conv][k]
            assert b == pytest.approx(a, rel=5e-3), (conv, k)
    assert full["indices"]["paper"]["ISE"] != bounded["indices"]["paper"]["ISE"]  # really a different memory


def test_a_bounded_memory_with_a_window_is_refused_naming_the_key(tmp_path, paper_text):
    text = paper_text.replace("[gains.adfoftsmc]", '[gains.adfoftsmc]\nmemory = "bounded"\nmemory_s = 2.0', 1)
    path = tmp_path / "s.toml"
    path.write_text(text)
    with pytest.raises(ScenarioError, match="memory = 'bounded': a bounded memory keeps the whole past"):
        scenario_mod.load(str(path))
