"""Network faults in the team as processes over Zenoh: a lockstep run with faults equals the in-process
simulation with the same faults and seed (indices, ground truth and the per-link fault counters), the
injected delay shows up in a wall-clock run's input ages, and a scheduled outage stops and resumes a
follower the same way in both. Every process a test causes is ended by its pid (the Reaper), and each
test asserts that none is left."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from formation import scenario as scenario_mod
from formation.faults import NetworkSpec, Outage
from formation.simulation import simulate
from formation.tools.launcher.launcher import Launcher
from tests.procs import Reaper, fresh_namespace, processes_of, read_json

pytestmark = pytest.mark.network

SEED = 5  # not the scenario's own (1): the seed must reach every process through DIR/scenario.toml
COUNTERS = ("sent", "delivered", "dropped_random", "dropped_burst", "dropped_outage", "duplicated", "reordered")
LATENCY_MS = 30.0
AGE_EPS_MS = 1e-6  # ages are differences of float instants (e.g. 29.999999999999996 ms for 30 ms)
FOLLOWERS = (1, 2, 3, 4, 5)


def _paper(**overrides):
    return scenario_mod.load("paper-100hz").with_overrides(**overrides)


def _bursts(s):
    """Gilbert-Elliott bursts, duplication and reordering on the share links; a delay on actuation."""
    net = s.network
    share = dataclasses.replace(net.share, ge_p=0.1, ge_r=0.3, duplicate=0.1, reorder=0.2, delay_ms=15.0)
    actuation = dataclasses.replace(net.actuation, delay_ms=3.0)
    return dataclasses.replace(s, network=dataclasses.replace(net, share=share, actuation=actuation))


def _outage(s):
    """Cut the leader's link to robot 1 for messages sent in [1.0, 2.5) s."""
    cut = Outage(start_s=1.0, end_s=2.5, channel="share", sender=6, receiver=1)
    return dataclasses.replace(s, network=dataclasses.replace(s.network, outages=(cut,)))


SETTINGS = {
    "delay-jitter-loss": lambda: _paper(duration_s=2.0, seed=SEED).with_overrides(
        latency_ms=20.0, jitter_ms=5.0, loss=0.2
    ),
    "bursts-dup-reorder": lambda: _bursts(_paper(duration_s=2.0, seed=SEED)),
    "outage": lambda: _outage(_paper(duration_s=3.5, seed=SEED)),
}


def _end_children(launcher: Launcher) -> None:
    """An in-process launcher reaps its children itself; this ends, by pid, any it left because it raised."""
    for c in launcher.children:
        if c.proc is not None and c.proc.poll() is None:
            c.proc.kill()
            c.proc.wait(5)


def _run(s, out: Path, clock: str, reaper: Reaper, tag: str) -> tuple[int, Launcher]:
    ns = fresh_namespace(tag)
    reaper.track_namespace(ns)
    launcher = Launcher(s, out, clock, namespace=ns, echo=False)
    try:
        rc = launcher.run()
    finally:
        _end_children(launcher)
    assert not processes_of(ns), f"processes of {ns} left after the run"
    return rc, launcher


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """Lockstep runs (the launcher in-process) of each fault setting with the simulation of the same
    scenario, each made once per module: name -> (rc, out, launcher, simulation record)."""
    reaper = Reaper()
    done: dict[str, tuple[int, Path, Launcher, object]] = {}

    def get(name: str):
        if name not in done:
            s = SETTINGS[name]()
            out = tmp_path_factory.mktemp(f"faults-{name}")
            rc, launcher = _run(s, out, "lockstep", reaper, f"flt-{name[:6]}")
            done[name] = (rc, out, launcher, simulate(s))
            assert not reaper.survivors()
        return done[name]

    try:
        yield get
    finally:
        reaper.cleanup()


