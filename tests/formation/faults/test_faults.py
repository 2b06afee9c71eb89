"""The network fault model: statistics of each fault, outages, determinism, and reading [network]."""

from __future__ import annotations

import math
import tomllib

import numpy as np
import pytest

from formation.config import ScenarioError
from formation.faults import (
    FaultInjector,
    LinkFaults,
    LinkFaultSpec,
    NetworkSpec,
    Outage,
    parse_network,
)

ROBOTS = (1, 2, 3, 6)
SEED = 7


def run_link(spec: LinkFaultSpec, n: int, period_s: float = 0.01, seed: int = SEED, **kw) -> tuple[LinkFaults, list]:
    """Admit n messages sent every period_s on share 1->2; the delivery times of each."""
    lf = LinkFaults(spec, seed, "share", 1, 2, **kw)
    return lf, [lf.admit(k * period_s) for k in range(n)]


def binomial_ok(count: int, n: int, p: float, sigmas: float = 4.0) -> bool:
    return abs(count - n * p) <= sigmas * math.sqrt(n * p * (1 - p))


# ---------------------------------------------------------------- null spec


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


# ---------------------------------------------------------------- loss


def test_bernoulli_loss_rate():
    n, p = 20_000, 0.2
    lf, out = run_link(LinkFaultSpec(loss=p), n)
    dropped = sum(1 for times in out if not times)
    assert dropped == lf.dropped_random
    assert binomial_ok(dropped, n, p), dropped
    c = lf.counters()
    assert c["sent"] == n and c["delivered"] == n - dropped and c["dropped_burst"] == 0


def test_gilbert_elliott_loss_rate_and_burst_length():
    p, r, n = 0.05, 0.3, 50_000
    lf, out = run_link(LinkFaultSpec(ge_p=p, ge_r=r, ge_1_h=1.0, ge_1_k=0.0), n, period_s=0.001)
    lost = np.array([not times for times in out])
    assert lost.sum() == lf.dropped_burst and lf.dropped_random == 0

    # mean loss = stationary bad fraction; the chain's correlation (eigenvalue 1-p-r) widens its spread
    pi_bad, lam = p / (p + r), 1 - p - r
    sigma = math.sqrt(pi_bad * (1 - pi_bad) * (1 + lam) / (1 - lam) / n)
    assert abs(lost.mean() - pi_bad) < 4 * sigma, lost.mean()

    # bursts (runs of losses) are geometric with mean 1/r
    edges = np.diff(np.concatenate(([0], lost.astype(int), [0])))
    bursts = np.flatnonzero(edges == -1) - np.flatnonzero(edges == 1)
    sd = math.sqrt(1 - r) / r
    assert abs(bursts.mean() - 1 / r) < 4 * sd / math.sqrt(bursts.size), bursts.mean()
    # a Bernoulli loss of the same rate would give bursts of ~1/(1-pi_bad) = 1.17
    assert bursts.mean() > 2.5


# ---------------------------------------------------------------- delay


@pytest.mark.parametrize(
    ("dist", "sd_per_jitter"),
    [("uniform", 1 / math.sqrt(3)), ("normal", 1.0), ("pareto", math.sqrt(3) / 2)],
)
def test_mean_delay_for_each_jitter_distribution(dist, sd_per_jitter):
    n, delay_ms, jitter_ms = 10_000, 50.0, 10.0
    lf, out = run_link(LinkFaultSpec(delay_ms=delay_ms, jitter_ms=jitter_ms, jitter_distribution=dist), n)
    d = np.array([(times[0] - k * 0.01) * 1000 for k, times in enumerate(out)])
    sd = sd_per_jitter * jitter_ms
    assert abs(d.mean() - delay_ms) < 4 * sd / math.sqrt(n), d.mean()
    assert 0.8 * sd < d.std() < 1.2 * sd, d.std()
    if dist == "uniform":
        assert d.min() >= delay_ms - jitter_ms and d.max() <= delay_ms + jitter_ms
    if dist == "pareto":  # heavy upper tail, bounded below
        assert d.min() >= delay_ms - jitter_ms / 2 - 1e-9
        assert d.max() - delay_ms > 5 * jitter_ms
    c = lf.counters()
    assert c["delayed"] == n
    assert abs(c["delay_mean_ms"] - d.mean()) < 1e-6
    assert abs(c["delay_p50_ms"] - np.median(d)) < 1e-6 and abs(c["delay_p99_ms"] - np.percentile(d, 99)) < 1e-6


def test_delays_are_clipped_at_zero():
    _, out = run_link(LinkFaultSpec(delay_ms=1.0, jitter_ms=10.0, jitter_distribution="normal"), 2_000)
    d = np.array([times[0] - k * 0.01 for k, times in enumerate(out)])
    assert d.min() == 0.0 and (d == 0).mean() > 0.3


def lag1(x: np.ndarray) -> float:
    return float(np.corrcoef(x[:-1], x[1:])[0, 1])


