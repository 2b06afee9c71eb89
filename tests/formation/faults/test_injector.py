"""What a receiving process holds: pass-through when null, outages, hand-over order, links independent of each
other, and the bounded queues (implausible send times refused, a per-link cap with tail drop)."""

from __future__ import annotations

import json
import math

import pytest

from formation.faults import (
    COUNTER_KEYS,
    FUTURE_TOLERANCE_S,
    QUEUE_LIMIT,
    FaultInjector,
    LinkFaultSpec,
    NetworkSpec,
    Outage,
)
from tests.formation.faults.helpers import FAULTY, SEED, run_link


def test_null_spec_is_a_pass_through():
    spec = NetworkSpec()
    assert spec.is_null()
    inj = FaultInjector(spec, SEED)
    sent = []
    for k in range(200):
        t = k * 0.01
        for channel, s, r in (("sensor", 1, 1), ("share", 2, 1), ("share", 3, 1)):
            msg = (channel, s, k)
            assert inj.receive(channel, s, r, t, msg) == [t]
            sent.append(msg)
        # due exactly at the send time, not before
        assert inj.due(t - 1e-9) == []
        assert [m for _, _, m in inj.due(t)] == sent[-3:]
    assert inj.pending == 0
    counters = inj.counters()
    assert set(counters) == {"sensor:1->1", "share:2->1", "share:3->1"}
    for c in counters.values():
        assert c["sent"] == c["delivered"] == 200
        assert all(v == 0 for k, v in c.items() if k not in ("sent", "delivered"))


def test_null_link_inside_a_faulty_network_is_untouched():
    inj = FaultInjector(NetworkSpec(share=LinkFaultSpec(loss=0.5)), SEED)
    for k in range(100):
        assert inj.receive("sensor", 1, 1, k * 0.01, k) == [k * 0.01]
    c = inj.counters()["sensor:1->1"]
    assert c["sent"] == c["delivered"] == 100 and c["delayed"] == 0


def test_injector_hands_reordered_messages_over_in_delivery_order():
    """due() hands messages over in delivery order, not send order."""
    p = 0.25
    inj = FaultInjector(NetworkSpec(share=LinkFaultSpec(delay_ms=50.0, reorder=p)), SEED)
    for k in range(1_000):
        inj.receive("share", 1, 2, k * 0.01, k)
    got = [m for _, _, m in inj.due(100.0)]
    assert sorted(got) == list(range(1_000)) and got != sorted(got)


def test_link_outage_drops_exactly_the_window():
    spec = NetworkSpec(outages=(Outage(1.0, 2.0, channel="share", sender=1, receiver=2),))
    assert not spec.is_null()
    inj = FaultInjector(spec, SEED)
    times = [k / 100 for k in range(300)]
    kept = [t for t in times if inj.receive("share", 1, 2, t, t)]
    assert kept == [t for t in times if not 1.0 <= t < 2.0]
    assert inj.counters()["share:1->2"]["dropped_outage"] == 100
    # other links are untouched
    assert all(inj.receive("share", 2, 1, t, t) for t in times)
    assert all(inj.receive("sensor", 1, 1, t, t) for t in times)


def test_robot_outage_cuts_links_to_and_from_the_robot():
    spec = NetworkSpec(share=LinkFaultSpec(delay_ms=5.0), outages=(Outage(1.0, 2.0, robot=2),))
    inj = FaultInjector(spec, SEED)
    cut = [("share", 1, 2), ("share", 2, 3), ("sensor", 2, 2), ("actuation", 2, 2)]
    kept = [("share", 1, 3), ("share", 3, 1), ("sensor", 1, 1)]
    for link in cut + kept:
        assert inj.receive(*link, 0.5, "before")
        assert inj.receive(*link, 2.0, "after")
        assert (inj.receive(*link, 1.5, "during") == []) == (link in cut)
    # a channel outage cuts that channel only
    inj = FaultInjector(NetworkSpec(outages=(Outage(0.0, math.inf, channel="sensor"),)), SEED)
    assert inj.receive("sensor", 3, 3, 10.0, "x") == []
    assert inj.receive("share", 3, 1, 10.0, "x") == [10.0]


