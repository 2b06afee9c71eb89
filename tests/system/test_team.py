"""The team as processes over Zenoh on 127.0.0.1: ``formation run`` against the in-process simulation,
in wall-clock time, with a process killed, interrupted, two runs side by side, and under malformed
traffic. Every process a test causes is ended by its pid in the test's ``finally`` (the ``reaper``
fixture), and each test asserts that none is left."""

from __future__ import annotations

import math
import re
import signal
import threading
import time
from pathlib import Path

import msgpack
import numpy as np
import pytest
import zenoh

from formation import scenario as scenario_mod
from formation.net import wire
from formation.net.bus import make_config
from formation.simulation import simulate
from formation.tools.launcher.launcher import Launcher
from formation.tools.recording import read_scalars, row_count
from formation.tools.viewer.verify import verify
from tests.procs import LauncherProcess, Reaper, alive, child_with, free_port, fresh_namespace, processes_of, read_json

pytestmark = pytest.mark.network

LAWS = ("soca", "dsmc", "adfoftsmc", "adfoftsmc-paper")
E0_PAPER_100HZ = 2.0255  # E(0) of paper-100hz (initial poses), m
CONVERGED_E = 0.5  # a wall-clock run of 5 s ends well below this (about 0.12 m); a broken one does not
# latency of the last command to the plant (p99 about 6 ms idle, maxima of 25-45 ms seen on this loaded
# 2-core machine, a trip 95 ms late once at load 7) + the plant loop's wake-up granularity (10 ms); a
# watchdog that trips three times its timeout after the death, or never, fails
WATCHDOG_MARGIN_MS = 200.0
START_TIMEOUT_S = 60.0
RUN_TIMEOUT_S = 90.0


@pytest.fixture
def reaper():
    r = Reaper()
    try:
        yield r
    finally:
        r.cleanup()


def _paper(**overrides):
    return scenario_mod.load("paper-100hz").with_overrides(**overrides)


def _assert_same_as_simulation(out: Path, controller: str, seed: int | None = None) -> None:
    """metrics.json and ground_truth.npz of a lockstep run equal ``simulate`` of its scenario.toml."""
    s = scenario_mod.load(out / "scenario.toml")
    assert s.controller == controller
    if seed is not None:
        assert s.seed == seed
    ref = simulate(s)
    want = ref.metrics()
    got = read_json(out / "metrics.json")
    assert got["controller"] == controller and got["samples"] == want["samples"]
    assert set(got["indices"]["paper"]) == set(want["indices"]["paper"])
    for name, value in want["indices"]["paper"].items():
        assert math.isclose(got["indices"]["paper"][name], value, rel_tol=1e-9, abs_tol=0.0), (
            f"{controller}: index {name} = {got['indices']['paper'][name]!r}, simulation {value!r}"
        )
    assert math.isclose(got["final_E"], want["final_E"], rel_tol=1e-9, abs_tol=0.0)
    with np.load(out / "ground_truth.npz") as gt:
        assert gt["states"].shape == ref.states.shape
        np.testing.assert_allclose(gt["states"], ref.states, rtol=0.0, atol=1e-12)
        np.testing.assert_allclose(gt["time"], ref.t, rtol=0.0, atol=1e-12)
    with np.load(out / "timeseries.npz") as ts:  # the monitor's view of the same run
        np.testing.assert_allclose(ts["states"], ref.states, rtol=0.0, atol=1e-12)


def _assert_same_control_as_simulation(out: Path) -> None:
    """The monitor's control rows (torques, u, S, rho) and the metrics made from them equal the simulation's."""
    ref = simulate(scenario_mod.load(out / "scenario.toml"))
    want = ref.metrics()
    got = read_json(out / "metrics.json")
    with np.load(out / "timeseries.npz") as ts:
        assert len(ts["time_control"]) == len(ref.t_control), (
            f"monitor has {len(ts['time_control'])} control rows, last at t = {ts['time_control'][-1]:.2f} s; "
            f"the simulation {len(ref.t_control)}"
        )
        np.testing.assert_allclose(ts["time_control"], ref.t_control, rtol=0.0, atol=1e-12)
        for name in ("torques", "u", "S", "rho"):
            np.testing.assert_allclose(ts[name], getattr(ref, name), rtol=0.0, atol=1e-12, err_msg=name)
    for name in ("max_abs_torque_Nm", "max_abs_u_mps2", "u_total_variation_mps2", "max_rho"):
        assert math.isclose(got[name], want[name], rel_tol=1e-9, abs_tol=1e-300), name


