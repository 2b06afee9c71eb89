"""``formation bench flood``: what a flood of invalid messages costs a receiver, and how much it absorbs.

1. **Receive-side cost per rejected message**, in-process: the subscription's ``receive(payload,
   key)`` (:meth:`formation.net.bus.Bus.receiver`, with an agent's admission) timed on each kind of
   invalid payload, against a valid one.
2. **Absorbed rate**: a receiver process shaped like an agent (its sensor key, two neighbours'
   shares, ``ctl/start`` and ``ctl/stop``, a 100 Hz loop that drains its inbox and computes ~0.3 ms
   per tick) while a flooder process puts garbage on every one of those keys at increasing rates.
   Per rate: what the flooder really sent, what the receiver refused, the receiver's CPU (every
   thread, so Zenoh's own per-sample cost is in it) and CPU per refused message, and the loop's
   lateness p50/p99 (wake-up after the tick's instant). The highest rate whose p99 stays within
   ``P99_MARGIN_MS`` of the unflooded p99 is reported as absorbed.

Run as ``formation bench flood`` (or ``python -m formation.tools.bench.flood``); the two helper
processes are this module's ``receiver`` and ``sender`` modes.
"""

from __future__ import annotations

import json
import logging
import os
import random
import subprocess
import sys
import time
from typing import Any

import numpy as np

RATES = (0, 1000, 2000, 5000, 10000, 20000, 40000)
P99_MARGIN_MS = 2.0  # a flood is absorbed while the loop's p99 lateness grows by less than this
WINDOW_S = 4.0  # measured per rate
NS = "bench-flood"
ROBOT, NEIGHBOURS = 2, (1, 6)


def _payloads(kind: str, n: int, seed: int = 1) -> list[bytes]:
    """``n`` invalid payloads of ``kind`` (random, reproducible)."""
    from formation.net import wire

    rng = random.Random(seed)
    if kind == "garbage":  # random bytes: almost never a msgpack map's first byte
        return [rng.randbytes(rng.randint(1, 200)) for _ in range(n)]
    if kind == "map-garbage":  # starts like a map, then noise: decoding must refuse it
        return [bytes([0x80 | rng.randint(1, 15)]) + rng.randbytes(rng.randint(8, 200)) for _ in range(n)]
    state = [0.0] * 5
    if kind == "wrong-sender":
        f = {"robot": ROBOT, "step": 0, "t_s": 0.0, "state": state}
        return [wire.encode("sensor", "agent/9", i + 1, f) for i in range(n)]
    if kind == "future-step":
        return [
            wire.encode(
                "sensor", "plant", i + 1, {"robot": ROBOT, "step": 10**6 + i, "t_s": (10**6 + i) / 1000, "state": state}
            )
            for i in range(n)
        ]
    if kind == "out-of-range":
        f = {"robot": ROBOT, "step": 0, "t_s": 0.0, "state": [1e299, 0.0, 0.0, 0.0, 0.0]}
        return [wire.encode("sensor", "plant", i + 1, f) for i in range(n)]
    if kind == "valid":
        return [
            wire.encode("sensor", "plant", i + 1, {"robot": ROBOT, "step": 0, "t_s": 0.0, "state": state})
            for i in range(n)
        ]
    raise ValueError(kind)


KINDS = ("garbage", "map-garbage", "wrong-sender", "future-step", "out-of-range", "valid")


def _previous_receiver(bus: Any, expect: str, handler: Any) -> Any:
    """The subscription body before admission (commit 47a63ea): decode first, whatever the bytes;
    every refusal's text formatted; a lock, a clock read and a dict per refusal. The baseline."""
    import threading
    from collections import Counter

    from formation.net import wire

    rejected: Counter[str] = Counter()
    last_log: dict[str, float] = {}
    lock = threading.Lock()

    def reject(reason: str, detail: str) -> None:
        with lock:
            rejected[reason] += 1
            now = time.monotonic()
            if now - last_log.get(reason, -10.0) >= 1.0:
                last_log[reason] = now

    def receive(payload: bytes, key: str) -> None:
        try:
            env, fields = wire.decode(payload, expect)
        except wire.WireError as exc:
            reject(exc.reason, f"{key}: {exc}")
            return
        robot = fields.get("robot")
        if robot is not None and f"/robot/{robot}/" not in key:
            reject("wrong_robot", f"{key}: message says robot {robot}")
            return
        handler(env, fields)

    return receive


