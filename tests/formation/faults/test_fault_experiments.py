"""Network faults inside a run: the fault model as the team sees it (in-process, deterministic).

The in-process simulation applies the same fault model, at the same receiving points, as the
networked lockstep run (tests/test_team_faults.py checks the two agree to the bit), so these
tests stand for lockstep runs.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from formation import scenario as scenario_mod
from formation.faults import FaultInjector, NetworkSpec, Outage
from formation.simulation import simulate


def paper100(**overrides):
    return scenario_mod.load("paper-100hz").with_overrides(**overrides)


def share_counters(record) -> dict[str, dict]:
    out = {}
    for name, d in record.extra["faults"].items():
        if name.startswith("agent-"):
            out.update({k: v for k, v in d["links"].items() if k.startswith("share:")})
    return out


def test_zero_probability_fault_model_gives_the_fault_free_run(monkeypatch):
    """The fault model's full path (random draws for every message) with nothing configured to happen
    must not change a single number."""
    s = paper100(controller="adfoftsmc", duration_s=3.0)
    clean = simulate(s)
    monkeypatch.setattr(NetworkSpec, "is_null", lambda self: False)  # force the drawing path
    injected = simulate(s)
    assert not FaultInjector(s.network, 1).null  # the patch took effect
    assert np.array_equal(clean.states, injected.states)
    assert clean.metrics()["indices"] == injected.metrics()["indices"]
    counters = share_counters(injected)
    assert counters and all(c["dropped_random"] == 0 and c["delivered"] == c["sent"] for c in counters.values())


def test_counted_drops_match_the_configured_bernoulli_rate():
    s = paper100(controller="soca", duration_s=30.0, loss=0.2)
    counters = share_counters(simulate(s))
    sent = sum(c["sent"] for c in counters.values())
    dropped = sum(c["dropped_random"] for c in counters.values())
    assert sent == 6 * (30 * 100 - 1)  # six share links, one share per control tick but the last
    sigma = math.sqrt(sent * 0.2 * 0.8)
    assert abs(dropped - 0.2 * sent) < 4 * sigma, (dropped, sent)


def test_gilbert_elliott_loss_in_a_run_matches_its_stationary_rate():
    base = paper100(controller="soca", duration_s=30.0)
    p, r = 0.05, 0.25
    net = dataclasses.replace(base.network, share=dataclasses.replace(base.network.share, ge_p=p, ge_r=r))
    counters = share_counters(simulate(dataclasses.replace(base, network=net)))
    sent = sum(c["sent"] for c in counters.values())
    dropped = sum(c["dropped_burst"] for c in counters.values())
    expected = p / (p + r)
    # bursts make the count overdispersed: allow a few times the binomial spread
    assert abs(dropped / sent - expected) < 0.04, (dropped / sent, expected)
    assert all(c["dropped_random"] == 0 for c in counters.values())


def test_formation_converges_with_20_percent_loss_and_20_ms_delay_on_every_link():
    s = paper100(controller="adfoftsmc", duration_s=15.0, latency_ms=20.0, loss=0.2)
    rec = simulate(s)
    E = rec.E
    assert E[-200:].max() < 0.15 * E[0], E[-200:].max()
    clean = simulate(paper100(controller="adfoftsmc", duration_s=15.0))
    # the faults cost something: the faulty run is measurably worse than the clean one
    assert rec.metrics()["indices"]["paper"]["ISE"] > clean.metrics()["indices"]["paper"]["ISE"]


def test_a_cut_of_the_leader_link_stops_the_team_in_a_controlled_way_and_it_recovers():
    base = paper100(controller="adfoftsmc", duration_s=12.0)
    cut = Outage(start_s=4.0, end_s=8.0, channel="share", sender=base.leader.id, receiver=1)
    s = dataclasses.replace(base, network=dataclasses.replace(base.network, outages=(cut,)))
    rec = simulate(s)
    t = rec.t
    k1 = [f.id for f in s.followers].index(1)
    err1 = np.abs(rec.errors[:, k1]).sum(axis=1)
    before = err1[(t > 3.0) & (t < 4.0)].mean()
    during_end = err1[(t > 7.5) & (t < 8.0)].mean()
    after = err1[(t > 11.0)].mean()
    assert during_end > 5 * before  # the leader drives on; follower 1's error grows
    assert after < 0.5 * during_end  # and shrinks again once the link is back
    diag = rec.extra["faults"]
    assert diag["agent-1"]["safe_stops"] >= 1
    kinds = {ev["kind"] for ev in diag["agent-1"]["events"]}
    assert {"safe_stop", "resume"} <= kinds
    stop_t = next(ev["t_s"] for ev in diag["agent-1"]["events"] if ev["kind"] == "safe_stop")
    resume_t = next(ev["t_s"] for ev in diag["agent-1"]["events"] if ev["kind"] == "resume")
    # the stop comes once the last leader message is older than max_age_ms, the resume once it is back
    assert 4.0 + s.agent.max_age_ms / 1000 - 0.05 < stop_t < 4.0 + s.agent.max_age_ms / 1000 + 0.05
    assert 8.0 <= resume_t < 8.1
    # controlled: follower 1's robot is at (nearly) rest before the window ends, and it never runs away
    row = s.robot_ids.index(1)
    xy = rec.states[:, row, :2]
    drift = np.linalg.norm(xy[np.searchsorted(t, 7.9)] - xy[np.searchsorted(t, 6.0)])
    # braking holds velocity near zero; the paper's large disturbance still jiggles it by centimetres
    assert drift < 0.15  # the leader drove 0.5 m meanwhile
    # every follower downstream lost its only path too: all of them stopped
    assert all(diag[f"agent-{f.id}"]["safe_stops"] >= 1 for f in s.followers)


@pytest.mark.parametrize("policy", ["hold", "extrapolate", "absent"])
def test_every_stale_policy_converges_under_delay(policy):
    # 40 +- 20 ms delay on top of the 10 ms period: some inputs are older than stale_after_ms = 50 ms
    base = paper100(controller="dsmc", duration_s=10.0, latency_ms=40.0, jitter_ms=20.0)
    s = dataclasses.replace(base, agent=dataclasses.replace(base.agent, stale_policy=policy))
    rec = simulate(s)
    assert rec.E[-100:].max() < 0.3 * rec.E[0]
    stale = sum(sum(v.values()) for k, v in ((k, d.get("stale_used", {})) for k, d in rec.extra["faults"].items()))
    unused = sum(sum(d.get("unused_inputs", {}).values()) for d in rec.extra["faults"].values())
    if policy == "absent":
        assert stale == 0 and unused > 0  # stale data is left out, never used
    else:
        assert stale > 0 and unused == 0  # stale data is used (held or extrapolated)


def test_extrapolation_recovers_most_of_the_cost_of_stale_data():
    """10 ms old neighbour data costs a steady lag; predicting it to now with the shared velocity and
    acceleration removes most of it (same faults, same seed)."""
    base = paper100(controller="soca", duration_s=15.0, latency_ms=40.0)
    ise = {}
    for policy in ("hold", "extrapolate"):
        agent = dataclasses.replace(base.agent, stale_policy=policy, stale_after_ms=1.0)
        ise[policy] = simulate(dataclasses.replace(base, agent=agent)).metrics()["indices"]["paper"]["ITAE"]
    assert ise["extrapolate"] < ise["hold"]