def _end_children(launcher: Launcher) -> None:
    """An in-process launcher tears its children down itself and reaps them (their pids are then gone);
    this ends, by pid, any child it left running because the run raised."""
    for c in launcher.children:
        if c.proc is not None and c.proc.poll() is None:
            c.proc.kill()
            c.proc.wait(5)


def _no_rejections(out: Path) -> None:
    for f in (out / "diag").glob("*.json"):
        assert read_json(f).get("rejected") == {}, f"{f.name} rejected messages in a clean run"


# ---------------------------------------------------------------- 1. lockstep == in-process simulation


@pytest.fixture(scope="module")
def lockstep_runs(tmp_path_factory):
    """``formation run --clock lockstep`` of 2 s per law (the launcher in-process), run once per module."""
    reaper = Reaper()
    done: dict[str, tuple[int, Path, Launcher]] = {}

    def get(controller: str) -> tuple[int, Path, Launcher]:
        if controller not in done:
            out = tmp_path_factory.mktemp(f"lockstep-{controller}")
            ns = fresh_namespace(f"ls-{controller}")
            reaper.track_namespace(ns)
            launcher = Launcher(
                _paper(controller=controller, duration_s=2.0), out, "lockstep", namespace=ns, echo=False
            )
            try:
                rc = launcher.run()
            finally:
                _end_children(launcher)
            done[controller] = (rc, out, launcher)
            assert not reaper.survivors()
        return done[controller]

    try:
        yield get
    finally:
        reaper.cleanup()


@pytest.mark.parametrize("controller", LAWS)
def test_lockstep_run_equals_simulation(controller, lockstep_runs):
    rc, out, launcher = lockstep_runs(controller)
    assert rc == 0, launcher.failure
    assert len(launcher.children) == 8 and all(c.proc.returncode == 0 for c in launcher.children)
    assert not processes_of(launcher.namespace)
    _assert_same_as_simulation(out, controller)
    _no_rejections(out)


@pytest.mark.parametrize("controller", LAWS)
def test_lockstep_monitor_control_rows_equal_simulation(controller, lockstep_runs):
    rc, out, launcher = lockstep_runs(controller)
    assert rc == 0, launcher.failure
    _assert_same_control_as_simulation(out)


# ---------------------------------------------------------------- 2. wall clock converges


def test_wall_clock_run_converges(tmp_path, reaper):
    ns = fresh_namespace("wall")
    run = LauncherProcess(["--scenario", "paper-100hz", "--duration", "5"], tmp_path, ns, reaper)
    children = run.wait_spawned(START_TIMEOUT_S)
    assert run.wait_for("[run] started", START_TIMEOUT_S), run.output
    assert len(children) == 8
    rc = run.wait(RUN_TIMEOUT_S)
    assert rc == 0, run.output
    m = read_json(tmp_path / "metrics.json")
    assert m["run"]["exit"] == "ok" and m["run"]["namespace"] == ns
    assert m["monitor"]["complete"] and m["samples"] == 500
    with np.load(tmp_path / "timeseries.npz") as ts:
        E = ts["E"]
    assert E[0] == pytest.approx(E0_PAPER_100HZ, abs=1e-3)  # step 0 is the initial poses, exactly
    assert m["final_E"] < CONVERGED_E and m["final_E"] < E[0] / 4, f"final E {m['final_E']:.3f} m"
    if m["realtime"]["kept_up"]:
        # on an overloaded machine a command can be 100 ms late and the watchdog rightly trips; when
        # the plant kept up with the clock, nothing should come that late
        assert all(n == 0 for n in m["realtime"]["watchdog_trips"].values()), m["realtime"]
    for name in ("plant", "leader", "agent-1", "agent-2", "agent-3", "agent-4", "agent-5"):
        assert "done" in (tmp_path / "logs" / f"{name}.log").read_text(), name
    _no_rejections(tmp_path)
    assert not alive(children) and not reaper.survivors()


