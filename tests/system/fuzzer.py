"""A fuzzer process for tests/system/test_fuzz.py: random and mutated messages, every one invalid.

``python -m tests.system.fuzzer LISTEN NAMESPACE COUNT RATE SEED``: listens on LISTEN (the team's
processes connect to it), waits for the run's first sensor sample, then puts COUNT payloads at RATE
msg/s round-robin over the robot, ctl and diag keys of the paper-100hz team, and prints one JSON
line: how many went to each key. Every payload is built to be refused by any receiver (so that a
run under fuzzing must equal a clean one): random bytes, truncated messages, random msgpack values,
and valid messages with exactly one field made invalid (wrong type, NaN, infinity, out of range,
missing, a vector of the wrong length, an unknown version or type, another sender, another robot,
a step from the future or stamps that disagree). Byte flips inside a valid message are not used: one
could land in a float and make a different but valid message.
"""

from __future__ import annotations

import json
import random
import sys
import threading
import time

import msgpack

from formation.net import wire

ROBOTS = (1, 2, 3, 4, 5, 6)
FAR = 10**9  # a step no run reaches


def _valid(kind: str, robot: int, step: int) -> dict:
    z = [0.1, -0.2]
    t = step / 1000
    return {
        "sensor": {"robot": robot, "step": step, "t_s": t, "state": [0.1, 0.2, 0.3, 0.0, 0.0]},
        "cmd": {"robot": robot, "step": step, "t_s": t, "mode": "torque", "tau": [0.1, -0.1]},
        "share": {"robot": robot, "step": step, "t_s": t, "z": z, "vel": z, "u": z, "S": z, "rho": z, "hops": 1},
        "start": {"t0_wall_s": time.time(), "clock": "lockstep", "roles": ["plant"]},
        "stop": {"reason": "fuzz"},
        "diag": {"role": "x", "body": {}},
    }[kind]


# the sender a message starts from: its key's owner, except a stop (a valid one would end the run,
# and a string reason is valid: its base is already refused, for its sender)
OWNER = {"sensor": "plant", "cmd": None, "share": None, "start": "launcher", "stop": "intruder"}
VECTORS = {"sensor": "state", "cmd": "tau", "share": "z"}


def _mutated(rng: random.Random, kind: str, key_robot: int | None) -> bytes:
    """A message of ``kind`` on its key with exactly one thing made invalid."""
    robot = key_robot if key_robot is not None else 1
    step = rng.choice((0, 10, 20))
    body = {"v": 2, "type": kind, "sender": OWNER.get(kind) or f"agent/{robot}", "seq": 1, "sent_s": time.time()}
    body.update(_valid(kind, robot, step))
    fields = [k for k in body if k not in ("v", "type", "sender", "seq", "sent_s")]
    how = rng.randrange(9 if kind in VECTORS else 6)
    if how == 0:
        body["v"] = rng.choice((0, 3, 99, -1, "2", None, 2.0))
    elif how == 1:
        body[rng.choice(fields)] = rng.choice(([1, 2, 3], {"a": 1}, "x" * rng.randint(0, 40), None, b"\x00"))
    elif how == 2:
        body.pop(rng.choice([*fields, "v", "type", "sender", "seq", "sent_s"]))
    elif how == 3:
        body["type"] = rng.choice(
            [t for t in ("sensor", "cmd", "share", "clock", "start", "stop", "diag", "warp") if t != kind]
        )
    elif how == 4:
        body["sent_s"] = rng.choice((float("nan"), float("inf"), -1.0, 1e300))
    elif how == 5:
        body["seq"] = rng.choice((0, -5, 1.5, "1"))
    elif how == 6:
        vec = VECTORS[kind]
        n = len(body[vec])
        body[vec] = rng.choice(([0.0] * (n + 1), [float("nan")] * n, [1e300] * n, ["a"] * n, []))
    elif how == 7:
        body["sender"] = rng.choice(("agent/99", "intruder", "plant/7", "leader", "monitor"))
        if body["sender"] == OWNER.get(kind) or (
            kind in ("cmd", "share") and body["sender"] == "leader" and robot == 6
        ):
            body["sender"] = "intruder"
    else:
        change = rng.randrange(3)
        if change == 0:
            body["step"], body["t_s"] = FAR + step, (FAR + step) / 1000  # from the future
        elif change == 1:
            body["t_s"] = body["t_s"] + 0.5  # stamps disagree
        else:
            body["robot"] = rng.choice([r for r in (*ROBOTS, 42) if r != robot])
    return msgpack.packb(body, use_bin_type=True)


def payload(rng: random.Random, kind: str, key_robot: int | None) -> bytes:
    r = rng.random()
    if r < 0.2:
        return rng.randbytes(rng.randint(0, 120))  # random bytes
    if r < 0.35:  # a valid message, truncated (msgpack then misses bytes: never a message)
        full = wire.encode(kind, OWNER.get(kind) or f"agent/{key_robot or 1}", 1, _valid(kind, key_robot or 1, 0))
        return full[: rng.randint(0, len(full) - 1)]
    if r < 0.45:  # a random msgpack value that is no message (no version)
        value = rng.choice((rng.random(), rng.randint(-5, 5), [1, "a"], {"x": 1, "y": [1.0]}, {1: 2}, "v", None))
        return msgpack.packb(value, use_bin_type=True)
    return _mutated(rng, kind, key_robot)


def keys(namespace: str) -> list[tuple[str, str, int | None]]:
    root = f"formation/{namespace}"
    out = [(f"{root}/robot/{r}/{kind}", kind, r) for r in ROBOTS for kind in ("sensor", "cmd", "share")]
    out += [(f"{root}/ctl/start", "start", None), (f"{root}/ctl/stop", "stop", None)]
    out += [(f"{root}/diag/{role}", "diag", None) for role in ("plant", "leader", "agent/1")]
    return out


def main(listen: str, namespace: str, count: int, rate: float, seed: int) -> None:
    import zenoh

    from formation.net.bus import make_config

    rng = random.Random(seed)
    targets = keys(namespace)
    # built before the run starts: the fuzz's pace is then the bus's, not the generator's
    payloads = [payload(rng, targets[i % len(targets)][1], targets[i % len(targets)][2]) for i in range(count)]
    started = threading.Event()
    with zenoh.open(make_config([listen], [])) as session:
        sub = session.declare_subscriber(f"formation/{namespace}/robot/*/sensor", lambda _s: started.set())
        if not started.wait(120.0):
            print(json.dumps({"error": "no sensor sample"}), flush=True)
            return
        pubs = [session.declare_publisher(k, congestion_control=zenoh.CongestionControl.BLOCK) for k, _, _ in targets]
        sent = {k: 0 for k, _, _ in targets}
        t0 = time.perf_counter()
        i = 0
        while i < count:
            due = min(count, int((time.perf_counter() - t0) * rate)) - i
            for _ in range(due):
                pubs[i % len(targets)].put(payloads[i])
                sent[targets[i % len(targets)][0]] += 1
                i += 1
            time.sleep(0.001)
        elapsed = time.perf_counter() - t0
        done_wall_s = time.time()  # the last payload is out (the test compares it with the run's end)
        time.sleep(0.5)  # let the last ones leave
        sub.undeclare()
        print(json.dumps({"sent": sent, "elapsed_s": elapsed, "done_wall_s": done_wall_s}), flush=True)


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2], int(sys.argv[3]), float(sys.argv[4]), int(sys.argv[5]))
