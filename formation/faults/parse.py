"""Reading a scenario's ``[network]`` table into a :class:`~formation.faults.spec.NetworkSpec`.

Layout (every key optional)::

    [network.share]           # defaults for every inter-robot link (LinkFaultSpec keys)
    delay_ms = 20.0
    loss = 0.2
    [network.sensor]          # defaults for every sensor link
    [network.actuation]       # defaults for every actuation link
    [[network.links]]         # one link's settings on top of its channel's defaults
    channel = "share"
    sender = 1
    receiver = 2
    loss = 0.5
    [[network.outages]]       # messages sent in [start_s, end_s) are dropped
    channel = "share"         # optional; absent = every channel
    robot = 1                 # or sender and/or receiver; absent = every robot
    start_s = 5.0
    end_s = 8.0

Any input gives a :class:`NetworkSpec` or a :class:`~formation.config.ScenarioError` whose one-line
message names the file, the key and the value.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

from ..config import ScenarioError, check_keys, coerce, fail, from_table, require, required
from .spec import CHANNELS, SPEC_FIELDS, SPEC_HINTS, Link, LinkFaultSpec, LinkOverride, NetworkSpec, Outage, link_name


def _check_keys(table: Any, known: tuple[str, ...], where: str) -> dict:
    """:func:`~formation.config.check_keys`; an unknown key that would break the message's line (a quoted
    TOML key may hold a newline) is shown as a Python literal."""
    _printable_keys(table, known, where)
    return check_keys(table, known, where)


def _printable_keys(table: Any, known: tuple[str, ...], where: str) -> None:
    if isinstance(table, dict):
        for k in table:
            if k not in known and not (isinstance(k, str) and k.isprintable()):
                raise ScenarioError(f"{where}: unknown key {k!r} (known keys: {', '.join(sorted(known))})")


_TOML_INT = (-(2**63), 2**63 - 1)  # TOML integers are 64-bit; tomllib reads larger ones as Python ints


def _check_integers(value: Any, where: str, key: str) -> None:
    """Refuse integers beyond TOML's range anywhere in ``value`` (as a float they would overflow)."""
    if isinstance(value, int) and not isinstance(value, bool) and not _TOML_INT[0] <= value <= _TOML_INT[1]:
        fail(where, key, value, "an integer beyond TOML's 64-bit range")
    if isinstance(value, dict):
        for k, v in value.items():
            name = k if isinstance(k, str) and k.isprintable() else repr(k)  # one line whatever the key
            _check_integers(v, f"{where}.{key}" if key else where, name)
    elif isinstance(value, list):
        for k, v in enumerate(value):
            _check_integers(v, where, f"{key}[{k}]")


def _read_channel(table: dict, where: str) -> str:
    channel = coerce(str, table["channel"], where, "channel")
    require(channel in CHANNELS, where, "channel", channel, f"unknown channel (known: {', '.join(CHANNELS)})")
    return channel


def _read_robot(table: dict, key: str, where: str, robot_ids: tuple[int, ...]) -> int:
    robot = coerce(int, table[key], where, key)
    require(
        robot in robot_ids,
        where,
        key,
        robot,
        f"robot {robot} is not in the scenario (robots: {', '.join(map(str, robot_ids))})",
    )
    return robot


def _check_link(channel: str, sender: int, receiver: int, where: str) -> None:
    # sensor and actuation links join robot i's controller and the plant; both are filed under i
    if channel == "share":
        require(
            sender != receiver, where, "receiver", receiver, f"a robot does not share with itself (sender = {sender})"
        )
    else:
        require(
            sender == receiver,
            where,
            "receiver",
            receiver,
            f"a {channel} link joins robot i's controller and the plant: sender and receiver must both be i "
            f"(sender = {sender})",
        )


