"""formation.tools.recording.recorder: TeamRecorder's streams, timelines, chunking, events and lifecycle,
checked by reading the .rrd back."""

from __future__ import annotations

import socket
import time

import numpy as np
import pytest
import rerun as rr

from formation import scenario as scenario_mod
from formation.simulation import simulate
from formation.tools.recording import (
    HEALTH_COLOURS,
    TeamRecorder,
    chunk_count,
    read_scalars,
    read_table,
    record_run,
    row_count,
    timelines,
)
from formation.tools.recording import recorder as recorder_mod
from tests.tools.recording._runs import short_run, stream


@pytest.fixture(scope="module")
def run():
    return short_run()


@pytest.fixture(scope="module")
def rrd(run, tmp_path_factory):
    return record_run(run, tmp_path_factory.mktemp("rec") / "run.rrd")


class FakeClock:
    """A wall clock the test moves (ns since the epoch)."""

    def __init__(self) -> None:
        self.ns = 1_797_000_000_000_000_000

    def __call__(self) -> int:
        return self.ns


def test_streaming_equals_batch(rrd, run, tmp_path):
    # flush_rows that does not divide the row counts, so partial buffers are flushed too
    streamed = stream(run, tmp_path / "streamed.rrd", flush_rows=37, flush_interval_s=1e9)
    for entity in ("errors/E", "errors/3", "torques/6", "control/S/2"):
        t_a, v_a = read_scalars(rrd, entity)
        t_b, v_b = read_scalars(streamed, entity)
        np.testing.assert_array_equal(t_a, t_b)
        np.testing.assert_array_equal(v_a, v_b)
    for entity in ("world/robots", "world/trails", "world/links"):
        assert row_count(streamed, entity) == row_count(rrd, entity), entity


def test_a_file_only_recorder_writes_large_chunks_a_live_one_small(run, tmp_path):
    """Thousands of small chunks made the viewer draw an empty Team panel while it fetched them."""
    file_only = TeamRecorder(run.scenario, path=tmp_path / "x.rrd")
    assert (file_only.flush_rows, file_only.flush_interval_s) == (
        recorder_mod.FILE_FLUSH_ROWS,
        recorder_mod.FILE_FLUSH_INTERVAL_S,
    )
    file_only.close()
    longer = short_run(10.0)  # 1000 samples
    many = stream(longer, tmp_path / "small.rrd", flush_rows=recorder_mod.FLUSH_ROWS, flush_interval_s=1e9)
    few = stream(longer, tmp_path / "large.rrd")  # the file-only defaults
    assert chunk_count(many, "errors/E") == 10
    assert chunk_count(few, "errors/E") == 1
    assert chunk_count(few) * 3 < chunk_count(many), (chunk_count(few), chunk_count(many))
    np.testing.assert_array_equal(read_scalars(few, "errors/E")[1], read_scalars(many, "errors/E")[1])


def test_wall_time_is_a_second_timeline_on_every_row(run, tmp_path):
    clock = FakeClock()
    path = tmp_path / "wall.rrd"
    with TeamRecorder(run.scenario, path=path, wall_time=True, wall_clock_ns=clock, flush_rows=50) as rec:
        rec.set_link_health({e: "fresh" for e in rec.edges})
        rec.log_process(0.0, "plant", True)
        for k in range(len(run.t)):
            clock.ns += 10_000_000  # 10 ms of wall time per sample
            rec.log_ground_truth(run.t[k], run.states[k], run.errors[k])
            rec.log_control(run.t_control[k], run.torques[k], run.u[k], run.S[k], run.rho[k])
    for entity in ("errors/E", "torques/1", "world/robots", "world/trails", "events"):
        assert timelines(path, entity) == {"sim_time", "wall_time"}, entity
    table = read_table(path, "errors/E")
    wall = table.column("wall_time").cast("int64").to_numpy()
    np.testing.assert_array_equal(np.diff(wall), 10_000_000)
    # sim_time is what the scene and series are drawn on: the run's own time, from 0
    np.testing.assert_allclose(read_scalars(path, "errors/E")[0], run.t, atol=1e-9)
    assert row_count(path, "world/trails") == row_count(path, "world/robots") > 0


