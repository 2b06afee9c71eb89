"""Safe stops and resumes reach the launcher's console, once each, from the agents' diagnostics."""

from __future__ import annotations

from types import SimpleNamespace

from formation.tools.launcher.events import EventEcho, watch_events


def _diag(*events):
    return {"events": list(events)}


STOP = {"t_s": 3.2, "robot": 3, "kind": "safe_stop", "text": "robot 3: no usable path to the leader; controlled stop"}
RESUME = {"t_s": 4.5, "robot": 3, "kind": "resume", "text": "robot 3: path to the leader back, resuming"}


def test_each_event_is_said_once_though_diagnostics_repeat_it():
    said = []
    echo = EventEcho(said.append)
    echo.on_diag("agent/3", _diag(STOP))
    echo.on_diag("agent/3", _diag(STOP))  # the next diagnostics still carry it
    echo.on_diag("agent/3", _diag(STOP, RESUME))
    assert said == [
        "t = 3.20 s: robot 3: no usable path to the leader; controlled stop",
        "t = 4.50 s: robot 3: path to the leader back, resuming",
    ]


def test_other_kinds_and_malformed_diagnostics_are_skipped():
    said = []
    echo = EventEcho(said.append)
    echo.on_diag("plant", _diag({"t_s": 1.0, "robot": 2, "kind": "watchdog", "text": "in the plant's log already"}))
    for body in (None, [], {"events": "x"}, _diag("x", {"kind": "safe_stop"}, {"kind": "resume", "t_s": "?"})):
        echo.on_diag("agent/1", body)
    assert said == []


def test_watch_events_subscribes_to_every_diag():
    subs = []
    bus = SimpleNamespace(keys=SimpleNamespace(root="formation/ns"), subscribe=lambda *a: subs.append(a))
    said = []
    assert watch_events(bus, said.append, enabled=False) is None and subs == []
    watch_events(bus, said.append)
    ((key, expect, handler),) = subs
    assert key == "formation/ns/diag/**" and expect == "diag"
    handler(None, {"role": "agent/3", "body": _diag(STOP)})
    assert said == ["t = 3.20 s: robot 3: no usable path to the leader; controlled stop"]