def receive_costs(n: int = 20000) -> dict[str, tuple[float, float]]:
    """(before, now): us of CPU per ``receive(payload, key)`` of each kind on an agent's sensor
    subscription, with the previous receive path and with today's (admission included), best of 5."""
    from formation import scenario as scenario_mod
    from formation.net.admission import Admission
    from formation.net.bus import Bus, make_config

    s = scenario_mod.load("paper-100hz")
    out = {}
    with Bus("agent/2", "bench-cost", make_config(["tcp/127.0.0.1:0"], [])) as bus:
        bus.admission = Admission(s, "wall", "agent/2")
        bus.admission.started(time.time())
        key = bus.keys.sensor(ROBOT)
        now = bus.receiver(key, "sensor", lambda env, fields: None)
        before = _previous_receiver(bus, "sensor", lambda env, fields: None)
        logging.getLogger("formation.net.admission").setLevel(logging.ERROR)  # the first of each is logged
        for kind in KINDS:
            payloads = _payloads(kind, n)
            times = []
            for receive in (before, now):
                best = float("inf")
                for _ in range(5):  # CPU time of this thread: the machine's other load is not counted
                    t0 = time.thread_time()
                    for p in payloads:
                        receive(p, key)
                    best = min(best, (time.thread_time() - t0) / n)
                times.append(best * 1e6)
            out[kind] = (times[0], times[1])
        zenoh_cost = _zenoh_delivery_cost(bus, n)
    out["zenoh: put + deliver to an empty callback"] = (zenoh_cost, zenoh_cost)
    return out


def _zenoh_delivery_cost(bus: Any, n: int) -> float:
    """us of CPU (this process, every thread) per sample delivered to an empty Python callback."""
    import threading

    import zenoh

    got = [0]
    done = threading.Event()

    def on_sample(sample: zenoh.Sample) -> None:
        sample.payload.to_bytes()
        got[0] += 1
        if got[0] >= n:
            done.set()

    sub = bus.session.declare_subscriber("bench-cost/zenoh", on_sample)
    pub = bus.session.declare_publisher("bench-cost/zenoh", congestion_control=zenoh.CongestionControl.BLOCK)
    payload = b"\x81" + bytes(60)
    time.sleep(0.2)
    c0 = time.process_time()
    for _ in range(n):
        pub.put(payload)
    done.wait(30.0)
    cpu = time.process_time() - c0
    sub.undeclare()
    pub.undeclare()
    return cpu / max(1, got[0]) * 1e6  # the put's cost is in it too (same process): an upper bound


# ---------------------------------------------------------------- the two processes


