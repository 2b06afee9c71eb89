"""A user's own law, named by a module:Class path, runs unchanged in-process and as processes over
Zenoh: the lockstep team with examples/laws/pd_consensus.py equals the in-process simulation."""

from __future__ import annotations

import dataclasses
import math
import os
import sys
from pathlib import Path

import numpy as np
import pytest

from formation import scenario as scenario_mod
from formation.controllers import resolve_law
from formation.simulation import simulate
from formation.tools.launcher.launcher import Launcher
from tests.procs import REPO, Reaper, fresh_namespace, processes_of, read_json

pytestmark = pytest.mark.network

LAW = "pd_consensus:PdConsensus"
EXAMPLES = REPO / "examples" / "laws"


@pytest.fixture
def law_on_path(monkeypatch):
    """The example importable here and in every child (children inherit the environment)."""
    monkeypatch.syspath_prepend(str(EXAMPLES))
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join([str(EXAMPLES), os.environ.get("PYTHONPATH", "")]).rstrip(":"))
    resolve_law.cache_clear()
    yield
    resolve_law.cache_clear()
    sys.modules.pop("pd_consensus", None)


def test_custom_law_in_lockstep_over_zenoh_equals_simulate(law_on_path, tmp_path: Path):
    s = scenario_mod.load("paper-100hz").with_overrides(controller=LAW, duration_s=1.0)
    gains = resolve_law(LAW)[0](k_p=5.0, max_feedback_mps2=3.0)  # not the defaults: the gains must travel
    s = dataclasses.replace(s, gains={**s.gains, LAW: gains})
    out = tmp_path / "run"
    ns = fresh_namespace("custom-law")
    reaper = Reaper()
    reaper.track_namespace(ns)
    launcher = Launcher(s, out, "lockstep", namespace=ns, echo=False)
    try:
        rc = launcher.run()
    finally:
        for c in launcher.children:
            if c.proc is not None and c.proc.poll() is None:
                c.proc.kill()
                c.proc.wait(5)
        reaper.cleanup()
    assert rc == 0, launcher.failure
    assert not processes_of(ns)
    written = scenario_mod.load(out / "scenario.toml")  # what every child read
    assert written.controller == LAW and written.gains[LAW] == gains
    ref = simulate(s)
    want, got = ref.metrics(), read_json(out / "metrics.json")
    assert got["controller"] == LAW and got["samples"] == want["samples"]
    for name, value in want["indices"]["paper"].items():
        assert math.isclose(got["indices"]["paper"][name], value, rel_tol=1e-9, abs_tol=0.0), name
    with np.load(out / "ground_truth.npz") as gt:
        np.testing.assert_allclose(gt["states"], ref.states, rtol=0.0, atol=1e-12)
    # and the clip did something: the same law without it is another run
    unclipped = dataclasses.replace(s, gains={**s.gains, LAW: dataclasses.replace(gains, max_feedback_mps2=math.inf)})
    assert not np.array_equal(simulate(unclipped).states, ref.states)