def test_network_timing_ages_events(run, tmp_path):
    s = run.scenario
    path = tmp_path / "live.rrd"
    with TeamRecorder(s, path=path, recording_id="test-live", wall_time=True, flush_rows=10) as rec:
        for k in range(25):
            t = k * 0.01
            health = {(6, 1): "fresh", (1, 2): "lost" if k >= 20 else "late"}
            # (5, 1) is not a graph edge: it gets a series, not a line in the scene
            rec.log_links(t, health, {(6, 1): 1.0 + k, (5, 1): 3.0}, {(1, 2): 0.5})
            rec.log_ground_truth(t, run.states[k], run.errors[k])
            rec.log_plant_timing(t, lateness_ms=0.1 * k, overruns=k // 10)
            rec.log_input_ages(t, 4, {2: 0.01, 5: 0.02 + k * 1e-3})
            if k == 12:
                rec.flush()  # a mid-run flush changes nothing in what is recorded
        rec.log_event(0.1, "link 1->2 cut", level="warning")
    assert rr.chunk.RrdReader(path).recordings()[0].recording_id == "test-live"
    t, lat = read_scalars(path, "network/6-1/latency_ms")
    np.testing.assert_allclose(t, np.arange(25) * 0.01, atol=1e-9)
    np.testing.assert_array_equal(lat[:, 0], 1.0 + np.arange(25))
    assert row_count(path, "network/1-2/loss") == 25
    assert row_count(path, "network/5-1/latency_ms") == 25
    _, lateness = read_scalars(path, "plant/lateness_ms")
    np.testing.assert_allclose(lateness[:, 0], 0.1 * np.arange(25))
    _, overruns = read_scalars(path, "plant/overruns")
    np.testing.assert_array_equal(overruns[:, 0], np.arange(25) // 10)
    _, age = read_scalars(path, "input_ages/4/5")
    np.testing.assert_allclose(age[:, 0], 0.02 + np.arange(25) * 1e-3)
    events = read_table(path, "events")
    assert events.column("TextLog:level").to_pylist() == [["WARN"]]
    # the last scene frame draws link 1->2 red (lost), 6->1 green
    colours = read_table(path, "world/links").column("LineStrips2D:colors")[-1].as_py()
    edges = s.graph.edges()

    def rgba(name: str) -> int:
        r, g, b, a = HEALTH_COLOURS[name]
        return (r << 24) | (g << 16) | (b << 8) | a

    assert colours[edges.index((1, 2))] == rgba("lost")
    assert colours[edges.index((6, 1))] == rgba("fresh")
    assert colours[edges.index((2, 4))] == rgba("unknown")


def test_a_process_going_away_at_the_end_is_the_normal_end(run, tmp_path):
    path = tmp_path / "events.rrd"
    end = run.scenario.duration_s - 1.0 / run.scenario.rates.sensor_hz  # the last sensor instant
    with TeamRecorder(run.scenario, path=path) as rec:
        rec.log_process(0.0, "leader", True)
        rec.log_process(0.5, "agent/3", False)  # mid-run: a failure
        rec.log_process(end, "leader", False)  # at the end: expected
        rec.log_process(0.7, "agent/4", False, run_over=True)  # the caller knows better
        rec.log_process(end, "agent/5", False, run_over=False)
    events = read_table(path, "events")
    got = list(
        zip(
            [t[0] for t in events.column("TextLog:text").to_pylist()],
            [lv[0] for lv in events.column("TextLog:level").to_pylist()],
            strict=True,
        )
    )
    assert sorted(got) == sorted(
        [
            ("process leader up", "INFO"),
            ("process agent/3 down during the run", "WARN"),
            ("process leader down (end of run)", "INFO"),
            ("process agent/4 down (end of run)", "INFO"),
            ("process agent/5 down during the run", "WARN"),
        ]
    )


def test_close_twice_and_log_after_close(run, tmp_path):
    rec = TeamRecorder(run.scenario, path=tmp_path / "twice.rrd")
    rec.log_ground_truth(0.0, run.states[0], run.errors[0])
    rec.close()
    rec.close()
    assert rec.closed
    # late callbacks after close are ignored, not errors
    rec.log_ground_truth(0.01, run.states[1], run.errors[1])
    rec.log_control(0.01, run.torques[1], run.u[1], run.S[1], run.rho[1])
    rec.log_event(0.01, "late")
    rec.flush()
    assert row_count(tmp_path / "twice.rrd", "errors/E") == 1
    assert row_count(tmp_path / "twice.rrd", "torques/1") == 0


def test_rows_are_copied_when_buffered(run, tmp_path):
    """The monitor reuses its arrays; a buffered row must keep the values it was given."""
    states, errors = run.states[0].copy(), run.errors[0].copy()
    path = tmp_path / "copy.rrd"
    with TeamRecorder(run.scenario, path=path) as rec:
        rec.log_ground_truth(0.0, states, errors)
        errors[:] = 99.0
    np.testing.assert_array_equal(read_scalars(path, "errors/1")[1][0], run.errors[0, 0])


def test_serve_grpc_on_loopback(run):
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]
    rec = TeamRecorder(run.scenario, serve_grpc_port=port, recording_id="served")
    try:
        assert rec.serve_url == f"rerun+http://127.0.0.1:{port}/proxy"
        assert (rec.flush_rows, rec.flush_interval_s) == (recorder_mod.FLUSH_ROWS, recorder_mod.FLUSH_INTERVAL_S)
        with socket.create_connection(("127.0.0.1", port), timeout=2.0):
            pass  # the server listens on loopback
        rec.log_ground_truth(0.0, run.states[0], run.errors[0])
    finally:
        started = time.monotonic()
        rec.close()
    assert time.monotonic() - started < 2.0


def test_bad_arguments(run):
    with pytest.raises(ValueError, match="sink"):
        TeamRecorder(run.scenario)
    with pytest.raises(ValueError, match="scene_hz must be > 0, got 0"):
        TeamRecorder(run.scenario, path="/nonexistent/never.rrd", scene_hz=0)


def test_record_run_timing_paper_1khz(tmp_path, capsys):
    """A 15 s paper run at 1 kHz (15 000 samples, 6 robots): time it (printed, not asserted)."""
    record = simulate(scenario_mod.load("paper"))
    started = time.perf_counter()
    path = record_run(record, tmp_path / "paper.rrd")
    elapsed = time.perf_counter() - started
    with capsys.disabled():
        size_mb = path.stat().st_size / 1e6
        print(f"\nrecord_run: 15 s paper run at 1 kHz -> {elapsed:.2f} s, {size_mb:.1f} MB")
    assert row_count(path, "errors/E") == 15_000
    _, E = read_scalars(path, "errors/E")
    np.testing.assert_array_equal(E[:, 0], record.E)