# ---------------------------------------------------------------- 3. an agent killed mid-run


def _watchdog_events(plant_diag: dict, robot: int) -> list[dict]:
    """The plant's watchdog trips of ``robot`` as {"t_s", "text"} (events are dicts with t_s, robot,
    kind, text; older versions wrote "watchdog: robot R ... at t = T s" strings)."""
    out = []
    for ev in plant_diag.get("events", []):
        if isinstance(ev, dict):
            if ev.get("kind") == "watchdog" and ev.get("robot") == robot:
                out.append(ev)
        elif isinstance(ev, str) and ev.startswith(f"watchdog: robot {robot} "):
            t = re.search(r"at t = ([0-9.]+) s", ev)
            out.append({"t_s": float(t.group(1)) if t else float("nan"), "text": ev})
    return out


def test_killed_agent_stops_the_run_and_trips_the_watchdog(tmp_path, reaper):
    s = _paper()
    ns = fresh_namespace("kill")
    run = LauncherProcess(["--scenario", "paper-100hz", "--duration", "8"], tmp_path, ns, reaper)
    children = run.wait_spawned(START_TIMEOUT_S)
    assert run.wait_for("[run] started", START_TIMEOUT_S), run.output
    time.sleep(2.0)  # t0 is 1 s after the start message: about 1 s into the run
    agent3 = child_with(ns, "--robot", "3")
    assert agent3 is not None and agent3 in children
    agent3.send_signal(signal.SIGKILL)
    rc = run.wait(RUN_TIMEOUT_S)
    out = run.output
    assert rc != 0, out
    assert "FAILED: agent-3 exited" in out, out
    m = read_json(tmp_path / "metrics.json")
    assert m["run"]["exit"] == "failed" and "agent-3" in m["run"]["failure"]
    plant = read_json(tmp_path / "diag" / "plant.json")
    assert plant["watchdog_trips"]["3"] >= 1, plant
    trips = _watchdog_events(plant, 3)
    assert trips and all("robot 3" in ev["text"] and "no command" in ev["text"] for ev in trips), plant["events"]
    # The plant does not record which command of robot 3 came last, nor when. Two estimates of its
    # control instant: the monitor's last complete control row (every robot commanded at that step) and
    # the plant's count of applied commands (one per tick from tick 0 when none was skipped); the later one.
    with np.load(tmp_path / "timeseries.npz") as ts:
        t_last = float(ts["time_control"][-1])
    t_last = max(t_last, (plant["commands_applied"]["3"] - 1) / s.rates.control_hz)
    # the trip the death caused: a busy machine may have tripped it once before, and recovered
    t_trip = next((ev["t_s"] for ev in trips if ev["t_s"] >= t_last), trips[-1]["t_s"])
    # The other robots are not checked: a live robot's watchdog sometimes trips too right after the
    # death (likely the dead peer's link blocking the plant's publications until Zenoh closes it;
    # docs/architecture.md, "Known limits"); the launcher ends the failed run 0.4 s later anyway.
    gap_ms = (t_trip - t_last) * 1000.0
    timeout_ms = s.plant.command_timeout_ms
    # both estimates may name a command the plant never applied (sent as the agent died, or its
    # row assembled from the others): the lower bound allows one control period of that
    period_ms = 1000.0 / s.rates.control_hz
    assert timeout_ms - period_ms <= gap_ms <= timeout_ms + WATCHDOG_MARGIN_MS, (
        f"watchdog tripped {gap_ms:.0f} ms after robot 3's last command (t = {t_last:.3f} s)"
    )
    assert not alive(children) and not reaper.survivors()


# ---------------------------------------------------------------- 4. Ctrl-C


