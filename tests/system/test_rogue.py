"""A rogue peer on a plain (loopback, unauthenticated) run: every forgery of the threat model is refused
by the receivers' plausibility checks, counted per reason and sender, and changes nothing.

The rogue (tests/system/rogue.py) listens on a port of its own and every child connects to it too, so
it has a direct link to each process from the start (it checks that: it hears every role). Lockstep:
the ground truth is bit-identical to ``simulate`` of the run's scenario, which is what a clean
lockstep run gives (tests/system/test_team.py). Wall clock: the run ends ok and converges."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from formation import scenario as scenario_mod
from formation.net.bus import make_config
from formation.simulation import simulate
from formation.tools.launcher.launcher import Launcher
from tests.procs import Reaper, free_port, fresh_namespace, processes_of, read_json

from .rogue import Rogue

pytestmark = pytest.mark.network

CONVERGED_E = 0.5  # m: a 5 s wall-clock run of paper-100hz ends near 0.15 m


@pytest.fixture
def reaper():
    r = Reaper()
    try:
        yield r
    finally:
        r.cleanup()


def expected_refusals(s) -> dict[str, dict[str, set[str]]]:
    """Per process (diag file name), sender -> reasons the rogue's forgeries must be refused for."""
    ctl = {"agent/2": {"wrong_sender"}, "launcher": {"bad_start"}}  # every process hears ctl/*
    first = s.followers[0].id
    want = {"plant": {**ctl}, "leader": {**ctl}}
    for f in s.followers:
        got = {k: set(v) for k, v in ctl.items()}
        if s.leader.id in f.hears:  # the share on the leader's key from agent 2
            got["agent/2"].add("wrong_sender")
        if first in f.hears:  # a share of the first follower claiming agent/3
            got.setdefault("agent/3", set()).add("wrong_sender")
        if f.id == 3:  # robot 3's sample from the future
            got["plant"] = {"future_step"}
        want[f"agent-{f.id}"] = got
    want["monitor"] = {**ctl, "agent/3": {"wrong_sender"}, "plant": {"future_step"}}
    return want


def refusals(out: Path, s) -> dict[str, dict[str, dict[str, int]]]:
    got = {name: read_json(out / "diag" / f"{name}.json")["rejected_by_sender"] for name in ("plant", "leader")}
    for f in s.followers:
        got[f"agent-{f.id}"] = read_json(out / "diag" / f"agent-{f.id}.json")["rejected_by_sender"]
    got["monitor"] = read_json(out / "metrics.json")["monitor"]["rejected_by_sender"]
    return got


def assert_refused_as_expected(got: dict, want: dict) -> None:
    for name, senders in want.items():
        reasons = {sender: set(c) for sender, c in got[name].items()}
        assert reasons == senders, f"{name} refused {got[name]}, expected {senders}"
        assert all(n > 0 for c in got[name].values() for n in c.values())


def run_with_rogue(s, clock: str, out: Path, reaper: Reaper) -> tuple[int, Launcher, Rogue]:
    ns = fresh_namespace(f"rogue-{clock}")
    reaper.track_namespace(ns)
    port = free_port()
    rogue = Rogue(make_config([f"tcp/127.0.0.1:{port}"], []), ns, s, clock).start()
    try:
        mine = ["--connect", f"tcp/127.0.0.1:{port}"]
        extra = {role: mine for role in ("plant", "leader", "agent", "monitor")}
        launcher = Launcher(s, out, clock, namespace=ns, echo=False, extra_args=extra)
        try:
            rc = launcher.run()
        finally:
            for c in launcher.children:
                if c.proc is not None and c.proc.poll() is None:
                    c.proc.kill()
                    c.proc.wait(5)
    finally:
        rogue.close()
    assert not rogue.errors, rogue.errors
    assert not processes_of(ns)
    return rc, launcher, rogue


@pytest.mark.parametrize("clock", ["lockstep", "wall"])
def test_every_forgery_of_a_rogue_peer_is_refused_counted_and_changes_nothing(clock, tmp_path, reaper):
    s = scenario_mod.load("paper-100hz").with_overrides(duration_s=2.0 if clock == "lockstep" else 4.0, seed=3)
    rc, launcher, rogue = run_with_rogue(s, clock, tmp_path, reaper)
    assert rc == 0, launcher.failure
    team = {"plant", "leader", *(f"agent/{f.id}" for f in s.followers)}
    assert team <= rogue.heard, f"the rogue had no direct link to {sorted(team - rogue.heard)}"
    assert rogue.sent_during_run >= 7 * 10, rogue.sent  # ten rounds of every forgery, at least
    assert rogue.sent["start with no roles"] >= 1 and rogue.sent["start 25 s in the past"] >= 1
    m = read_json(tmp_path / "metrics.json")
    assert m["run"]["exit"] == "ok"
    assert_refused_as_expected(refusals(tmp_path, s), expected_refusals(s))
    if clock == "lockstep":
        ref = simulate(scenario_mod.load(tmp_path / "scenario.toml"))
        with np.load(tmp_path / "ground_truth.npz") as gt:
            assert np.array_equal(gt["states"], ref.states), "the rogue changed the trajectory"
            assert np.array_equal(gt["time"], ref.t)
    else:
        assert m["final_E"] < CONVERGED_E, m["final_E"]
        plant = read_json(tmp_path / "diag" / "plant.json")
        assert plant["commands_stale"]["3"] == 0  # the forged commands for robot 3 were never applied
    assert not reaper.survivors()
