"""formation.tools.recording.layout: names, colours and the default blueprint a recording carries."""

from __future__ import annotations

import numpy as np
import pytest
import rerun as rr

from formation import scenario as scenario_mod
from formation.tools.recording import SIM_TIME, blueprint_timeline, entity_paths, record_run
from formation.tools.recording import layout as L
from tests.tools.recording._runs import short_run


@pytest.fixture(scope="module")
def rrd(tmp_path_factory):
    path = tmp_path_factory.mktemp("layout") / "run.rrd"
    return record_run(short_run(1.0), path)


def test_entity_names():
    assert L.link_entity(6, 1, "latency_ms") == "network/6-1/latency_ms"
    assert L.link_entity(1, 2, "loss") == "network/1-2/loss"
    assert L.input_age_entity(4, 5) == "input_ages/4/5"
    assert L.control_entity("rho", 3) == "control/rho/3"
    assert L.link_series_name(6, 1, "latency_ms") == "6->1 latency (ms)"
    assert L.input_age_series_name(4, 5) == "5->4 age (s)"


def test_every_series_has_a_name_per_value():
    s = scenario_mod.load("paper-100hz")
    names = L.series_names(s)
    assert names[L.E_TOTAL] == ["E"]
    for f in s.followers:
        assert names[L.errors_entity(f.id)] == [f"e_x {f.id}", f"e_y {f.id}"]
        assert names[L.control_entity("S", f.id)] == [f"S_x {f.id}", f"S_y {f.id}"]
    for r in s.robot_ids:
        assert names[L.torques_entity(r)] == [f"tau_right {r}", f"tau_left {r}"]
    for sender, receiver in s.graph.edges():
        assert L.link_entity(sender, receiver, "loss") in names
        assert L.input_age_entity(receiver, sender) in names


def test_robot_colours_stay_clear_of_link_health_colours():
    colours = L.robot_colours(10)
    assert colours.shape == (11, 4) and colours.dtype == np.uint8
    np.testing.assert_array_equal(colours[-1], L.LEADER_COLOUR)
    health = {tuple(c) for c in L.HEALTH_COLOURS.values()}
    assert not health & {tuple(int(v) for v in c) for c in colours}


def test_recording_opens_on_sim_time(rrd):
    # without a timeline in the blueprint the viewer chose wall_time for wall-clock runs
    assert blueprint_timeline(rrd) == SIM_TIME


def test_static_layout_is_in_the_file(rrd):
    static = entity_paths(rrd) - entity_paths(rrd, temporal_only=True)
    assert {"/world", "/setup/graph", "/setup/scenario", "/setup/formation_offsets"} <= static
    reader = rr.chunk.RrdReader(rrd)
    (recording,) = reader.recordings()
    assert recording.application_id == L.APPLICATION_ID
    assert reader.blueprints(), "no default blueprint in the file"