def _receiver(port: int, duration_s: float, path: str = "now") -> None:
    """An agent-shaped receiver (``path``: "now", or "before" with the previous receive path): prints
    one JSON line of figures at the end."""
    from formation import scenario as scenario_mod
    from formation.net.admission import Admission
    from formation.net.bus import Bus, make_config
    from formation.net.inbox import Inbox, Kind

    s = scenario_mod.load("paper-100hz")
    inbox = Inbox()
    with Bus(f"agent/{ROBOT}", NS, make_config([f"tcp/127.0.0.1:{port}"], [])) as bus:
        bus.admission = Admission(s, "wall", f"agent/{ROBOT}")
        bus.admission.started(time.time())
        subscriptions = [
            (bus.keys.sensor(ROBOT), "sensor", inbox.handler(Kind.SENSOR, ROBOT)),
            *((bus.keys.share(j), "share", inbox.handler(Kind.SHARE, j)) for j in NEIGHBOURS),
            (bus.keys.start, "start", lambda e, f: None),
            (bus.keys.stop, "stop", lambda e, f: None),
        ]
        counted = [0]
        for key, expect, handler in subscriptions:
            if path == "now":
                bus.subscribe(key, expect, handler)
                continue
            receive = _previous_receiver(bus, expect, handler)

            def on_sample(sample, receive=receive, key=key) -> None:
                counted[0] += 1
                receive(sample.payload.to_bytes(), key)

            bus._subscribers.append(bus.session.declare_subscriber(key, on_sample))

        def total() -> int:
            return bus.rejections.total() if path == "now" else counted[0]

        bus.declare_alive()
        a = np.random.default_rng(1).standard_normal((120, 120))
        period = 0.01
        late: list[float] = []
        skipped = 0
        time.sleep(1.0)  # the flooder connects
        n0, c0, w0 = total(), time.process_time(), time.perf_counter()
        next_tick = w0 + period
        end = w0 + duration_s
        while next_tick < end:
            inbox.drain(max(0.0, next_tick - time.perf_counter()))
            while time.perf_counter() < next_tick:  # the inbox woke us early: wait for the instant
                inbox.drain(max(0.0, next_tick - time.perf_counter()))
            late.append((time.perf_counter() - next_tick) * 1e3)
            a @ a  # the tick's work (~0.3 ms)
            next_tick += period
            behind = time.perf_counter() - next_tick
            if behind > 0:  # as an agent does: a tick that is already over is skipped, not queued
                skipped += int(behind / period) + 1
                next_tick += (int(behind / period) + 1) * period
        wall = time.perf_counter() - w0
        cpu = time.process_time() - c0
        refused = total() - n0
    lat = np.array(late)
    print(
        json.dumps(
            {
                "refused_per_s": refused / wall,
                "cpu_percent": 100.0 * cpu / wall,
                "cpu_us_per_refused": (cpu / refused * 1e6) if refused else None,
                "late_ms_p50": float(np.percentile(lat, 50)),
                "late_ms_p99": float(np.percentile(lat, 99)),
                "ticks": len(late),
                "skipped": skipped,
            }
        ),
        flush=True,
    )


def flood(session: Any, keys: list[str], rate: float, duration_s: float, kind: str = "garbage") -> int:
    """Put ``kind`` payloads round-robin on ``keys`` at ``rate`` msg/s for ``duration_s``; returns how
    many went out (paced in 1 ms batches; a rate the caller cannot sustain just comes out lower)."""
    import zenoh

    pubs = [session.declare_publisher(k, congestion_control=zenoh.CongestionControl.DROP) for k in keys]
    payloads = _payloads(kind, 4096)
    sent = 0
    t0 = time.perf_counter()
    end = t0 + duration_s
    i = 0
    while True:
        now = time.perf_counter()
        if now >= end:
            break
        due = int((now - t0) * rate) - sent
        for _ in range(min(due, 2000)):
            pubs[i % len(pubs)].put(payloads[i % len(payloads)])
            i += 1
            sent += 1
        time.sleep(0.001)
    for p in pubs:
        p.undeclare()
    return sent


def flood_namespace(listen: str, namespace: str, scenario: str, rate: str, duration_s: str) -> None:
    """The flooder of the system test: listens on ``listen`` (the team's processes connect to it) and
    puts garbage round-robin on every key of ``namespace`` for ``scenario``'s robots at ``rate``."""
    import zenoh

    from formation import scenario as scenario_mod
    from formation.net.bus import Keys, make_config

    s = scenario_mod.load(scenario)
    k = Keys(namespace)
    keys = [f(r) for r in s.robot_ids for f in (k.sensor, k.cmd, k.share)]
    keys += [
        k.clock,
        k.start,
        k.stop,
        k.diag("plant"),
        k.diag("leader"),
        *(k.diag(f"agent/{f.id}") for f in s.followers),
    ]
    with zenoh.open(make_config([listen], [])) as session:
        t0 = time.perf_counter()
        sent = flood(session, keys, float(rate), float(duration_s))
        print(json.dumps({"sent": sent, "sent_per_s": sent / (time.perf_counter() - t0)}), flush=True)


def _sender(port: int, rate: float, duration_s: float) -> None:
    import zenoh

    from formation.net.bus import Keys, make_config

    k = Keys(NS)
    keys = [k.sensor(ROBOT), *(k.share(j) for j in NEIGHBOURS), k.start, k.stop]
    with zenoh.open(make_config(["tcp/127.0.0.1:0"], [f"tcp/127.0.0.1:{port}"])) as session:
        time.sleep(1.0)
        t0 = time.perf_counter()
        sent = flood(session, keys, rate, duration_s)
        print(json.dumps({"sent_per_s": sent / (time.perf_counter() - t0)}), flush=True)