def _assert_equals_simulation(out: Path, ref) -> None:
    want = ref.metrics()
    got = read_json(out / "metrics.json")
    assert got["seed"] == SEED and got["samples"] == want["samples"]
    assert set(got["indices"]["paper"]) == set(want["indices"]["paper"])
    for name, value in want["indices"]["paper"].items():
        assert math.isclose(got["indices"]["paper"][name], value, rel_tol=1e-9, abs_tol=0.0), (
            f"index {name} = {got['indices']['paper'][name]!r}, simulation {value!r}"
        )
    assert math.isclose(got["final_E"], want["final_E"], rel_tol=1e-9, abs_tol=0.0)
    with np.load(out / "ground_truth.npz") as gt:
        assert gt["states"].shape == ref.states.shape
        assert np.array_equal(gt["states"], ref.states), "ground truth differs from the simulation"
        assert np.array_equal(gt["time"], ref.t)


def _sim_links(ref) -> dict[str, dict]:
    links: dict[str, dict] = {}
    for diag in ref.extra["faults"].values():
        links.update(diag.get("links") or {})
    return links


# ---------------------------------------------------------------- 1. lockstep with faults == simulation


@pytest.mark.parametrize("name", ["delay-jitter-loss", "bursts-dup-reorder"])
def test_lockstep_run_with_faults_equals_simulation(name, runs):
    rc, out, launcher, ref = runs(name)
    assert rc == 0, launcher.failure
    assert all(c.proc.returncode == 0 for c in launcher.children)
    _assert_equals_simulation(out, ref)
    # the faults did act: the run is not the fault-free one
    clean = simulate(dataclasses.replace(ref.scenario, network=NetworkSpec()))
    assert not np.array_equal(clean.states, ref.states)


def test_the_configured_faults_happen_in_the_networked_run(runs):
    links_a = read_json(runs("delay-jitter-loss")[1] / "metrics.json")["network"]["links"]
    links_b = read_json(runs("bursts-dup-reorder")[1] / "metrics.json")["network"]["links"]
    share_a = [c for k, c in links_a.items() if k.startswith("share:")]
    share_b = [c for k, c in links_b.items() if k.startswith("share:")]
    assert len(share_a) == len(share_b) == 6
    assert sum(c["dropped_random"] for c in share_a) > 0 and all(c["dropped_burst"] == 0 for c in share_a)
    assert all(15.0 < c["delay_mean_ms"] < 25.0 for c in share_a), share_a
    assert sum(c["dropped_burst"] for c in share_b) > 0 and all(c["dropped_random"] == 0 for c in share_b)
    assert sum(c["duplicated"] for c in share_b) > 0 and sum(c["reordered"] for c in share_b) > 0
    actuation = {k: c for k, c in links_b.items() if k.startswith("actuation:")}
    assert len(actuation) == 6
    assert all(
        c["delayed"] == c["delivered"] > 0 and c["delay_mean_ms"] == pytest.approx(3.0) for c in actuation.values()
    )


@pytest.mark.parametrize("name", ["delay-jitter-loss", "bursts-dup-reorder"])
def test_lockstep_link_counters_equal_simulation(name, runs):
    rc, out, launcher, ref = runs(name)
    assert rc == 0, launcher.failure
    got = read_json(out / "metrics.json")["network"]["links"]
    want = _sim_links(ref)
    assert set(got) == set(want)
    diffs = [
        f"{link}: {key} networked {got[link][key]}, simulation {want[link][key]}"
        for link in sorted(want)
        for key in COUNTERS
        if got[link][key] != want[link][key]
    ]
    assert not diffs, "per-link fault counters differ:\n" + "\n".join(diffs)


# ---------------------------------------------------------------- 2. wall clock: the injected delay


@pytest.fixture(scope="module")
def wall_runs(tmp_path_factory):
    """Two 4 s wall-clock runs of paper-100hz: without faults and with --latency-ms 30."""
    reaper = Reaper()
    done = {}
    try:
        for name, latency in (("clean", None), ("delayed", LATENCY_MS)):
            out = tmp_path_factory.mktemp(f"wall-{name}")
            rc, launcher = _run(_paper(duration_s=4.0, latency_ms=latency), out, "wall", reaper, f"wall-{name}")
            done[name] = (rc, out, launcher)
        assert not reaper.survivors()
        yield done
    finally:
        reaper.cleanup()


