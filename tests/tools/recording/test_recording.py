"""formation.tools.recording.recording: the Rerun layer, checked by reading the .rrd back with rerun's own reader."""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pyarrow as pa
import pytest
import rerun as rr

from formation import scenario as scenario_mod
from formation.simulation import simulate
from formation.tools.recording.recording import (
    HEALTH_COLOURS,
    SCENE_HZ,
    TeamRecorder,
    entity_paths,
    read_scalars,
    record_run,
    row_count,
)

RERUN_EXE = Path(sys.executable).with_name("rerun")
DURATION_S = 2.0


@pytest.fixture(scope="module")
def short_run():
    return simulate(scenario_mod.load("paper-100hz").with_overrides(duration_s=DURATION_S))


@pytest.fixture(scope="module")
def rrd(short_run, tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("rrd") / "run.rrd"
    assert record_run(short_run, path) == path
    return path


def _stream(record, path: Path, **kwargs) -> Path:
    """The same run fed row by row, as the monitor would."""
    with TeamRecorder(record.scenario, path=path, **kwargs) as rec:
        rec.set_link_health({e: "fresh" for e in rec.edges})
        for k in range(len(record.t)):
            rec.log_ground_truth(record.t[k], record.states[k], record.errors[k])
        for k in range(len(record.t_control)):
            rec.log_control(record.t_control[k], record.torques[k], record.u[k], record.S[k], record.rho[k])
    return path


def test_file_written(rrd):
    assert rrd.is_file() and rrd.stat().st_size > 10_000


def test_entities(rrd, short_run):
    s = short_run.scenario
    paths = entity_paths(rrd, temporal_only=True)
    expected = {"/errors/E", "/events", "/world/robots", "/world/headings", "/world/trails", "/world/leader_path"}
    expected |= {"/world/formation/slots", "/world/links"}
    expected |= {f"/errors/{f.id}" for f in s.followers}
    expected |= {f"/torques/{r}" for r in s.robot_ids}
    expected |= {f"/control/{q}/{f.id}" for q in ("u", "S", "rho") for f in s.followers}
    assert expected <= paths, sorted(expected - paths)


def test_row_counts(rrd, short_run):
    s = short_run.scenario
    samples = round(DURATION_S * s.rates.sensor_hz)
    assert len(short_run.t) == samples
    assert row_count(rrd, "errors/E") == samples
    for f in s.followers:
        assert row_count(rrd, f"errors/{f.id}") == samples
    assert row_count(rrd, "torques/6") == len(short_run.t_control)
    # the scene is decimated to SCENE_HZ
    assert row_count(rrd, "world/robots", "Points2D:positions") == round(DURATION_S * SCENE_HZ)


def test_E_and_errors_read_back_exactly(rrd, short_run):
    t, E = read_scalars(rrd, "errors/E")
    assert E.shape == (len(short_run.t), 1)
    # Scalars are float64 in rerun 0.41: no rounding at all.
    np.testing.assert_array_equal(E[:, 0], short_run.E)
    # sim_time is stored in integer ns (rounded): within 1 ns of the record's times
    np.testing.assert_allclose(t, short_run.t, rtol=0, atol=1e-9)
    for i, f in enumerate(short_run.scenario.followers):
        _, e = read_scalars(rrd, f"errors/{f.id}")
        np.testing.assert_array_equal(e, short_run.errors[:, i, :])
    _, rho = read_scalars(rrd, "control/rho/4")
    np.testing.assert_array_equal(rho, short_run.rho[:, 3, :])


def test_scene_positions_match_states(rrd, short_run):
    chunks = rr.chunk.RrdReader(rrd).stream().filter(content="/world/robots", is_static=False)
    table = pa.Table.from_batches([c.to_record_batch() for c in chunks if c.entity_path == "/world/robots"])
    table = table.sort_by("sim_time")
    first = np.array(table.column("Points2D:positions")[0].as_py())
    # positions are float32 in rerun
    np.testing.assert_allclose(first, short_run.states[0, :, :2], rtol=0, atol=1e-6)
    step = round(short_run.scenario.rates.sensor_hz / SCENE_HZ)
    last = np.array(table.column("Points2D:positions")[-1].as_py())
    np.testing.assert_allclose(last, short_run.states[-step, :, :2], rtol=0, atol=1e-6)


def test_blueprint_is_in_file(rrd):
    reader = rr.chunk.RrdReader(rrd)
    (recording,) = reader.recordings()
    assert recording.application_id == "formation-hil"
    assert reader.blueprints(), "no default blueprint in the file"


def test_rerun_verify(rrd):
    out = subprocess.run([str(RERUN_EXE), "rrd", "verify", str(rrd)], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr


def test_streaming_equals_batch(rrd, short_run, tmp_path):
    # flush_rows that does not divide the row counts, so partial buffers are flushed too
    streamed = _stream(short_run, tmp_path / "streamed.rrd", flush_rows=37, flush_interval_s=1e9)
    for entity in ("errors/E", "errors/3", "torques/6", "control/S/2"):
        t_a, v_a = read_scalars(rrd, entity)
        t_b, v_b = read_scalars(streamed, entity)
        np.testing.assert_array_equal(t_a, t_b)
        np.testing.assert_array_equal(v_a, v_b)
    for entity in ("world/robots", "world/trails", "world/links"):
        assert row_count(streamed, entity) == row_count(rrd, entity), entity


def test_network_timing_ages_events(short_run, tmp_path):
    s = short_run.scenario
    path = tmp_path / "live.rrd"
    with TeamRecorder(s, path=path, recording_id="test-live", wall_time=True, flush_rows=10) as rec:
        for k in range(25):
            t = k * 0.01
            health = {(6, 1): "fresh", (1, 2): "lost" if k >= 20 else "late"}
            # (5, 1) is not a graph edge: it gets a series, not a line in the scene
            rec.log_links(t, health, {(6, 1): 1.0 + k, (5, 1): 3.0}, {(1, 2): 0.5})
            rec.log_ground_truth(t, short_run.states[k], short_run.errors[k])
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
    _, age = read_scalars(path, "input_ages/4/5")
    np.testing.assert_allclose(age[:, 0], 0.02 + np.arange(25) * 1e-3)
    assert row_count(path, "events") == 1
    # wall_time is a second timeline on every temporal row
    chunks = list(rr.chunk.RrdReader(path).stream().filter(content="/errors/E", is_static=False))
    assert chunks and all("wall_time" in c.timeline_names for c in chunks)
    # the last scene frame draws link 1->2 red (lost), 6->1 green
    links = rr.chunk.RrdReader(path).stream().filter(content="/world/links", is_static=False)
    table = pa.Table.from_batches([c.to_record_batch() for c in links if c.entity_path == "/world/links"])
    colours = table.sort_by("sim_time").column("LineStrips2D:colors")[-1].as_py()
    edges = s.graph.edges()

    def rgba(name: str) -> int:
        r, g, b, a = HEALTH_COLOURS[name]
        return (r << 24) | (g << 16) | (b << 8) | a

    assert colours[edges.index((1, 2))] == rgba("lost")
    assert colours[edges.index((6, 1))] == rgba("fresh")
    assert colours[edges.index((2, 4))] == rgba("unknown")


def test_close_twice_and_log_after_close(short_run, tmp_path):
    rec = TeamRecorder(short_run.scenario, path=tmp_path / "twice.rrd")
    rec.log_ground_truth(0.0, short_run.states[0], short_run.errors[0])
    rec.close()
    rec.close()
    assert rec.closed
    # late callbacks after close are ignored, not errors
    rec.log_ground_truth(0.01, short_run.states[1], short_run.errors[1])
    rec.log_event(0.01, "late")
    rec.flush()
    assert row_count(tmp_path / "twice.rrd", "errors/E") == 1


def test_serve_grpc_on_loopback(short_run, tmp_path):
    import socket

    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]
    rec = TeamRecorder(short_run.scenario, serve_grpc_port=port, recording_id="served")
    try:
        assert rec.serve_url == f"rerun+http://127.0.0.1:{port}/proxy"
        with socket.create_connection(("127.0.0.1", port), timeout=2.0):
            pass  # the server listens on loopback
        rec.log_ground_truth(0.0, short_run.states[0], short_run.errors[0])
    finally:
        started = time.monotonic()
        rec.close()
    assert time.monotonic() - started < 2.0


def test_needs_a_sink(short_run):
    with pytest.raises(ValueError, match="sink"):
        TeamRecorder(short_run.scenario)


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
