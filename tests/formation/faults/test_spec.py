"""The fault settings: range checks, null detection, resolving a link, outages, command-line overrides."""

from __future__ import annotations

import math

import pytest

from formation.config import ScenarioError, from_table
from formation.faults import parse_network
from formation.faults.spec import CHANNELS, LinkFaultSpec, LinkOverride, NetworkSpec, Outage, check_channel, link_name
from tests.formation.faults.helpers import ROBOTS, network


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


def test_reorder_gap_below_one_is_rejected():
    with pytest.raises(ScenarioError, match="reorder_gap"):
        from_table(LinkFaultSpec, {"reorder_gap": 0}, "x.toml: network.share")


def test_a_link_resolves_to_its_channel_defaults_with_its_override_on_top():
    spec = NetworkSpec(
        share=LinkFaultSpec(delay_ms=10.0, loss=0.1),
        links=(LinkOverride("share", 1, 2, (("loss", 0.5), ("jitter_ms", 2.0))),),
    )
    assert spec.link("share", 1, 2) == LinkFaultSpec(delay_ms=10.0, loss=0.5, jitter_ms=2.0)
    assert spec.link("share", 2, 1) == LinkFaultSpec(delay_ms=10.0, loss=0.1)  # the other direction
    assert spec.link("sensor", 1, 1).is_null()
    with pytest.raises(ValueError, match="radio"):
        spec.link("radio", 1, 2)
    with pytest.raises(ValueError, match="known: sensor, actuation, share"):
        check_channel("radio")
    assert link_name("share", 1, 2) == "share:1->2"
    assert set(CHANNELS) == {"sensor", "actuation", "share"}


@pytest.mark.parametrize(
    ("outage", "cut"),
    [
        (Outage(0.0, 1.0), {("share", 1, 2), ("share", 2, 1), ("sensor", 1, 1), ("actuation", 3, 3)}),
        (Outage(0.0, 1.0, channel="share"), {("share", 1, 2), ("share", 2, 1)}),
        (Outage(0.0, 1.0, robot=1), {("share", 1, 2), ("share", 2, 1), ("sensor", 1, 1)}),
        (Outage(0.0, 1.0, sender=1), {("share", 1, 2), ("sensor", 1, 1)}),
        (Outage(0.0, 1.0, receiver=1), {("share", 2, 1), ("sensor", 1, 1)}),
        (Outage(0.0, 1.0, channel="share", sender=2, receiver=1), {("share", 2, 1)}),
    ],
)
def test_an_outage_cuts_exactly_the_links_it_names(outage, cut):
    links = {("share", 1, 2), ("share", 2, 1), ("sensor", 1, 1), ("actuation", 3, 3)}
    assert {link for link in links if outage.applies_to(*link)} == cut
    spec = NetworkSpec(outages=(outage,))
    assert not spec.is_null()
    assert {link for link in links if spec.outage_windows(*link) == ((0.0, 1.0),)} == cut


def test_as_table_reads_back_equal():
    spec = NetworkSpec(
        sensor=LinkFaultSpec(delay_ms=1.0),
        share=LinkFaultSpec(jitter_ms=3.0, jitter_distribution="pareto", ge_p=0.1),
        links=(LinkOverride("share", 6, 1, (("loss", 0.3),)),),
        outages=(Outage(1.0, math.inf, channel="share", robot=2), Outage(2.0, 3.0, sender=1, receiver=1)),
    )
    assert parse_network(spec.as_table(), "again", ROBOTS) == spec
