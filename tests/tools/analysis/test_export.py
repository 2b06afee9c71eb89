"""formation export: the tidy tables written to CSV and Parquet read back equal to the run's arrays."""

from __future__ import annotations

import numpy as np
import pyarrow.csv as pacsv
import pyarrow.parquet as pq

from formation.rundir import load_run
from formation.tools.analysis.export import export
from formation.tools.cli.main import main


def test_parquet_and_csv_hold_the_tidy_tables(run_dirs, tmp_path):
    run = load_run(run_dirs["cut"])
    tidy = run.tidy()
    for fmt in ("parquet", "csv"):
        paths = export(run, tmp_path / fmt, fmt)
        assert sorted(p.name for p in paths) == sorted(f"{t}.{fmt}" for t in ("timeseries", "events", "metrics"))
        read = pq.read_table if fmt == "parquet" else pacsv.read_csv
        ts = read(tmp_path / fmt / f"timeseries.{fmt}")
        assert ts.column_names == ["time_s", "robot", "quantity", "value"]
        assert np.array_equal(ts.column("value").to_numpy(), tidy["timeseries"]["value"])
        assert ts.column("quantity").to_pylist() == tidy["timeseries"]["quantity"].tolist()
        robot = ts.column("robot").to_pylist()
        is_E = tidy["timeseries"]["quantity"] == "E_m"
        # E(t) is no robot's value: null, not a made-up id
        assert all(r is None for r, e in zip(robot, is_E) if e) and all(
            r is not None for r, e in zip(robot, is_E) if not e
        )
        ev = read(tmp_path / fmt / f"events.{fmt}")
        assert ev.column("quantity").to_pylist() == [e["kind"] for e in run.events]
        metrics = dict(zip(*read(tmp_path / fmt / f"metrics.{fmt}").to_pydict().values()))
        assert metrics["controller"] == "adfoftsmc"
        assert float(metrics["indices.paper.RMSE"]) == run.metrics["indices"]["paper"]["RMSE"]


def test_cli_refuses_to_mix_or_to_write_into_a_run(run_dirs, tmp_path, capsys):
    out = tmp_path / "exp"
    assert main(["export", str(run_dirs["soca-s1"]), "--format", "parquet", "--out", str(out)]) == 0
    assert main(["export", str(run_dirs["adf-s1"]), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert f"{out}: not empty" in err and "--overwrite" in err
    assert main(["export", str(run_dirs["adf-s1"]), "--out", str(out), "--overwrite"]) == 0
    assert sorted(p.suffix for p in out.iterdir()) == [".csv", ".csv"]  # the old Parquet files are gone
    assert main(["export", str(run_dirs["adf-s1"]), "--out", str(run_dirs["soca-s1"]), "--overwrite"]) == 2
    assert "is a run directory" in capsys.readouterr().err
    assert main(["export", str(tmp_path / "nope")]) == 2
    err = capsys.readouterr().err.strip()
    assert err == f"formation export: {tmp_path / 'nope'}: no such run directory"