def test_sigint_stops_every_process_and_keeps_results(tmp_path, reaper):
    ns = fresh_namespace("int")
    run = LauncherProcess(["--scenario", "paper-100hz", "--duration", "10"], tmp_path, ns, reaper)
    children = run.wait_spawned(START_TIMEOUT_S)
    assert run.wait_for("[run] started", START_TIMEOUT_S), run.output
    assert len(children) == 8
    time.sleep(2.0)
    run.popen.send_signal(signal.SIGINT)
    t_int = time.monotonic()
    rc = run.wait(30.0)
    took = time.monotonic() - t_int
    out = run.output
    assert rc == 130, out
    assert "interrupted" in out and "sent SIGTERM" not in out and "sent SIGKILL" not in out, out
    assert took < 10.0
    m = read_json(tmp_path / "metrics.json")
    assert m["run"]["exit"] == "interrupted"
    assert 20 <= m["samples"] < 1000 and not m["monitor"]["complete"]
    with np.load(tmp_path / "ground_truth.npz") as gt:
        assert len(gt["time"]) >= m["samples"] and len(gt["time"]) < 1000
    # the recording of an interrupted run is complete and readable, and holds what the monitor kept
    rrd = tmp_path / "recording.rrd"
    verify(rrd)
    assert row_count(rrd, "errors/E") == m["samples"]
    with np.load(tmp_path / "timeseries.npz") as ts:
        _t, E = read_scalars(rrd, "errors/E")
        np.testing.assert_allclose(E[:, 0], ts["E"], rtol=1e-12, atol=0.0)
    assert not alive(children) and not reaper.survivors()


# ---------------------------------------------------------------- 5. two runs at once


def test_two_runs_in_two_namespaces_do_not_interfere(tmp_path, reaper):
    specs = [("soca", 1), ("dsmc", 2)]
    runs = []
    for law, seed in specs:
        out = tmp_path / law
        args = ["--clock", "lockstep", "--scenario", "paper-100hz", "--duration", "2"]
        args += ["--controller", law, "--seed", str(seed)]
        runs.append(LauncherProcess(args, out, fresh_namespace(f"two-{law}"), reaper))
    children = []
    for run in runs:
        children += run.wait_spawned(START_TIMEOUT_S)
        assert run.wait_for("[run] started", START_TIMEOUT_S), run.output
    for run in runs:
        assert run.wait(RUN_TIMEOUT_S) == 0, run.output
    for (law, seed), run in zip(specs, runs):
        assert read_json(run.out / "metrics.json")["run"]["namespace"] == run.namespace
        _assert_same_as_simulation(run.out, law, seed)
        _no_rejections(run.out)
    assert len(children) == 16 and not alive(children) and not reaper.survivors()


# ---------------------------------------------------------------- 6. malformed traffic

_GOOD = {
    "sensor": lambda r: {"robot": r, "step": 100, "t_s": 0.1, "state": [0.0] * 5},
    "cmd": lambda r: {"robot": r, "step": 100, "t_s": 0.1, "mode": "torque", "tau": [0.0, 0.0]},
    "share": lambda r: {
        "robot": r,
        "step": 100,
        "t_s": 0.1,
        **{k: [0.0, 0.0] for k in ("z", "vel", "u", "S", "rho")},
    },
    "clock": lambda r: {"step": 100, "t_s": 0.1},
    "start": lambda r: {"t0_wall_s": time.time(), "clock": "wall", "roles": ["plant"]},
    "stop": lambda r: {"reason": "malformed test message"},
    "diag": lambda r: {"role": "intruder", "body": {}},
}
_STRING_FOR_NUMBER = {"sensor": "step", "cmd": "step", "share": "t_s", "clock": "step", "start": "t0_wall_s"}
_VECTOR = {"sensor": "state", "cmd": "tau", "share": "z"}