def test_other_links_do_not_change_a_link():
    spec = NetworkSpec(share=FAULTY)

    def times_on_1_to_2(extra_links: bool) -> list:
        inj = FaultInjector(spec, SEED)
        out = []
        for k in range(2_000):
            t = k * 0.01
            if extra_links:  # other links created first and interleaved
                inj.receive("share", 3, 2, t, "x")
                inj.receive("share", 2, 1, t, "x")
            out.append(inj.receive("share", 1, 2, t, "m"))
        return out

    assert times_on_1_to_2(False) == times_on_1_to_2(True)
    # a direct LinkFaults on the same link agrees with the injector's
    _, direct = run_link(FAULTY, 2_000)
    assert direct == times_on_1_to_2(True)


def test_injector_due_order_and_ties():
    inj = FaultInjector(NetworkSpec(share=LinkFaultSpec(delay_ms=30.0)), SEED)
    inj.receive("share", 1, 2, 0.0, "a")  # due 0.03
    inj.receive("sensor", 2, 2, 0.02, "b")  # null link: due 0.02
    inj.receive("share", 3, 2, 0.0, "c")  # due 0.03, admitted after "a"
    assert inj.next_due_s() == pytest.approx(0.02)
    assert inj.due(0.01) == []
    assert inj.due(0.1) == [("sensor", 2, "b"), ("share", 1, "a"), ("share", 3, "c")]
    assert inj.pending == 0 and inj.next_due_s() is None


# ---------------------------------------------------------------- bounded queues

LEGIT = NetworkSpec(share=LinkFaultSpec(delay_ms=20.0, jitter_ms=5.0, loss=0.2, duplicate=0.05))


def legit_run(flood_per_tick: int, stamp, n_ticks: int = 300) -> tuple[FaultInjector, list, list]:
    """100 Hz shares on 1->2 with ``flood_per_tick`` forged messages (send time ``stamp(k, m)``) around each;
    the receiver asks for due messages every tick. Returns the injector, every receive's result for the
    real shares and what was handed over."""
    inj = FaultInjector(LEGIT, SEED)
    inj.due(0.0)  # the receiver's first tick: from now on its clock is known
    times, handed = [], []
    for k in range(n_ticks):
        t = k / 100
        for m in range(flood_per_tick):
            inj.receive("share", 1, 2, stamp(k, m), "forged")
        times.append(inj.receive("share", 1, 2, t, k))
        handed += [msg for _, _, msg in inj.due(t)]
    return inj, times, handed


def test_a_far_future_flood_is_refused_counted_and_changes_nothing_else():
    n_ticks, flood = 300, 100
    inj, times, handed = legit_run(flood, lambda k, m: 1e6 + k + m * 1e-3, n_ticks)
    clean, clean_times, clean_handed = legit_run(0, None, n_ticks)
    c = inj.counters()["share:1->2"]
    # every forged message refused and counted; the queue holds what the clean run holds
    assert c["dropped_future"] == flood * n_ticks
    assert c["sent"] == flood * n_ticks + n_ticks and c["dropped_queue_full"] == 0
    assert inj.pending == clean.pending == inj.queued("share", 1, 2) < 10
    # refused messages draw nothing: the real shares meet exactly the fates they meet without the flood
    assert times == clean_times and handed == clean_handed
    assert {k: v for k, v in c.items() if k not in ("sent", "dropped_future", "delivered")} == {
        k: v for k, v in clean.counters()["share:1->2"].items() if k not in ("sent", "dropped_future", "delivered")
    }


def test_a_flood_before_the_clock_is_known_fills_the_queue_to_its_cap_and_no_further():
    for spec in (NetworkSpec(), LEGIT):  # the pass-through path too
        inj = FaultInjector(spec, SEED, queue_limit=500)
        sent = 20_000
        for m in range(sent):
            inj.receive("share", 3, 2, 1e9 + m, "forged")
        c = inj.counters()["share:3->2"]
        kept = inj.queued("share", 3, 2)
        assert 500 <= kept <= 501  # a duplicate may add two
        assert c["sent"] == sent and c["delivered"] == kept and c["dropped_future"] == 0
        # every message is queued, lost to the link's own faults, or refused for want of room
        lost = c["dropped_random"] + c["dropped_burst"] + c["dropped_outage"]
        assert c["dropped_queue_full"] == sent - (kept - c["duplicated"]) - lost > sent - 1000
        if spec.is_null():
            assert c["dropped_queue_full"] == sent - 500
        # other links keep their own room
        assert inj.receive("sensor", 2, 2, 0.0, "real") == [0.0]