def test_delay_correlation():
    def delays(corr: float) -> np.ndarray:
        spec = LinkFaultSpec(delay_ms=50.0, jitter_ms=20.0, jitter_distribution="normal", delay_correlation=corr)
        _, out = run_link(spec, 5_000)
        return np.array([times[0] - k * 0.01 for k, times in enumerate(out)])

    assert lag1(delays(0.9)) > 0.7
    assert abs(lag1(delays(0.0))) < 0.1


# ---------------------------------------------------------------- duplication, reordering, rate


def test_duplication_rate():
    n, p = 20_000, 0.1
    lf, out = run_link(LinkFaultSpec(duplicate=p, delay_ms=10.0, jitter_ms=5.0), n)
    copies = sum(1 for times in out if len(times) == 2)
    assert copies == lf.duplicated and binomial_ok(copies, n, p), copies
    assert lf.delivered == n + copies
    # the copy gets its own delay sample
    assert any(times[0] != times[1] for times in out if len(times) == 2)


def test_reorder_rate_and_out_of_order_delivery():
    n, p = 20_000, 0.25
    lf, out = run_link(LinkFaultSpec(delay_ms=50.0, reorder=p), n)
    immediate = sum(1 for k, times in enumerate(out) if times[0] == k * 0.01)
    assert immediate == lf.reordered and binomial_ok(immediate, n, p), immediate
    # messages sent every 10 ms with a 50 ms delay: a reordered one overtakes its predecessors
    delivered = [times[0] for times in out]
    assert sum(1 for a, b in zip(delivered, delivered[1:]) if b < a) > 0.1 * n

    # through the injector, due() hands them over in delivery order, not send order
    inj = FaultInjector(NetworkSpec(share=LinkFaultSpec(delay_ms=50.0, reorder=p)), SEED)
    for k in range(1_000):
        inj.receive("share", 1, 2, k * 0.01, k)
    got = [m for _, _, m in inj.due(100.0)]
    assert sorted(got) == list(range(1_000)) and got != sorted(got)


def test_reorder_without_delay_does_nothing():
    lf, out = run_link(LinkFaultSpec(reorder=0.5, loss=0.01), 1_000)
    assert lf.reordered == 0
    assert all(times == [k * 0.01] for k, times in enumerate(out) if times)


def test_rate_limit_caps_throughput():
    # 1000 messages of 100 B at 8000 bit/s: 0.1 s each, so ~100 s although they are sent within 10 s
    lf, out = run_link(LinkFaultSpec(rate_limit_bps=8000.0), 1_000)
    delivered = np.array([times[0] for times in out])
    assert delivered[-1] == pytest.approx(100.0)
    assert np.allclose(np.diff(delivered), 0.1)
    # slower than the queue drains: no queueing, only the 0.1 s serialisation
    _, out = run_link(LinkFaultSpec(rate_limit_bps=8000.0), 100, period_s=0.5)
    assert all(times[0] == pytest.approx(k * 0.5 + 0.1) for k, times in enumerate(out))


# ---------------------------------------------------------------- outages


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


# ---------------------------------------------------------------- determinism


FAULTY = LinkFaultSpec(
    delay_ms=20.0, jitter_ms=8.0, jitter_distribution="pareto", loss=0.1, ge_p=0.05, ge_r=0.4, duplicate=0.05
)


def test_same_seed_same_delivery_times_different_seed_different():
    _, a = run_link(FAULTY, 3_000, seed=11)
    _, b = run_link(FAULTY, 3_000, seed=11)
    _, c = run_link(FAULTY, 3_000, seed=12)
    assert a == b
    assert a != c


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


# ---------------------------------------------------------------- reading [network]


VALID = """
[network.share]
delay_ms = 20.0
jitter_ms = 5
jitter_distribution = "normal"
loss = 0.2
[network.sensor]
delay_ms = 2.0
[[network.links]]
channel = "share"
sender = 1
receiver = 2
loss = 0.5
[[network.outages]]
channel = "share"
robot = 1
start_s = 5.0
end_s = 8.0
[[network.outages]]
sender = 2
receiver = 3
start_s = 1.0
end_s = inf
"""


def network(extra: str = "", base: str = VALID) -> dict:
    return tomllib.loads(base + extra)["network"]


def test_parse_network_valid():
    spec = parse_network(network(), "t.toml: network", ROBOTS)
    assert spec.share == LinkFaultSpec(delay_ms=20.0, jitter_ms=5.0, jitter_distribution="normal", loss=0.2)
    assert spec.link("share", 1, 2) == LinkFaultSpec(
        delay_ms=20.0, jitter_ms=5.0, jitter_distribution="normal", loss=0.5
    )
    assert spec.link("share", 2, 1).loss == 0.2
    assert spec.link("sensor", 3, 3).delay_ms == 2.0 and spec.link("actuation", 3, 3).is_null()
    assert spec.outage_windows("share", 6, 1) == ((5.0, 8.0),)
    assert spec.outage_windows("sensor", 1, 1) == ()
    assert spec.outage_windows("share", 2, 3) == ((1.0, math.inf),)
    assert not spec.is_null()
    # the table written back reads back equal
    assert parse_network(spec.as_table(), "again", ROBOTS) == spec
    assert parse_network({}, "t.toml: network", ROBOTS).is_null()