def _malformed(msg_type: str, robot: int | None) -> list[tuple[str, bytes]]:
    """(reason the receiver must count, payload): every one invalid, none a usable message."""

    def body(**changes):
        b = msgpack.unpackb(wire.encode(msg_type, "intruder", 1, _GOOD[msg_type](robot)))
        for k, v in changes.items():
            if v is None:
                b.pop(k)
            else:
                b[k] = v
        return msgpack.packb(b, use_bin_type=True)

    out = [
        ("garbage", b"\xc1\xc1 this is not msgpack"),
        ("garbage", msgpack.packb([1.0, 2.0, 3.0])),
        ("bad_version", body(v=wire.SCHEMA_VERSION + 1)),
        ("bad_version", body(v=None)),
        ("not_finite", body(sent_s=float("nan"))),
        ("missing_field", body(seq=None)),
    ]
    if msg_type in _STRING_FOR_NUMBER:
        out.append(("bad_type", body(**{_STRING_FOR_NUMBER[msg_type]: "12"})))
    if msg_type == "stop":
        out.append(("bad_type", body(reason=5)))
        out.append(("missing_field", body(reason=None)))
    if msg_type == "diag":
        out.append(("bad_type", body(body="not a map")))
    if msg_type == "start":
        out.append(("bad_type", body(roles="plant")))
    if msg_type in _VECTOR:
        vec = _VECTOR[msg_type]
        n = len(_GOOD[msg_type](robot)[vec])
        out.append(("bad_shape", body(**{vec: [0.0] * (n + 1)})))
        out.append(("bad_type", body(**{vec: ["0"] * n})))
        out.append(("not_finite", body(**{vec: [float("nan")] + [0.0] * (n - 1)})))
        out.append(("not_finite", body(**{vec: [float("inf")] + [0.0] * (n - 1)})))
    if msg_type == "cmd":
        out.append(("bad_type", body(mode="warp")))
        out.append(("bad_type", body(type="sensor", state=[0.0] * 5)))  # a sensor message on a cmd key
    return out


def _expected_rejections(s, keys: dict[str, list[tuple[str, bytes]]]) -> dict[str, dict[str, int]]:
    """Per process, reason -> count, from who subscribes which key in wall-clock mode."""

    def count(key_suffixes):
        c: dict[str, int] = {}
        for k in key_suffixes:
            for reason, _ in keys[k]:
                c[reason] = c.get(reason, 0) + 1
        return c

    control = ["ctl/start", "ctl/stop"]
    want = {"plant": count([f"robot/{r}/cmd" for r in s.robot_ids] + control)}
    want["leader"] = count([f"robot/{s.leader.id}/sensor", *control])
    for f in s.followers:
        want[f"agent-{f.id}"] = count([f"robot/{f.id}/sensor", *(f"robot/{j}/share" for j in f.hears), *control])
    want["monitor"] = count(
        [f"robot/{r}/{kind}" for r in s.robot_ids for kind in ("sensor", "cmd", "share")] + ["diag/x", *control]
    )
    return want


def _run_with_intruder(s, out: Path, reaper: Reaper, messages: dict[str, list[bytes]]) -> tuple[int, Launcher, int]:
    """A wall-clock run (the launcher in-process) whose every child also connects to a Zenoh session of
    this test, which publishes ``messages`` (key suffix under formation/<ns>/ -> payloads) 0.5 s into
    the run. Returns the launcher's exit code, the launcher and how many payloads went out."""
    ns = fresh_namespace("intruder")
    reaper.track_namespace(ns)
    port = free_port()
    sent = [0]
    failure: list[BaseException] = []
    running = threading.Event()
    quit_ = threading.Event()
    session = zenoh.open(make_config([f"tcp/127.0.0.1:{port}"], []))

    def intrude() -> None:
        try:
            if not running.wait(START_TIMEOUT_S) or quit_.is_set():
                raise RuntimeError("no sensor message reached the test's session")
            time.sleep(0.5)  # well inside the run (t about 0.5 s of 5 s)
            for suffix, payloads in messages.items():
                pub = session.declare_publisher(
                    f"formation/{ns}/{suffix}", congestion_control=zenoh.CongestionControl.BLOCK
                )
                for payload in payloads:
                    pub.put(payload)
                    sent[0] += 1
                pub.undeclare()
        except BaseException as exc:
            failure.append(exc)

    try:
        sub = session.declare_subscriber(f"formation/{ns}/robot/*/sensor", lambda _sample: running.set())
        thread = threading.Thread(target=intrude, daemon=True)
        thread.start()
        mine = ["--connect", f"tcp/127.0.0.1:{port}"]
        extra = {role: mine for role in ("plant", "leader", "agent", "monitor")}
        launcher = Launcher(s, out, "wall", namespace=ns, echo=False, extra_args=extra)
        try:
            rc = launcher.run()
        finally:
            quit_.set()
            running.set()
            thread.join(10.0)
            sub.undeclare()
            _end_children(launcher)
    finally:
        session.close()
    assert not failure, failure
    assert not processes_of(ns)
    return rc, launcher, sent[0]


