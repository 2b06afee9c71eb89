"""formation.tools.recording.readback: a recording read back with rerun's own reader equals the run."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from formation.tools.recording import (
    SCENE_HZ,
    chunk_count,
    entity_paths,
    read_scalars,
    read_table,
    record_run,
    row_count,
    timelines,
)
from tests.tools.recording._runs import DURATION_S, short_run

RERUN_EXE = Path(sys.executable).with_name("rerun")


@pytest.fixture(scope="module")
def run():
    return short_run()


@pytest.fixture(scope="module")
def rrd(run, tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("rrd") / "run.rrd"
    assert record_run(run, path) == path
    return path


def test_file_written(rrd):
    assert rrd.is_file() and rrd.stat().st_size > 10_000


def test_entities(rrd, run):
    s = run.scenario
    paths = entity_paths(rrd, temporal_only=True)
    expected = {"/errors/E", "/events", "/world/robots", "/world/headings", "/world/trails", "/world/leader_path"}
    expected |= {"/world/formation/slots", "/world/links"}
    expected |= {f"/errors/{f.id}" for f in s.followers}
    expected |= {f"/torques/{r}" for r in s.robot_ids}
    expected |= {f"/control/{q}/{f.id}" for q in ("u", "S", "rho") for f in s.followers}
    assert expected <= paths, sorted(expected - paths)


def test_row_counts(rrd, run):
    s = run.scenario
    samples = round(DURATION_S * s.rates.sensor_hz)
    assert len(run.t) == samples
    assert row_count(rrd, "errors/E") == samples
    for f in s.followers:
        assert row_count(rrd, f"errors/{f.id}") == samples
    assert row_count(rrd, "torques/6") == len(run.t_control)
    # the scene is decimated to SCENE_HZ
    assert row_count(rrd, "world/robots", "Points2D:positions") == round(DURATION_S * SCENE_HZ)


def test_E_and_errors_read_back_exactly(rrd, run):
    t, E = read_scalars(rrd, "errors/E")
    assert E.shape == (len(run.t), 1)
    # Scalars are float64 in rerun 0.41: no rounding at all.
    np.testing.assert_array_equal(E[:, 0], run.E)
    # sim_time is stored in integer ns (rounded): within 1 ns of the record's times
    np.testing.assert_allclose(t, run.t, rtol=0, atol=1e-9)
    for i, f in enumerate(run.scenario.followers):
        _, e = read_scalars(rrd, f"errors/{f.id}")
        np.testing.assert_array_equal(e, run.errors[:, i, :])
    _, rho = read_scalars(rrd, "control/rho/4")
    np.testing.assert_array_equal(rho, run.rho[:, 3, :])


def test_scene_positions_match_states(rrd, run):
    table = read_table(rrd, "world/robots", "Points2D:positions")
    first = np.array(table.column("Points2D:positions")[0].as_py())
    # positions are float32 in rerun
    np.testing.assert_allclose(first, run.states[0, :, :2], rtol=0, atol=1e-6)
    step = round(run.scenario.rates.sensor_hz / SCENE_HZ)
    last = np.array(table.column("Points2D:positions")[-1].as_py())
    np.testing.assert_allclose(last, run.states[-step, :, :2], rtol=0, atol=1e-6)


def test_missing_entity_is_a_key_error(rrd):
    with pytest.raises(KeyError, match="no scalars at /errors/99"):
        read_scalars(rrd, "errors/99")
    with pytest.raises(KeyError, match="no temporal rows"):
        read_table(rrd, "world/nothing")
    assert row_count(rrd, "errors/99") == 0


def test_timelines_and_chunks(rrd):
    assert timelines(rrd, "errors/E") == {"sim_time"}  # an in-process run has no wall clock
    # record_run writes whole arrays: 1000-row chunks, not one per row
    assert chunk_count(rrd) < 150


def test_rerun_verify(rrd):
    out = subprocess.run([str(RERUN_EXE), "rrd", "verify", str(rrd)], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