def _array_of_tables(table: dict, key: str, where: str) -> list:
    value = table.get(key, [])
    if not isinstance(value, list) or not all(isinstance(t, dict) for t in value):
        fail(where, key, value, f"expected [[{where.rsplit(': ', 1)[-1]}.{key}]] tables")
    return value


def _read_links(table: dict, where: str, robot_ids: tuple[int, ...], defaults: dict) -> tuple[LinkOverride, ...]:
    links: list[LinkOverride] = []
    seen: dict[Link, int] = {}
    for k, lt in enumerate(_array_of_tables(table, "links", where)):
        w = f"{where}.links[{k}]"
        _check_keys(lt, ("channel", "sender", "receiver", *SPEC_FIELDS), w)
        for key in ("channel", "sender", "receiver"):
            required(lt, key, w)
        channel = _read_channel(lt, w)
        sender = _read_robot(lt, "sender", w, robot_ids)
        receiver = _read_robot(lt, "receiver", w, robot_ids)
        _check_link(channel, sender, receiver, w)
        link = (channel, sender, receiver)
        if link in seen:
            fail(w, "receiver", receiver, f"link {link_name(*link)} is already set in links[{seen[link]}]")
        seen[link] = k
        settings = tuple((name, coerce(SPEC_HINTS[name], lt[name], w, name)) for name in lt if name in SPEC_HINTS)
        # range checks on the resolved link, so they name this table's keys
        dataclasses.replace(defaults[channel], **dict(settings)).check(w)
        links.append(LinkOverride(channel, sender, receiver, settings))
    return tuple(links)


def _read_outages(table: dict, where: str, robot_ids: tuple[int, ...]) -> tuple[Outage, ...]:
    outages: list[Outage] = []
    for k, ot in enumerate(_array_of_tables(table, "outages", where)):
        w = f"{where}.outages[{k}]"
        _check_keys(ot, ("channel", "robot", "sender", "receiver", "start_s", "end_s"), w)
        start = coerce(float, required(ot, "start_s", w), w, "start_s")
        end = coerce(float, required(ot, "end_s", w), w, "end_s")
        require(math.isfinite(start) and start >= 0, w, "start_s", start, "must be a finite time >= 0 (s)")
        require(start < end, w, "start_s", start, f"must be before end_s = {end!r} (an empty window)")
        channel = _read_channel(ot, w) if "channel" in ot else None
        ids = {
            key: _read_robot(ot, key, w, robot_ids) if key in ot else None for key in ("robot", "sender", "receiver")
        }
        if ids["robot"] is not None and (ids["sender"] is not None or ids["receiver"] is not None):
            fail(w, "robot", ids["robot"], "give either robot (all its links) or sender/receiver, not both")
        if channel is not None and ids["sender"] is not None and ids["receiver"] is not None:
            _check_link(channel, ids["sender"], ids["receiver"], w)
        outages.append(Outage(start, end, channel, ids["robot"], ids["sender"], ids["receiver"]))
    return tuple(outages)


def parse_network(table: dict, where: str, robot_ids: tuple[int, ...]) -> NetworkSpec:
    """Validate a ``[network]`` table (see the module docstring) for a scenario with ``robot_ids``.

    ``where`` prefixes every message (``"paper.toml: network"``). Unknown keys, impossible values, links that
    do not exist and empty outage windows raise :class:`~formation.config.ScenarioError` naming key and value.
    """
    _check_keys(table, (*CHANNELS, "links", "outages"), where)
    _check_integers(table, where, "")
    defaults = {}
    for c in CHANNELS:
        _printable_keys(table.get(c, {}), SPEC_FIELDS, f"{where}.{c}")  # the rest as from_table checks
        defaults[c] = from_table(LinkFaultSpec, table.get(c, {}), f"{where}.{c}")
    links = _read_links(table, where, robot_ids, defaults)
    outages = _read_outages(table, where, robot_ids)
    return NetworkSpec(defaults["sensor"], defaults["actuation"], defaults["share"], links, outages)
