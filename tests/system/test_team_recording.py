"""The monitor's Rerun recording of a networked run, read back with the recorder's readers: what it
holds, that it agrees with the run's other files, that it survives Ctrl-C, that it looks like the
in-process simulation's, that a wall-clock run's recording opens on sim_time with trails and renders
its Team panel, and that the monitor commands nothing and holds nothing up (a run whose monitor is
killed drives the robots exactly as one where it is not). Every process a test causes is ended by its
pid (the Reaper), and each test asserts that none is left."""

from __future__ import annotations

import math
import signal
import subprocess
import time

import numpy as np
import pytest

from formation.tools.recording import blueprint_timeline, entity_paths, read_scalars, row_count
from formation.tools.recording.readback import chunk_count, read_table, timelines
from formation.tools.viewer.snapshot import SnapshotError, snapshot
from formation.tools.viewer.verify import verify
from tests.procs import REPO, LauncherProcess, Reaper, alive, child_with, formation_cmd, fresh_namespace, read_json
from tests.tools.viewer._helpers import needs_vulkan
from tests.tools.viewer.test_snapshot import SCENE, TRAIL_STRIP, _drawn

pytestmark = pytest.mark.network

START_TIMEOUT_S = 60.0
RUN_TIMEOUT_S = 90.0
DURATION_S = 3.0
FOLLOWERS = (1, 2, 3, 4, 5)
ROBOTS = (1, 2, 3, 4, 5, 6)
LOCKSTEP = ["--clock", "lockstep", "--scenario", "paper-100hz", "--duration", str(DURATION_S), "--seed", "1"]
WALL_DURATION_S = 6.0
WALL_RENDERS = 2  # the viewer tests render a wall-clock-shaped recording 4 times; this is the real one
KILL_AFTER_S = 0.3  # after "[run] started": a lockstep run of 3 s takes about 1.5 s of wall time here


@pytest.fixture
def reaper():
    r = Reaper()
    try:
        yield r
    finally:
        r.cleanup()


@pytest.fixture(scope="module")
def lockstep_pair(tmp_path_factory):
    """Two ``formation run --clock lockstep`` runs of paper-100hz (3 s, seed 1); in the second the
    monitor is SIGKILLed shortly after the start. name -> (rc, out, output)."""
    reaper = Reaper()
    done = {}
    try:
        for name in ("normal", "killed"):
            out = tmp_path_factory.mktemp(f"rec-{name}")
            ns = fresh_namespace(f"rec-{name}")
            run = LauncherProcess(LOCKSTEP, out, ns, reaper)
            children = run.wait_spawned(START_TIMEOUT_S)
            assert len(children) == 8, run.output
            assert run.wait_for("[run] started", START_TIMEOUT_S), run.output
            if name == "killed":
                time.sleep(KILL_AFTER_S)
                monitor = child_with(ns, "formation.tools.cli.main", "monitor")
                assert monitor is not None and monitor in children, run.output
                monitor.send_signal(signal.SIGKILL)
            rc = run.wait(RUN_TIMEOUT_S)
            done[name] = (rc, out, run.output)
            assert not alive(children) and not reaper.survivors()
        yield done
    finally:
        reaper.cleanup()


# ---------------------------------------------------------------- 1. the recording of a lockstep run