def _child(*args: str) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "formation.tools.bench.flood", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        env=dict(os.environ, FORMATION_LOG="ERROR", OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1"),
        text=True,
    )


def absorb(rates: tuple[int, ...] = RATES, window_s: float = WINDOW_S, path: str = "now") -> list[dict[str, Any]]:
    """One receiver (receive path ``path``) and one flooder process per rate; the figures of each."""
    from formation.net.ports import free_port

    rows = []
    for rate in rates:
        port = free_port()
        rx = _child("receiver", str(port), str(window_s), path)
        tx = _child("sender", str(port), str(rate), str(window_s + 0.5)) if rate else None
        try:
            out, _ = rx.communicate(timeout=window_s + 30)
            row = {"rate": rate, "path": path, **json.loads(out.strip().splitlines()[-1])}
            if tx is not None:
                sent, _ = tx.communicate(timeout=30)
                row.update(json.loads(sent.strip().splitlines()[-1]))
            rows.append(row)
        finally:
            for p in (rx, tx):
                if p is not None and p.poll() is None:
                    p.kill()
                    p.wait(5)
    return rows


def bench_flood(duration_s: float | None = None) -> None:
    """Print both parts (``duration_s``: the window per rate, default WINDOW_S)."""
    print("Receive-side cost per message, in-process (an agent's sensor subscription with admission):")
    costs = receive_costs()
    print(f"  {'payload':42s}  before     now")
    for kind, (before, now) in costs.items():
        print(f"  {kind:42s} {before:6.2f} {now:6.2f} us")
    print(
        f"Absorbed flood: an agent-shaped receiver (5 keys, 100 Hz loop) and a flooder of garbage on "
        f"every key, {duration_s or WINDOW_S:g} s per rate:"
    )
    print("  (before: the previous path delivers wrong-sender and future-step messages; it had no such check)")
    print("  path    rate/s   sent/s  refused/s   CPU %  net CPU us/refused  late p50 ms  late p99 ms  skipped")
    for path in ("before", "now"):
        rows = absorb(window_s=duration_s or WINDOW_S, path=path)
        base = rows[0]["late_ms_p99"]
        absorbed, broken = 0, False
        for r in rows:
            # CPU per refused message, net of the unflooded process's own CPU
            net = (r["cpu_percent"] - rows[0]["cpu_percent"]) / 100.0
            per = net / r["refused_per_s"] * 1e6 if r["refused_per_s"] else None
            print(
                f"  {path:6s} {r['rate']:6d} {r.get('sent_per_s', 0):8.0f} {r['refused_per_s']:10.0f} "
                f"{r['cpu_percent']:7.1f} {per if per is not None else float('nan'):19.1f} "
                f"{r['late_ms_p50']:12.2f} {r['late_ms_p99']:12.2f} {r['skipped']:8d}"
            )
            # kept: p99 within the margin of unflooded, and no more ticks skipped than unflooded (+1 %)
            kept = r["late_ms_p99"] <= base + P99_MARGIN_MS and r["skipped"] <= rows[0]["skipped"] + r["ticks"] // 100
            refused_all = not r["rate"] or r["refused_per_s"] > 0.8 * r["rate"]
            if kept and refused_all and not broken:
                absorbed = r["rate"]
            else:
                broken = True  # absorbed: the highest rate below the first that was not
        print(f"  {path}: absorbed {absorbed} msg/s (loop p99 within {P99_MARGIN_MS:g} ms of unflooded, as few skips)")


if __name__ == "__main__":
    mode = sys.argv[1] if len(sys.argv) > 1 else "bench"
    if mode == "receiver":
        _receiver(int(sys.argv[2]), float(sys.argv[3]), sys.argv[4])
    elif mode == "flood":
        flood_namespace(*sys.argv[2:])
    elif mode == "sender":
        _sender(int(sys.argv[2]), float(sys.argv[3]), float(sys.argv[4]))
    else:
        bench_flood(float(sys.argv[2]) if len(sys.argv) > 2 else None)
