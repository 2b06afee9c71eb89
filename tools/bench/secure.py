"""What authenticated links cost on the loop: round trips over plain TCP, mutual TLS, mTLS + ACL.

A "plant" session publishes a 100-byte sample on ``robot/3/sensor``; a child process with the role
``agent/3`` answers each one on ``robot/3/cmd`` (the loop's sensor -> command hop, on the keys the
access-control policy allows). Configurations are measured in interleaved rounds in one run (each
round starting with another one), so the machine's state (core placement changes round trips by 3x
from run to run here) affects them alike; compare the ratios. Printed, never asserted.

    formation bench secure [--pings 300] [--rounds 3] [--rate-hz 100]

Its options are the ``formation bench`` command's (tools/cli/main.py); ``python -m
formation.tools.bench.secure [OPTIONS]`` is the same command, and how the benchmark starts its
echoing child (``... secure echo CONFIG PING PONG N``).
"""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
import threading
import time
import uuid
from collections.abc import Callable
from contextlib import ExitStack
from pathlib import Path
from typing import Any

import numpy as np

from formation.net.ports import free_port

PAYLOAD_BYTES = 100


def _echo(config_file: str, ping: str, pong: str, n: int) -> None:
    """Child: answer every ping on ``pong`` with its payload, ``n`` times (or 60 s), then close."""
    import zenoh

    zenoh.init_log_from_env_or("error")
    done = threading.Event()
    count = 0
    cfg = zenoh.Config.from_json5(Path(config_file).read_text())
    with zenoh.open(cfg) as s:
        pub = s.declare_publisher(
            pong, congestion_control=zenoh.CongestionControl.BLOCK, priority=zenoh.Priority.REAL_TIME, express=True
        )

        def on_ping(sample: Any) -> None:
            nonlocal count
            pub.put(sample.payload.to_bytes())
            count += 1
            if count >= n:
                done.set()

        with s.declare_subscriber(ping, on_ping):
            # the barrier: the answer to a ping proves the subscription is matched
            done.wait(60.0)
            time.sleep(0.2)


def _plain(listen: list[str], connect: list[str], mode: str = "peer") -> dict[str, Any]:
    return {
        "mode": mode,
        "listen": {"endpoints": listen},
        "connect": {"endpoints": connect},
        "scouting": {"multicast": {"enabled": False}},
    }


def _configs(tls_dir: Path, namespace: str) -> dict[str, Callable[[int], tuple[list[dict], dict, dict]]]:
    """name -> f(port) -> (extra sessions opened first in this process, main session, child session)."""
    from formation import scenario
    from formation.net.access import access_policy, secure_config

    policy = access_policy(scenario.load("paper"), namespace)

    def tcp(port: int):
        return [], _plain([f"tcp/127.0.0.1:{port}"], []), _plain(["tcp/127.0.0.1:0"], [f"tcp/127.0.0.1:{port}"])

    def tls(acl: dict | None):
        def build(port: int):
            main = secure_config("plant", tls_dir, [f"tls/127.0.0.1:{port}"], [], acl)
            child = secure_config("agent/3", tls_dir, [], [f"tls/127.0.0.1:{port}"], acl)
            return [], main, child

        return build

    def routed(port: int):
        router = secure_config("launcher", tls_dir, [f"tls/127.0.0.1:{port}"], [], policy, mode="router")
        main = secure_config("plant", tls_dir, [], [f"tls/127.0.0.1:{port}"], None, mode="client")
        child = secure_config("agent/3", tls_dir, [], [f"tls/127.0.0.1:{port}"], None, mode="client")
        return [router], main, child

    return {
        "tcp (default)": tcp,
        "mTLS": tls(None),
        "mTLS + ACL (--secure)": tls(policy),
        "mTLS + ACL via a router": routed,
    }