def test_lockstep_recording_holds_the_run(lockstep_pair):
    rc, out, output = lockstep_pair["normal"]
    assert rc == 0, output
    rrd = out / "recording.rrd"
    verify(rrd)
    assert blueprint_timeline(rrd) == "sim_time"
    paths = entity_paths(rrd, temporal_only=True)
    want = {"/errors/E", "/world/robots", "/events"}
    want |= {f"/errors/{f}" for f in FOLLOWERS} | {f"/torques/{r}" for r in ROBOTS}
    assert want <= paths, sorted(want - paths)
    m = read_json(out / "metrics.json")
    assert m["samples"] == round(DURATION_S * 100) == 300  # duration x sensor rate
    assert row_count(rrd, "errors/E") == m["samples"]
    t, E = read_scalars(rrd, "errors/E")
    assert E.shape == (m["samples"], 1)
    with np.load(out / "timeseries.npz") as ts:
        np.testing.assert_allclose(t, ts["time"], rtol=0.0, atol=1e-9)
        np.testing.assert_allclose(E[:, 0], ts["E"], rtol=1e-12, atol=0.0)
        for k, f in enumerate(FOLLOWERS):
            _t, e = read_scalars(rrd, f"errors/{f}")
            np.testing.assert_allclose(e, ts["errors"][:, k, :], rtol=1e-12, atol=0.0, err_msg=f"errors/{f}")
        for k, r in enumerate(ROBOTS):
            assert row_count(rrd, f"torques/{r}") == len(ts["time_control"]) == 300
            _t, tau = read_scalars(rrd, f"torques/{r}")
            np.testing.assert_allclose(tau, ts["torques"][:, k, :], rtol=1e-12, atol=0.0, err_msg=f"torques/{r}")
    assert math.isclose(m["final_E"], float(E[-1, 0]), rel_tol=1e-12, abs_tol=0.0)


# ---------------------------------------------------------------- 2. the monitor commands nothing


def test_killing_the_monitor_changes_nothing_the_robots_do(lockstep_pair):
    rc_normal, normal, out_normal = lockstep_pair["normal"]
    rc, killed, output = lockstep_pair["killed"]
    assert rc_normal == 0, out_normal
    assert "monitor exited with code -9 during the run" in output, output  # killed mid-run, not after it
    assert rc == 1, output
    with np.load(normal / "ground_truth.npz") as a, np.load(killed / "ground_truth.npz") as b:
        assert a["states"].shape == b["states"].shape == (300, 6, 5)
        assert np.array_equal(a["states"], b["states"]), "the monitor's death changed the robots' motion"
        assert np.array_equal(a["time"], b["time"])
    for name in ("plant", "leader", *(f"agent-{f}" for f in FOLLOWERS)):
        log = (killed / "logs" / f"{name}.log").read_text()
        assert "done" in log and "(end of run)" in log, f"{name} did not finish its run:\n{log}"
    assert "monitor: 300 samples" not in (killed / "logs" / "monitor.log").read_text()


def test_metrics_of_a_run_without_its_monitor_come_from_the_ground_truth(lockstep_pair):
    _rc, normal, _out = lockstep_pair["normal"]
    rc, killed, output = lockstep_pair["killed"]
    assert rc == 1, output
    assert "metrics.json computed from the plant's ground truth" in output, output
    m = read_json(killed / "metrics.json")
    assert "ground_truth" in m["source"], m.get("source")
    assert "monitor" in m["run"]["failure"] and "-9" in m["run"]["failure"], m["run"]
    assert m["samples"] == 300 and "monitor" not in m  # no monitor figures: it died
    want = read_json(normal / "metrics.json")
    assert m["indices"]["paper"] == want["indices"]["paper"]  # the same E(t), from the same states
    assert m["final_E"] == want["final_E"]


def test_a_run_without_its_monitor_is_reported_failed_in_metrics(lockstep_pair):
    """The launcher exits 1 and its comment says the run "still ends as failed": metrics.json says so too."""
    rc, killed, output = lockstep_pair["killed"]
    assert rc == 1, output
    run = read_json(killed / "metrics.json")["run"]
    assert run["exit"] == "failed", f"launcher exit code 1 but metrics.json run.exit = {run['exit']!r}: {run}"


# (3. an interrupted run's recording: tests/test_team.py::test_sigint_stops_every_process_and_keeps_results)


# ---------------------------------------------------------------- 4. simulate --rerun looks the same


def _series_entities(paths: set[str]) -> set[str]:
    return {p for p in paths if p.startswith(("/errors/", "/torques/"))}


