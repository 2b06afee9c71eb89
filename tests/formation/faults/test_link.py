"""One link's fault process: the statistics of each fault, clipping, correlation, serialisation, seeding."""

from __future__ import annotations

import math

import numpy as np
import pytest

from formation.faults import LinkFaults, LinkFaultSpec
from tests.formation.faults.helpers import FAULTY, binomial_ok, run_link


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


def test_reorder_without_delay_does_nothing():
    lf, out = run_link(LinkFaultSpec(reorder=0.5, loss=0.01), 1_000)
    assert lf.reordered == 0
    assert all(times == [k * 0.01] for k, times in enumerate(out) if times)


def test_reorder_gap_makes_every_nth_message_a_candidate():
    lf = LinkFaults(LinkFaultSpec(delay_ms=10.0, reorder=1.0, reorder_gap=5), 1, "share", 1, 2)
    immediate = [k for k in range(50) if lf.admit(k * 0.01)[0] == pytest.approx(k * 0.01)]
    assert immediate == list(range(4, 50, 5))  # netem: four delayed, the fifth sent at once
    assert lf.counters()["reordered"] == 10


def test_rate_limit_caps_throughput():
    # 1000 messages of 100 B at 8000 bit/s: 0.1 s each, so ~100 s although they are sent within 10 s
    lf, out = run_link(LinkFaultSpec(rate_limit_bps=8000.0), 1_000)
    delivered = np.array([times[0] for times in out])
    assert delivered[-1] == pytest.approx(100.0)
    assert np.allclose(np.diff(delivered), 0.1)
    # slower than the queue drains: no queueing, only the 0.1 s serialisation
    _, out = run_link(LinkFaultSpec(rate_limit_bps=8000.0), 100, period_s=0.5)
    assert all(times[0] == pytest.approx(k * 0.5 + 0.1) for k, times in enumerate(out))


def test_same_seed_same_delivery_times_different_seed_different():
    _, a = run_link(FAULTY, 3_000, seed=11)
    _, b = run_link(FAULTY, 3_000, seed=11)
    _, c = run_link(FAULTY, 3_000, seed=12)
    assert a == b
    assert a != c


def test_a_refused_message_is_counted_and_draws_nothing():
    plain, with_refusals = LinkFaults(FAULTY, 3, "share", 1, 2), LinkFaults(FAULTY, 3, "share", 1, 2)
    a, b = [], []
    for k in range(2_000):
        a.append(plain.admit(k * 0.01))
        if k % 3 == 0:
            with_refusals.refuse("dropped_future" if k % 2 else "dropped_queue_full")
        b.append(with_refusals.admit(k * 0.01))
    assert a == b  # the same decisions for every admitted message
    ca, cb = plain.counters(), with_refusals.counters()
    assert cb["dropped_future"] + cb["dropped_queue_full"] == 667 and cb["sent"] == ca["sent"] + 667
    assert cb["dropped_future"] == 333 and ca["dropped_future"] == ca["dropped_queue_full"] == 0
    with pytest.raises(ValueError, match="dropped_lost"):
        plain.refuse("dropped_lost")
