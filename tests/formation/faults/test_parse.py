"""Reading [network]: a valid table gives its spec, anything else a one-line ScenarioError naming file, key
and value (property-tested with hypothesis over arbitrary TOML-like tables)."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from formation.config import ScenarioError
from formation.faults import CHANNELS, JITTER_DISTRIBUTIONS, FaultInjector, LinkFaultSpec, NetworkSpec, parse_network
from formation.faults.spec import SPEC_FIELDS
from tests.formation.faults.helpers import ROBOTS, network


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


def test_integers_beyond_toml_range_are_a_scenario_error_not_an_overflow():
    text = "[network.share]\ndelay_ms = 1" + "0" * 400 + "\n"  # tomllib reads it as a Python int
    shown = r"^t.toml: network.share.delay_ms = 10+\.\.\. \(401 characters\): an integer beyond"
    with pytest.raises(ScenarioError, match=shown):
        parse_network(network(text, base=""), "t.toml: network", ROBOTS)


def test_a_key_with_a_newline_is_named_on_one_line():
    with pytest.raises(ScenarioError) as err:
        parse_network(network('[network.share]\n"de\\nlay" = 1.0\n', base=""), "t.toml: network", ROBOTS)
    assert len(str(err.value).splitlines()) == 1 and "'de\\nlay'" in str(err.value)


# ---------------------------------------------------------------- property: any table in, a spec or one line out

WHERE = "t.toml: network"

scalars = st.one_of(
    st.integers(),
    # tomllib does not enforce TOML's 64 bits; past 2**1024 an int does not even convert to a float
    st.integers(min_value=2**63) | st.integers(max_value=-(2**63) - 1) | st.integers(min_value=2**1024),
    st.floats(allow_nan=True, allow_infinity=True),
    st.booleans(),
    st.text(max_size=8),
    st.datetimes(),
    st.dates(),
    st.times(),
)
toml_values = st.recursive(
    scalars,
    lambda inner: st.lists(inner, max_size=3) | st.dictionaries(st.text(max_size=6), inner, max_size=3),
    max_leaves=8,
)


def mostly(good, bad=toml_values, weight: int = 8):
    """``good`` about ``weight`` times as often as ``bad``, so most examples reach the range checks."""
    return st.one_of(*[good] * weight, bad)


setting = mostly(
    st.floats(0.0, 1.0) | st.floats(-1.0, 200.0) | st.integers(-2, 5) | st.sampled_from(JITTER_DISTRIBUTIONS)
)
channel_table = st.dictionaries(mostly(st.sampled_from(SPEC_FIELDS), st.text(max_size=6)), setting, max_size=3)
robot = mostly(st.sampled_from(ROBOTS) | st.integers(-2, 9))
channel = mostly(st.sampled_from(CHANNELS))
time_s = mostly(st.floats(-1.0, 20.0) | st.just(math.inf), st.floats(allow_nan=True) | toml_values)
junk = mostly(st.just({}), st.dictionaries(st.text(max_size=6), toml_values, min_size=1, max_size=1), weight=10)


@st.composite
def with_keys(draw, required: dict, optional: dict, extra=channel_table):
    """A table with the ``required`` keys (now and then one missing), some ``optional`` ones and ``extra``."""
    table = draw(st.fixed_dictionaries(required, optional=optional))
    if required and draw(st.integers(0, 5)) == 0:
        table.pop(draw(st.sampled_from(sorted(required))))
    return {**draw(extra), **table, **draw(junk)}


link_tables = with_keys({"channel": channel, "sender": robot, "receiver": robot}, {})
outage_tables = with_keys(
    {"start_s": time_s, "end_s": time_s},
    {"channel": channel, "robot": robot, "sender": robot, "receiver": robot},
    extra=st.just({}),
)
network_tables = with_keys(
    {},
    {
        "sensor": mostly(channel_table),
        "actuation": mostly(channel_table),
        "share": mostly(channel_table),
        "links": mostly(st.lists(mostly(link_tables), max_size=3)),
        "outages": mostly(st.lists(mostly(outage_tables), max_size=3)),
    },
    extra=st.just({}),
)


def parse_or_message(table) -> NetworkSpec | str:
    """The spec, or the ScenarioError's message; any other exception fails the test."""
    try:
        return parse_network(table, WHERE, ROBOTS)
    except ScenarioError as exc:
        return str(exc)


@settings(max_examples=200, deadline=None)
@given(network_tables)
def test_any_network_table_gives_a_spec_or_a_one_line_error(table):
    got = parse_or_message(table)
    if isinstance(got, str):
        assert got.startswith(WHERE) and len(got.splitlines()) == 1, got
        return
    # a valid spec: written back it reads back equal, and every link's fault process can be built
    assert parse_network(got.as_table(), WHERE, ROBOTS) == got
    inj = FaultInjector(got, 1)
    for ch in CHANNELS:
        for s in ROBOTS:
            for r in ROBOTS if ch == "share" else (s,):
                if r != s or ch != "share":
                    inj.receive(ch, s, r, 1.0, None)


@settings(max_examples=200, deadline=None)
@given(toml_values)
def test_any_value_at_all_gives_a_spec_or_a_one_line_error(value):
    got = parse_or_message(value if isinstance(value, dict) else {"share": value})
    assert isinstance(got, NetworkSpec) or (got.startswith(WHERE) and len(got.splitlines()) == 1), got


@settings(max_examples=300, deadline=None)
@given(st.sampled_from(SPEC_FIELDS), toml_values, st.sampled_from(("channel", "link")))
def test_any_value_of_any_setting_gives_a_spec_or_a_one_line_error(key, value, place):
    table = (
        {"sensor": {key: value}}
        if place == "channel"
        else {"links": [{"channel": "share", "sender": 1, "receiver": 2, key: value}]}
    )
    got = parse_or_message(table)
    assert isinstance(got, NetworkSpec) or (got.startswith(WHERE) and len(got.splitlines()) == 1), got
