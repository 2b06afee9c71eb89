"""The experiment runner: grid expansion, results, resuming, recordings, bad specs."""

from __future__ import annotations

import csv
import json
import textwrap

import pytest

from formation.config import ScenarioError
from formation.simulation import simulate
from formation.tools.experiments.sweep import load_spec, point_scenario, run_sweep
from formation.tools.viewer.verify import verify

SPEC = """
base = "paper-100hz"
duration_s = 1.0
controllers = ["soca", "dsmc"]
seeds = [1, 2]
[[grids]]
delay_ms = [0.0, 20.0]
loss = [0.0]
[[grids]]
loss = [0.3]
"""


def write(tmp_path, text, name="sweep.toml"):
    path = tmp_path / name
    path.write_text(textwrap.dedent(text))
    return path


def test_grid_points_are_the_union_of_products(tmp_path):
    spec = load_spec(write(tmp_path, SPEC))
    points = spec.points()
    # (2 delays x 1 loss + 1 loss) x 2 controllers x 2 seeds
    assert len(points) == 12
    assert len({p.id for p in points}) == 12


def test_sweep_writes_rows_that_equal_single_runs_and_resumes(tmp_path, capsys):
    spec_path = write(tmp_path, SPEC)
    out = tmp_path / "out"
    assert run_sweep(spec_path, out, jobs=2, rerun=True) == 0
    rows = list(csv.DictReader(open(out / "results.csv")))
    assert len(rows) == 12
    assert {"RMSE_paper", "ISE_integral", "final_E", "delay_ms", "loss", "seed"} <= set(rows[0])
    # a row equals the same point run on its own
    spec = load_spec(spec_path)
    point = next(p for p in spec.points() if p.controller == "dsmc" and p.seed == 2 and p.params.get("delay_ms") == 20)
    from formation import scenario as scenario_mod

    alone = simulate(point_scenario(scenario_mod.load("paper-100hz"), spec, point)).metrics()
    row = next(r for r in rows if r["point"] == point.id)
    assert float(row["ISE_paper"]) == pytest.approx(alone["indices"]["paper"]["ISE"], rel=1e-12)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["runs"] == 12 and len(summary["groups"]) == 6  # seeds folded
    verify(out / "runs" / point.id / "recording.rrd")
    assert (out / "index_vs_delay.png").stat().st_size > 10_000  # two delays: a figure
    assert (out / "index_vs_loss.png").stat().st_size > 10_000  # loss 0 and 0.3: a figure
    # resuming skips every point already done
    capsys.readouterr()
    assert run_sweep(spec_path, out, jobs=2) == 0
    assert "12 already in" in capsys.readouterr().out


@pytest.mark.parametrize(
    "text, key",
    [
        (SPEC.replace("loss = [0.3]", "loss = [1.5]"), "loss"),
        (SPEC.replace('controllers = ["soca", "dsmc"]', 'controllers = ["pid"]'), "controllers"),
        (SPEC.replace("[[grids]]\nloss = [0.3]", "[[grids]]\nwobble = [1]"), "wobble"),
        (SPEC + "\nextra = 1\n", "extra"),
        (SPEC + "\n[outage]\nrobot = 1\nstart_s = 2.0\nend_s = 1.0\n", "start_s"),
    ],
)
def test_a_bad_spec_is_rejected_naming_the_key(tmp_path, text, key):
    with pytest.raises(ScenarioError, match=key):
        load_spec(write(tmp_path, text))


def test_sweep_on_a_local_dask_cluster_equals_the_local_pool_and_resumes(tmp_path):
    pytest.importorskip("distributed", reason="the optional extra 'dask' is not installed")
    spec_path = write(
        tmp_path,
        """
        base = "paper-100hz"
        duration_s = 0.5
        controllers = ["soca"]
        seeds = [1, 2]
        [[grids]]
        loss = [0.0, 0.3]
        """,
    )
    local, on_dask = tmp_path / "local", tmp_path / "dask"
    assert run_sweep(spec_path, local, jobs=2) == 0
    assert run_sweep(spec_path, on_dask, dask="local") == 0
    assert (local / "results.csv").read_text() == (on_dask / "results.csv").read_text()
    # the files came back from the workers to where a local run writes them
    point_dirs = sorted(p.name for p in (on_dask / "runs").iterdir())
    assert len(point_dirs) == 4 and all((on_dask / "runs" / d / "metrics.json").is_file() for d in point_dirs)
    before = {d: (on_dask / "runs" / d / "metrics.json").stat().st_mtime_ns for d in point_dirs}
    assert run_sweep(spec_path, on_dask, dask="local") == 0  # resumes: nothing left to run
    assert before == {d: (on_dask / "runs" / d / "metrics.json").stat().st_mtime_ns for d in point_dirs}


def test_dask_does_not_combine_with_networked_runs(tmp_path):
    spec_path = write(tmp_path, SPEC)
    with pytest.raises(ScenarioError, match="--dask runs the in-process lockstep points"):
        run_sweep(spec_path, tmp_path / "out", networked=True, dask="local")
