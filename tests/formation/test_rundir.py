"""formation.rundir: a run directory read back equals what the run computed, and reading never writes."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from formation import scenario as scenario_mod
from formation.rundir import SERIES_QUANTITIES, RunDirError, load_run
from formation.simulation import simulate

OUTAGE = """
[[network.outages]]
channel = "share"
sender = 6
receiver = 1
start_s = 0.5
end_s = 1.2
"""


@pytest.fixture(scope="module")
def cut_run(tmp_path_factory):
    """A 2 s run whose leader link is cut (so it has safe-stop events), written as ``simulate`` writes it."""
    root = tmp_path_factory.mktemp("rundir")
    toml = root / "cut.toml"
    toml.write_text(scenario_mod.load("paper-100hz").with_overrides(duration_s=2.0).to_toml() + OUTAGE)
    s = scenario_mod.load(toml)
    record = simulate(s)
    record.save(root / "run")
    return root / "run", record, s


def _snapshot(path: Path) -> dict[str, tuple[int, int]]:
    return {str(p): (p.stat().st_size, p.stat().st_mtime_ns) for p in sorted(path.rglob("*"))}


def test_arrays_metrics_and_events_equal_the_run(cut_run):
    path, record, s = cut_run
    run = load_run(path)
    assert run.robot_ids == s.robot_ids and run.follower_ids == tuple(f.id for f in s.followers)
    assert run.leader_id == s.leader.id
    for key in ("states", "errors", "torques", "u", "S", "rho"):
        assert np.array_equal(run.series[key], getattr(record, key)), key
    assert np.array_equal(run.time_s, record.t) and np.array_equal(run.E_m, record.E)
    assert run.metrics == json.loads((path / "metrics.json").read_text())
    assert run.sample_period_s == pytest.approx(0.01)
    kinds = [e["kind"] for e in run.events]
    assert kinds.count("safe_stop") == len(s.followers) and kinds.count("resume") == len(s.followers)
    assert [e["t_s"] for e in run.events] == sorted(e["t_s"] for e in run.events)
    assert run.ground_truth is None and run.scenario_text is None  # simulate writes neither


def test_reading_never_writes_into_the_run_directory(cut_run):
    path = cut_run[0]
    before = _snapshot(path)
    run = load_run(path)
    run.tidy()
    run.record()
    assert _snapshot(path) == before


def test_tidy_tables_hold_every_value_once_with_its_robot_and_unit(cut_run):
    path, record, s = cut_run
    run = load_run(path)
    ts = run.tidy()["timeseries"]
    n, m = len(record.t), len(record.t_control)
    robots, followers = len(s.robot_ids), len(s.followers)
    expected = n * (robots * 5 + followers * 2 + 1) + m * (robots * 2 + followers * 6)
    assert len(ts["value"]) == expected
    # robot 3's theta at sample 7
    k = s.robot_ids.index(3)
    sel = (ts["robot"] == 3) & (ts["quantity"] == "theta_rad") & (ts["time_s"] == record.t[7])
    assert ts["value"][sel].tolist() == [record.states[7, k, 2]]
    E = ts["quantity"] == "E_m"
    assert np.all(ts["robot"][E] == -1) and np.array_equal(ts["value"][E], record.E)
    assert set(ts["quantity"]) == {q for qs in SERIES_QUANTITIES.values() for q in qs} | {"E_m"}
    ev = run.tidy()["events"]
    assert list(ev["quantity"]).count("safe_stop") == len(s.followers)


def test_scenario_toml_and_ground_truth_are_read(cut_run, tmp_path):
    path, record, s = cut_run
    run_dir = tmp_path / "networked"
    run_dir.mkdir()
    for name in ("metrics.json", "timeseries.npz"):
        (run_dir / name).write_bytes((path / name).read_bytes())
    (run_dir / "scenario.toml").write_text(s.to_toml())
    # written the way plant/emulator.py writes it
    np.savez_compressed(run_dir / "ground_truth.npz", time=record.t, states=record.states, robot_ids=s.robot_ids)
    run = load_run(run_dir)
    assert run.scenario_is_exact and run.scenario().network == s.network  # the outage is known
    assert np.array_equal(run.ground_truth["states"], record.states)
    gt = run.tidy()["ground_truth"]
    assert len(gt["value"]) == record.states.size


def test_without_scenario_toml_the_builtin_is_used_and_flagged(cut_run):
    run = load_run(cut_run[0])
    assert not run.scenario_is_exact
    fallback = run.scenario()
    assert fallback.name == "paper-100hz" and fallback.duration_s == 2.0 and fallback.network.outages == ()


def test_frames_are_the_tidy_tables(cut_run):
    pd = pytest.importorskip("pandas", reason="pandas is the optional 'frames' extra")
    run = load_run(cut_run[0])
    frames = run.to_frames()
    tidy = run.tidy()
    assert list(frames["timeseries"].columns) == ["time_s", "robot", "quantity", "value"]
    assert np.array_equal(frames["timeseries"]["value"].to_numpy(), tidy["timeseries"]["value"])
    E = frames["timeseries"][frames["timeseries"]["quantity"] == "E_m"]
    assert E["robot"].isna().all() and len(E) == len(run.E_m)
    assert isinstance(load_run(cut_run[0], frames=True)["events"], pd.DataFrame)


def test_bad_paths_give_one_line_naming_the_path(tmp_path, cut_run):
    cases = {}
    cases["missing"] = tmp_path / "nope"
    (tmp_path / "afile").write_text("x")
    cases["file"] = tmp_path / "afile"
    (tmp_path / "empty").mkdir()
    cases["empty"] = tmp_path / "empty"
    bad_json = tmp_path / "badjson"
    bad_json.mkdir()
    (bad_json / "metrics.json").write_text("{not json")
    cases["json"] = bad_json
    bad_npz = tmp_path / "badnpz"
    bad_npz.mkdir()
    (bad_npz / "metrics.json").write_text("{}")
    (bad_npz / "timeseries.npz").write_bytes(b"not a zip")
    cases["npz"] = bad_npz
    expected = {
        "missing": "no such run directory",
        "file": "not a directory",
        "empty": "no metrics.json",
        "json": "not valid JSON",
        "npz": "not a readable .npz",
    }
    for name, p in cases.items():
        with pytest.raises(RunDirError) as err:
            load_run(p)
        msg = str(err.value)
        assert str(p) in msg and expected[name] in msg and "\n" not in msg, msg
    # a series that is absent is named when asked for
    with pytest.raises(RunDirError, match="time series 'E'"):
        _ = load_run(_metrics_only(tmp_path, cut_run[0])).E_m


def _metrics_only(tmp_path: Path, src: Path) -> Path:
    d = tmp_path / "metrics-only"
    d.mkdir()
    (d / "metrics.json").write_bytes((src / "metrics.json").read_bytes())
    return d


def test_malformed_events_are_kept_without_crashing(tmp_path):
    # events come from other processes' diagnostics: missing or non-numeric fields must not break reading
    d = tmp_path / "odd"
    d.mkdir()
    events = [{"t_s": 2.0, "robot": 1, "kind": "resume", "text": "ok"}, {"t_s": None, "kind": "x"}, "junk"]
    (d / "metrics.json").write_text(json.dumps({"events": events}))
    run = load_run(d)
    assert [e.get("kind") for e in run.events] == ["x", "resume"]  # "junk" dropped, None time sorts first
    ev = run.tidy()["events"]
    assert ev["robot"].tolist() == [-1, 1] and np.isnan(ev["time_s"][0])
