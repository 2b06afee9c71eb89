"""Small in-process runs written as run directories (2 s of paper-100hz), shared by the analysis tests."""

from __future__ import annotations

from pathlib import Path

import pytest

from formation import scenario as scenario_mod
from formation.simulation import simulate

DURATION_S = 2.0
OUTAGE = """
[[network.outages]]
channel = "share"
sender = 6
receiver = 1
start_s = 0.5
end_s = 1.2
"""


def write_run(out: Path, s: scenario_mod.Scenario, with_scenario: bool = True) -> Path:
    """A run directory as ``formation simulate`` writes it (plus scenario.toml, as ``run`` writes it)."""
    simulate(s).save(out)
    if with_scenario:
        (out / "scenario.toml").write_text(s.to_toml())
    return out


@pytest.fixture(scope="session")
def run_dirs(tmp_path_factory) -> dict[str, Path]:
    """soca-s1, soca-s2, soca-s3, adf-s1, adf-s2, adf-s3 and cut (adfoftsmc, leader link cut 0.5-1.2 s)."""
    root = tmp_path_factory.mktemp("runs")
    base = scenario_mod.load("paper-100hz").with_overrides(duration_s=DURATION_S)
    dirs = {}
    for law, short in (("soca", "soca"), ("adfoftsmc", "adf")):
        for seed in (1, 2, 3):
            name = f"{short}-s{seed}"
            dirs[name] = write_run(root / name, base.with_overrides(controller=law, seed=seed))
    cut_toml = root / "cut.toml"
    cut_toml.write_text(base.to_toml() + OUTAGE)
    dirs["cut"] = write_run(root / "cut", scenario_mod.load(cut_toml))
    return dirs