def test_malformed_messages_are_counted_and_ignored(tmp_path, reaper):
    s = _paper(duration_s=5.0)
    keys: dict[str, list[tuple[str, bytes]]] = {}
    for r in s.robot_ids:
        for kind in ("sensor", "cmd", "share"):
            keys[f"robot/{r}/{kind}"] = _malformed(kind, r)
    keys["clock"] = _malformed("clock", None)
    keys["ctl/start"] = _malformed("start", None)
    keys["ctl/stop"] = _malformed("stop", None)
    keys["diag/x"] = _malformed("diag", None)
    messages = {k: [payload for _reason, payload in v] for k, v in keys.items()}
    rc, launcher, sent = _run_with_intruder(s, tmp_path, reaper, messages)
    assert sent == sum(len(p) for p in keys.values())
    assert rc == 0, launcher.failure
    assert all(c.proc.returncode == 0 for c in launcher.children)
    m = read_json(tmp_path / "metrics.json")
    assert m["run"]["exit"] == "ok" and m["monitor"]["complete"]
    assert m["final_E"] < CONVERGED_E, m["final_E"]
    got = {name: read_json(tmp_path / "diag" / f"{name}.json")["rejected"] for name in ("plant", "leader")}
    for f in s.followers:
        got[f"agent-{f.id}"] = read_json(tmp_path / "diag" / f"agent-{f.id}.json")["rejected"]
    got["monitor"] = m["monitor"]["rejected"]  # the monitor writes no diag file
    assert got == _expected_rejections(s, keys)
    plant = read_json(tmp_path / "diag" / "plant.json")
    if m["realtime"]["kept_up"]:  # an overloaded machine may delay a command past the watchdog
        assert all(n == 0 for n in plant["watchdog_trips"].values())
    assert not reaper.survivors()


def test_messages_from_far_in_the_future_do_not_take_a_robot_out(tmp_path, reaper):
    s = _paper(duration_s=5.0)
    far = 10**9  # a physics step (11.6 days at 1 kHz) far past the run's 5000
    sensor = {"robot": 3, "step": far, "t_s": far / 1000.0, "state": [0.0] * 5}
    cmd = {"robot": 2, "step": far, "t_s": far / 1000.0, "mode": "torque", "tau": [0.0, 0.0]}
    messages = {
        "robot/3/sensor": [wire.encode("sensor", "intruder", 1, sensor)],
        "robot/2/cmd": [wire.encode("cmd", "intruder", 1, cmd)],
    }
    rc, launcher, sent = _run_with_intruder(s, tmp_path, reaper, messages)
    assert sent == 2 and rc == 0, launcher.failure
    assert not reaper.survivors()
    plant = read_json(tmp_path / "diag" / "plant.json")
    m = read_json(tmp_path / "metrics.json")
    # a future-stamped command must not make the plant drop robot 2's real ones (its trips would show it)
    assert all(n == 0 for n in plant["commands_stale"].values()), plant["commands_stale"]
    if m["realtime"]["kept_up"]:
        assert all(n == 0 for n in plant["watchdog_trips"].values()), plant["watchdog_trips"]
    assert m["final_E"] < CONVERGED_E, m["final_E"]