def _ages_p50(out: Path) -> dict[tuple[int, int], float]:
    """(receiver, sender) -> p50 age (ms) of the shares the receiver used, from DIR/diag/agent-*.json."""
    ages = {}
    for f in FOLLOWERS:
        diag = read_json(out / "diag" / f"agent-{f}.json")
        assert diag["ticks_done"] > 300, diag["ticks_done"]
        for j, a in diag["input_age_ms"].items():
            ages[(f, int(j))] = a["p50"]
    return ages


def test_injected_delay_shows_in_the_input_ages_of_a_wall_clock_run(wall_runs):
    for name, (rc, _out, launcher) in wall_runs.items():
        assert rc == 0, f"{name}: {launcher.failure}"
    clean = _ages_p50(wall_runs["clean"][1])
    delayed = _ages_p50(wall_runs["delayed"][1])
    assert set(clean) == set(delayed) == {(1, 6), (2, 1), (3, 1), (4, 2), (4, 5), (5, 3)}
    for link in clean:
        # without faults: one control period (10 ms), maybe one more of waiting; in wall-clock time a
        # neighbour's share of the same tick may also arrive before the follower steps (age 0)
        assert clean[link] <= 20.0 + AGE_EPS_MS, (link, clean[link])
        # the injected 30 ms plus up to one or two control periods of waiting, plus real transport
        assert LATENCY_MS - AGE_EPS_MS <= delayed[link] <= LATENCY_MS + 35.0, (link, delayed[link])
        assert 20.0 - AGE_EPS_MS <= delayed[link] - clean[link] <= 45.0, (link, clean[link], delayed[link])


def test_link_counters_report_the_configured_mean_delay(wall_runs):
    for name, mean_ms in (("clean", 0.0), ("delayed", LATENCY_MS)):
        _rc, out, _launcher = wall_runs[name]
        links = read_json(out / "metrics.json")["network"]["links"]
        shares = {k: c for k, c in links.items() if k.startswith("share:")}
        assert len(shares) == 6, sorted(links)
        for link, c in shares.items():
            assert c["sent"] > 300 and c["delivered"] == c["sent"], (name, link, c)
            assert abs(c["delay_mean_ms"] - mean_ms) < 1.0, (name, link, c)
        for link, c in links.items():
            if not link.startswith("share:"):
                assert c["delay_mean_ms"] == 0.0, (name, link, c)  # sensor and actuation links are not delayed


# ---------------------------------------------------------------- 3. a scheduled outage


def test_scheduled_outage_stops_and_resumes_the_cut_follower(runs):
    rc, out, launcher, ref = runs("outage")
    assert rc == 0, launcher.failure
    _assert_equals_simulation(out, ref)
    s = ref.scenario
    diag = read_json(out / "diag" / "agent-1.json")
    assert diag["safe_stops"] >= 1, diag
    kinds = [ev["kind"] for ev in diag["events"]]
    assert "safe_stop" in kinds and "resume" in kinds, diag["events"]
    stop = next(ev for ev in diag["events"] if ev["kind"] == "safe_stop")
    resume = next(ev for ev in diag["events"] if ev["kind"] == "resume")
    # the last share before the cut is made at 0.99 s; it is too old past max_age_ms; the first one after
    # the cut (2.5 s) is used at the next tick
    assert 1.0 < stop["t_s"] <= 1.0 + s.agent.max_age_ms / 1000.0 + 0.03, stop
    assert 2.5 < resume["t_s"] <= 2.55 and stop["t_s"] < resume["t_s"], resume
    assert diag["links"]["share:6->1"]["dropped_outage"] == 150  # 1.5 s of shares at 100 Hz
    assert ref.extra["faults"]["agent-1"]["links"]["share:6->1"]["dropped_outage"] == 150
    # the simulation's agent saw the same events
    assert diag["events"] == ref.extra["faults"]["agent-1"]["events"]
    m = read_json(out / "metrics.json")
    assert m["network"]["safe_stops"]["agent-1"] == diag["safe_stops"]
    robot1 = [(ev["kind"], ev["t_s"]) for ev in m["events"] if ev.get("robot") == 1]
    assert ("safe_stop", stop["t_s"]) in robot1 and ("resume", resume["t_s"]) in robot1, m["events"]
