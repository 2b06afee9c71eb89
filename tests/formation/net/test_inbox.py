"""The inbox: typed arrivals, batched wake-ups, stop."""

from __future__ import annotations

import threading
import time

from formation.net.inbox import Arrival, Inbox, Kind
from formation.net.wire import Envelope


def test_an_arrival_keeps_kind_sender_envelope_fields_and_time():
    inbox = Inbox()
    env = Envelope("share", "agent/2", 7, 1.0)
    before = time.time()
    inbox.handler(Kind.SHARE, 2)(env, {"robot": 2, "step": 10})
    (a,) = inbox.drain(None)
    assert isinstance(a, Arrival)
    assert (a.kind, a.sender, a.envelope, a.fields) == (Kind.SHARE, 2, env, {"robot": 2, "step": 10})
    assert before <= a.time_s <= time.time()
    assert inbox.drain(None) == []  # drained


def test_drain_waits_for_want_items_and_a_stop_wakes_it():
    inbox = Inbox()

    def put_three():
        for k in range(3):
            time.sleep(0.02)
            inbox.put(Kind.CMD, None, {"k": k}, sender=1)

    t = threading.Thread(target=put_three)
    t.start()
    got = inbox.drain(5.0, want=3)
    t.join()
    assert [a.fields["k"] for a in got] == [0, 1, 2]
    assert inbox.drain(0.01) == []  # nothing queued: returns after the timeout
    threading.Timer(0.05, inbox.stop).start()
    t0 = time.monotonic()
    assert inbox.drain(5.0, want=10) == []
    assert time.monotonic() - t0 < 2.0 and inbox.stopped