def test_simulate_recording_has_the_networked_entities(tmp_path, lockstep_pair):
    out = tmp_path / "sim"
    done = subprocess.run(
        [*formation_cmd(), "simulate", "--rerun", "--duration", "2", "--out", str(out)],
        cwd=REPO,
        stdin=subprocess.DEVNULL,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 0, done.stdout + done.stderr
    sim_rrd = out / "recording.rrd"
    verify(sim_rrd)
    assert blueprint_timeline(sim_rrd) == "sim_time"
    _rc, normal, _output = lockstep_pair["normal"]
    sim = _series_entities(entity_paths(sim_rrd, temporal_only=True))
    net = _series_entities(entity_paths(normal / "recording.rrd", temporal_only=True))
    want = {"/errors/E"} | {f"/errors/{f}" for f in FOLLOWERS} | {f"/torques/{r}" for r in ROBOTS}
    assert sim == net == want, (sorted(sim ^ net), sorted(want))
    m = read_json(out / "metrics.json")
    assert row_count(sim_rrd, "errors/E") == m["samples"]
    _t, E = read_scalars(sim_rrd, "errors/E")
    assert math.isclose(float(E[-1, 0]), m["final_E"], rel_tol=1e-12, abs_tol=0.0)


# ---------------------------------------------------------------- 5. a wall-clock run's recording


@pytest.fixture(scope="module")
def wall_run(tmp_path_factory):
    """``formation run`` paced by the wall clock (paper-100hz, 6 s): (rc, out, output)."""
    reaper = Reaper()
    try:
        out = tmp_path_factory.mktemp("rec-wall")
        ns = fresh_namespace("rec-wall")
        run = LauncherProcess(["--scenario", "paper-100hz", "--duration", str(WALL_DURATION_S)], out, ns, reaper)
        children = run.wait_spawned(START_TIMEOUT_S)
        assert run.wait_for("[run] started", START_TIMEOUT_S), run.output
        rc = run.wait(RUN_TIMEOUT_S)
        assert not alive(children) and not reaper.survivors()
        yield rc, out, run.output
    finally:
        reaper.cleanup()


def test_wall_clock_recording_is_on_sim_time_with_trails(wall_run):
    rc, out, output = wall_run
    assert rc == 0, output
    rrd = out / "recording.rrd"
    verify(rrd)
    assert blueprint_timeline(rrd) == "sim_time"  # the timeline it opens on, whatever the clock
    frames = round(WALL_DURATION_S * 20)  # the scene at 20 Hz of simulated time
    for entity in ("world/robots", "world/trails", "world/leader_path", "errors/E", "torques/1"):
        assert timelines(rrd, entity) == {"sim_time", "wall_time"}, entity
    assert row_count(rrd, "world/trails") == row_count(rrd, "world/robots") == frames
    t, _E = read_scalars(rrd, "errors/E")  # sim_time: seconds from the start of the run
    with np.load(out / "timeseries.npz") as ts:
        np.testing.assert_allclose(t, ts["time"], rtol=0.0, atol=1e-9)
    assert t[0] == 0.0
    # a file-only recorder sends 1000-row chunks: the viewer assembles the scene quickly
    assert chunk_count(rrd, "errors/E") <= 2 and chunk_count(rrd) < 400, chunk_count(rrd)


def test_the_normal_end_of_a_wall_clock_run_is_not_a_warning(wall_run):
    rc, out, output = wall_run
    assert rc == 0, output
    events = read_table(out / "recording.rrd", "events")
    texts = [t[0] for t in events.column("TextLog:text").to_pylist()]
    levels = [lv[0] for lv in events.column("TextLog:level").to_pylist()]
    downs = [(text, level) for text, level in zip(texts, levels, strict=True) if " down" in text]
    # processes go away at the end; the monitor sees those that leave before it does itself
    assert downs, texts
    assert all(level == "INFO" and "end of run" in text for text, level in downs), downs


@needs_vulkan
def test_wall_clock_recording_renders_the_team(wall_run, tmp_path):
    rc, out, output = wall_run
    assert rc == 0, output
    drawn = []
    for i in range(WALL_RENDERS):
        png = tmp_path / f"wall-{i}.png"
        try:
            snapshot(out, png, width=960, height=540, timeout_s=90)
        except SnapshotError as exc:
            if "mesa-vulkan-drivers" in str(exc):
                pytest.skip(str(exc))
            raise
        data = png.read_bytes()
        drawn.append((_drawn(data, *SCENE), _drawn(data, *TRAIL_STRIP)))
    assert all(scene > 0.01 for scene, _ in drawn), drawn  # (scene, trail strip) drawn fractions
    assert all(trails > 0.003 for _, trails in drawn), drawn  # the trails reach the left of the panel