def test_the_default_cap_bounds_a_flood_at_one_send_time():
    inj = FaultInjector(NetworkSpec(), SEED)
    inj.due(0.0)  # the clock is known: 0 s
    for _ in range(QUEUE_LIMIT + 1000):  # a plausible time, so only the cap can stop it
        inj.receive("sensor", 1, 1, 4.0, "x")
    assert inj.pending == QUEUE_LIMIT
    assert inj.counters()["sensor:1->1"]["dropped_queue_full"] == 1000
    assert len(inj.due(4.0)) == QUEUE_LIMIT and inj.pending == 0
    assert inj.receive("sensor", 1, 1, 4.01, "y") == [4.01]  # room again once handed over


def test_a_saturated_rate_limit_tail_drops_deterministically():
    # 100 B at 8 kbit/s is 0.1 s a message, sent every 10 ms: the queue grows by 9 a tick until the cap
    spec = NetworkSpec(share=LinkFaultSpec(rate_limit_bps=8000.0))

    def run() -> tuple[list, dict]:
        inj = FaultInjector(spec, SEED, queue_limit=200)
        out = []
        for k in range(2_000):
            out.append(inj.receive("share", 1, 2, k / 100, k))
            inj.due(k / 100)
            assert inj.queued("share", 1, 2) <= 200
        return out, inj.counters()["share:1->2"]

    out, c = run()
    assert c["dropped_queue_full"] > 1_000 and c["sent"] == 2_000
    assert c["delivered"] + c["dropped_queue_full"] == 2_000
    # what gets through still leaves the link every 0.1 s: a refused message took no capacity
    kept = [times[0] for times in out if times]
    assert max(b - a for a, b in zip(kept, kept[1:])) == pytest.approx(0.1)
    assert run() == (out, c)


@pytest.mark.parametrize("stamp", [math.nan, math.inf, -math.inf])
def test_a_send_time_that_is_not_a_time_is_refused_even_before_the_clock_is_known(stamp):
    inj = FaultInjector(LEGIT, SEED)
    assert inj.receive("share", 1, 2, stamp, "bad") == []
    assert inj.receive("sensor", 2, 2, 0.0, "good") == [0.0]
    assert inj.due(0.0) == [("sensor", 2, "good")]  # a NaN in the heap would have blocked this forever
    assert inj.counters()["share:1->2"]["dropped_future"] == 1


def test_the_tolerance_is_measured_from_the_receivers_clock():
    inj = FaultInjector(NetworkSpec(), SEED)
    inj.due(10.0)
    assert inj.receive("sensor", 1, 1, 10.0 + FUTURE_TOLERANCE_S, "edge") != []
    assert inj.receive("sensor", 1, 1, 10.0 + FUTURE_TOLERANCE_S + 1e-6, "beyond") == []
    # a receiver that knows its present says so; the clock never goes back
    assert inj.receive("sensor", 1, 1, 30.0, "later", now_s=26.0) != []
    assert inj.receive("sensor", 1, 1, 31.5, "later", now_s=20.0) == []
    assert inj.clock_s == 26.0
    assert inj.counters()["sensor:1->1"]["dropped_future"] == 2


def test_counters_are_keyed_by_link_and_written_with_names():
    inj = FaultInjector(LEGIT, SEED)
    inj.receive("share", 1, 2, 0.0, "a")
    inj.receive("sensor", 2, 2, 0.0, "b")
    by_link = inj.link_counters()
    assert list(by_link) == [("share", 1, 2), ("sensor", 2, 2)]
    named = inj.counters()
    assert list(named) == ["share:1->2", "sensor:2->2"] and list(named.values()) == list(by_link.values())
    expected = [*COUNTER_KEYS, "delay_mean_ms", "delay_p50_ms", "delay_p99_ms"]
    assert all(list(c) == expected for c in named.values())
    json.dumps(named)  # ready for metrics.json


def test_bad_bounds_are_refused():
    with pytest.raises(ValueError, match="queue_limit"):
        FaultInjector(NetworkSpec(), SEED, queue_limit=0)
    with pytest.raises(ValueError, match="future_tolerance_s"):
        FaultInjector(NetworkSpec(), SEED, future_tolerance_s=math.nan)


def test_a_normal_run_with_faults_never_meets_the_bounds():
    from formation import scenario as scenario_mod
    from formation.simulation import simulate

    s = scenario_mod.load("paper-100hz").with_overrides(duration_s=3.0, latency_ms=200.0, jitter_ms=50.0, loss=0.2)
    links = [c for d in simulate(s).extra["faults"].values() for c in d["links"].values()]
    assert links and sum(c["sent"] for c in links) > 5_000
    assert all(c["dropped_future"] == 0 and c["dropped_queue_full"] == 0 for c in links)