def round_trips(
    build: Callable[[int], tuple[list[dict], dict, dict]], ping: str, pong: str, n: int, rate_hz: float, work: Path
) -> np.ndarray:
    """Round trips (s) of ``n`` pings paced at ``rate_hz`` between this process and an echo child."""
    import zenoh

    port = free_port()
    extra, main_cfg, child_cfg = build(port)
    child_file = work / f"child-{uuid.uuid4().hex[:6]}.json5"
    child_file.write_text(json.dumps(child_cfg))
    rtts: list[float] = []
    got = threading.Event()

    def on_pong(sample: Any) -> None:
        rtts.append(time.perf_counter() - float(sample.payload.to_bytes()[:20].decode()))
        got.set()

    with ExitStack() as stack:
        for cfg in extra:
            stack.enter_context(zenoh.open(zenoh.Config.from_json5(json.dumps(cfg))))
        s = stack.enter_context(zenoh.open(zenoh.Config.from_json5(json.dumps(main_cfg))))
        stack.enter_context(s.declare_subscriber(pong, on_pong))
        pub = s.declare_publisher(
            ping, congestion_control=zenoh.CongestionControl.BLOCK, priority=zenoh.Priority.REAL_TIME, express=True
        )
        warmup = 20
        child = subprocess.Popen(
            [sys.executable, "-m", "formation.tools.bench.secure", "echo", str(child_file), ping, pong, str(n + warmup)]
        )
        try:
            deadline = time.monotonic() + 30.0
            while not rtts:  # pings until the first answer: the link and both subscriptions are up
                if time.monotonic() > deadline or child.poll() is not None:
                    raise RuntimeError(f"echo child did not answer (exit code {child.poll()})")
                pub.put(f"{time.perf_counter():20.9f}".encode().ljust(PAYLOAD_BYTES, b"x"))
                time.sleep(0.05)
            time.sleep(0.3)
            sent = len(rtts)
            for _ in range(max(0, warmup - sent)):
                pub.put(f"{time.perf_counter():20.9f}".encode().ljust(PAYLOAD_BYTES, b"x"))
                time.sleep(0.005)
            time.sleep(0.2)
            rtts.clear()
            period = 1.0 / rate_hz
            for _ in range(n):
                got.clear()
                pub.put(f"{time.perf_counter():20.9f}".encode().ljust(PAYLOAD_BYTES, b"x"))
                got.wait(1.0)
                time.sleep(period)
        finally:
            try:
                child.wait(timeout=10)
            except subprocess.TimeoutExpired:
                child.kill()
                child.wait()
    return np.array(rtts)


def bench_secure(n: int = 300, rounds: int = 3, rate_hz: float = 100.0) -> dict[str, dict[str, float]]:
    """Print and return p50/p99 round trips (us) per configuration: medians over interleaved rounds."""
    from formation import scenario
    from formation.net.access import scenario_roles
    from formation.net.bus import Keys
    from formation.net.certs import make_certs

    namespace = f"bench-{uuid.uuid4().hex[:8]}"
    keys = Keys(namespace)
    with tempfile.TemporaryDirectory(prefix="formation-bench-secure-") as tmp:
        work = Path(tmp)
        tls_dir = work / "certs"
        make_certs(tls_dir, scenario_roles(scenario.load("paper")))
        configs = _configs(tls_dir, namespace)
        per: dict[str, list[tuple[float, float, int]]] = {name: [] for name in configs}
        print(
            f"Round trip sensor -> cmd between two processes, {PAYLOAD_BYTES} B, {n} pings at {rate_hz:g} Hz, "
            f"{rounds} interleaved rounds (medians of the rounds' percentiles):"
        )
        names = list(configs)
        for r in range(rounds):
            # each round starts with another configuration, so none always runs first
            for name in names[r % len(names) :] + names[: r % len(names)]:
                build = configs[name]
                rt = round_trips(build, keys.sensor(3), keys.cmd(3), n, rate_hz, work)
                per[name].append((float(np.percentile(rt, 50)) * 1e6, float(np.percentile(rt, 99)) * 1e6, len(rt)))
    out: dict[str, dict[str, float]] = {}
    base = None
    for name, rows in per.items():
        p50 = float(np.median([r[0] for r in rows]))
        p99 = float(np.median([r[1] for r in rows]))
        lost = sum(n - r[2] for r in rows)
        base = base or (p50, p99)
        out[name] = {"p50_us": p50, "p99_us": p99, "lost": lost}
        print(
            f"  {name:26s} p50 {p50:7.0f} us  p99 {p99:7.0f} us   x{p50 / base[0]:4.2f} / x{p99 / base[1]:4.2f} of tcp"
            + (f"   ({lost} pings unanswered)" if lost else "")
        )
    return out


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if len(argv) == 5 and argv[0] == "echo":
        _echo(argv[1], argv[2], argv[3], int(argv[4]))
        return 0
    from formation.tools.cli.main import main as formation_main

    return formation_main(["bench", "secure", *argv])  # the options are defined once, there


if __name__ == "__main__":
    sys.exit(main())