@pytest.mark.parametrize(
    ("text", "key", "value"),
    [
        ("[network.actuation]\nloss = 1.5\n", "loss", "1.5"),
        ("[network.actuation]\njitter_ms = -1.0\n", "jitter_ms", "-1.0"),
        ('[network.actuation]\njitter_distribution = "cauchy"\n', "jitter_distribution", "cauchy"),
        ("[network.actuation]\nlos = 0.1\n", "los", "0.1"),
        ("[network.bogus]\nloss = 0.1\n", "bogus", ""),
        ('[[network.links]]\nchannel = "share"\nsender = 9\nreceiver = 2\n', "sender", "9"),
        ('[[network.links]]\nchannel = "radio"\nsender = 1\nreceiver = 2\n', "channel", "radio"),
        ('[[network.links]]\nchannel = "share"\nsender = 1\nreceiver = 1\n', "receiver", "1"),
        ('[[network.links]]\nchannel = "sensor"\nsender = 1\nreceiver = 2\n', "receiver", "2"),
        ('[[network.links]]\nchannel = "share"\nsender = 2\nreceiver = 1\nge_p = 2\n', "ge_p", "2.0"),
        ('[[network.links]]\nchannel = "share"\nsender = 1\nreceiver = 2\nloss = 0.1\n', "receiver", "2"),
        ("[[network.outages]]\nrobot = 1\nstart_s = 8.0\nend_s = 5.0\n", "start_s", "8.0"),
        ("[[network.outages]]\nrobot = 1\nstart_s = 5.0\nend_s = 5.0\n", "start_s", "5.0"),
        ("[[network.outages]]\nrobot = 5\nstart_s = 1.0\nend_s = 2.0\n", "robot", "5"),
        ("[[network.outages]]\nrobot = 1\nsender = 1\nstart_s = 1.0\nend_s = 2.0\n", "robot", "1"),
        ("[[network.outages]]\nrobot = 1\nstart_s = 1.0\nend_s = 2.0\nuntil = 3\n", "until", "3"),
    ],
)
def test_parse_network_rejects(text, key, value):
    with pytest.raises(ScenarioError) as err:
        parse_network(network(text), "t.toml: network", ROBOTS)
    msg = str(err.value)
    assert msg.startswith("t.toml: network") and key in msg and value in msg, msg


def test_parse_network_rejects_missing_link_key():
    with pytest.raises(ScenarioError, match="receiver"):
        parse_network(network('[[network.links]]\nchannel = "share"\nsender = 1\n'), "t.toml: network", ROBOTS)


@pytest.mark.parametrize(
    "spec", [LinkFaultSpec(loss=-0.1), LinkFaultSpec(delay_correlation=1.1), LinkFaultSpec(delay_ms=math.inf)]
)
def test_link_fault_spec_check(spec):
    with pytest.raises(ScenarioError):
        spec.check("here")


def test_share_overrides_and_is_null():
    spec = parse_network(network(), "t.toml: network", ROBOTS)
    cli = spec.with_share_overrides(latency_ms=100.0, jitter_ms=0.0, loss=0.05)
    for link in (("share", 1, 2), ("share", 3, 1)):  # the per-link override is overridden too
        s = cli.link(*link)
        assert (s.delay_ms, s.jitter_ms, s.loss) == (100.0, 0.0, 0.05)
    assert cli.link("sensor", 1, 1) == spec.link("sensor", 1, 1)
    assert spec.with_share_overrides() is spec
    with pytest.raises(ScenarioError, match="loss"):
        spec.with_share_overrides(loss=1.5)
    with pytest.raises(ScenarioError, match="latency_ms"):
        spec.with_share_overrides(latency_ms=-5)

    assert NetworkSpec().is_null()
    assert not NetworkSpec().with_share_overrides(latency_ms=10.0).is_null()
    assert NetworkSpec().with_share_overrides(latency_ms=0.0, loss=0.0).is_null()
    # inert settings: a Gilbert-Elliott chain that never loses, reordering without a delay
    assert NetworkSpec(share=LinkFaultSpec(ge_p=0.3, ge_1_h=0.0, reorder=0.5)).is_null()
    assert not NetworkSpec(share=LinkFaultSpec(ge_1_k=0.01)).is_null()


def test_reorder_gap_makes_every_nth_message_a_candidate():
    from formation.faults import LinkFaults, LinkFaultSpec

    lf = LinkFaults(LinkFaultSpec(delay_ms=10.0, reorder=1.0, reorder_gap=5), 1, "share", 1, 2)
    immediate = [k for k in range(50) if lf.admit(k * 0.01)[0] == pytest.approx(k * 0.01)]
    assert immediate == list(range(4, 50, 5))  # netem: four delayed, the fifth sent at once
    assert lf.counters()["reordered"] == 10


def test_reorder_gap_below_one_is_rejected():
    from formation.config import ScenarioError, from_table
    from formation.faults import LinkFaultSpec

    with pytest.raises(ScenarioError, match="reorder_gap"):
        from_table(LinkFaultSpec, {"reorder_gap": 0}, "x.toml: network.share")
