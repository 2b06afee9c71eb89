"""formation compare: the side-by-side table, the paired tests over seeds, the figure and compare.rrd."""

from __future__ import annotations

import math

import numpy as np
import pyarrow as pa
import pytest
import rerun as rr

from formation.rundir import RunDirError, load_run
from formation.tools.analysis import stats
from formation.tools.analysis.compare import compare, groups, pair_up, side_by_side
from formation.tools.analysis.compare_rrd import APPLICATION_ID
from formation.tools.cli.main import main


def test_side_by_side_values_and_differences_come_from_metrics(run_dirs):
    a, b = load_run(run_dirs["soca-s1"]), load_run(run_dirs["adf-s1"])
    result = side_by_side([a, b])
    rmse = result["rows"]["RMSE (m)"]
    ra, rb = a.metrics["indices"]["paper"]["RMSE"], b.metrics["indices"]["paper"]["RMSE"]
    assert rmse["values"] == {"soca-s1": ra, "adf-s1": rb}
    assert rmse["diff_to_first"]["adf-s1"] == pytest.approx(rb - ra)
    assert rmse["ratio_to_first"]["adf-s1"] == pytest.approx(rb / ra)
    integral = side_by_side([a, b], "integral")["rows"]["ISE"]["values"]["soca-s1"]
    assert integral == a.metrics["indices"]["integral"]["ISE"]
    assert "sums over 1 ms samples" in result["notes"][0] and "100 Hz" in result["notes"][0]


def test_groups_pair_by_seed_whatever_the_order(run_dirs):
    a = [load_run(run_dirs[f"soca-s{s}"]) for s in (1, 2, 3)]
    b = [load_run(run_dirs[f"adf-s{s}"]) for s in (3, 1, 2)]
    pairs, how = pair_up(a, b)
    assert how == "paired by seed"
    assert [(x.metrics["seed"], y.metrics["seed"]) for x, y in pairs] == [(1, 1), (2, 2), (3, 3)]
    row = groups(a, b)["rows"]["RMSE (m)"]
    va = np.array([r.metrics["indices"]["paper"]["RMSE"] for r in a])
    vb = np.array([r.metrics["indices"]["paper"]["RMSE"] for r in sorted(b, key=lambda r: r.metrics["seed"])])
    assert row["mean_diff_b_minus_a"] == pytest.approx(float(np.mean(vb - va)))
    assert row["p_paired_t"] == pytest.approx(stats.paired_t(va, vb)[1])
    # three pairs: the exact sign-flip test cannot go below 2 / 2^3
    assert row["p_sign_flip"] >= 0.25
    with pytest.raises(RunDirError, match="--a has 3 runs and --b 2"):
        pair_up(a, b[:2])


def test_paired_tests_against_known_values():
    # Student's t, two-sided: t = 2.0 with 5 dof -> p = 0.1019; t = 2.776 with 4 dof -> p = 0.05
    assert stats.t_two_sided_p(2.0, 5) == pytest.approx(0.10194, abs=1e-4)
    assert stats.t_two_sided_p(2.776, 4) == pytest.approx(0.05, abs=1e-3)
    a, b = np.zeros(5), np.array([1.0, 2.0, 3.0, 4.0, 5.0])
    assert stats.sign_flip_p(a, b) == pytest.approx(2 / 32)  # only the all-+ and all-- patterns reach it
    assert stats.sign_flip_p(np.zeros(4), np.array([1.0, -1.0, 1.0, -1.0])) == 1.0  # mean 0: every pattern reaches it
    assert math.isnan(stats.paired_t(a[:1], b[:1])[1])


def test_compare_writes_table_figure_and_one_recording_per_run(run_dirs, tmp_path):
    runs = [load_run(run_dirs[n]) for n in ("soca-s1", "adf-s1")]
    text, paths = compare(runs, tmp_path)
    assert {p.name for p in paths} == {"compare.md", "compare.json", "compare.png", "compare.rrd"}
    assert "| RMSE (m) |" in text and "adf-s1 - soca-s1" in text
    reader = rr.chunk.RrdReader(tmp_path / "compare.rrd")
    stores = reader.recordings()
    assert {s.application_id for s in stores} == {APPLICATION_ID}
    # the overlay first: the viewer opens it
    assert [s.recording_id for s in stores] == ["compare-0-overlay", "compare-run-adf-s1", "compare-run-soca-s1"]
    # each run's own recording holds its E(t); the overlay holds both under errors/E/<label>
    for store in stores:
        entities = {c.entity_path for c in reader.stream(store=store).filter(is_static=False)}
        if store.recording_id == "compare-0-overlay":
            assert {"/errors/E/soca-s1", "/errors/E/adf-s1"} <= entities
        else:
            run = runs[0] if store.recording_id.endswith("soca-s1") else runs[1]
            chunks = reader.stream(store=store).filter(
                content="/errors/E", is_static=False, components="Scalars:scalars"
            )
            batches = [c.to_record_batch() for c in chunks if c.entity_path == "/errors/E"]
            values = pa.Table.from_batches(batches).column("Scalars:scalars").combine_chunks().flatten().to_numpy()
            assert np.array_equal(values, run.E_m)


def test_cli_groups_and_errors(run_dirs, tmp_path, capsys):
    a = [str(run_dirs[f"soca-s{s}"]) for s in (1, 2, 3)]
    b = [str(run_dirs[f"adf-s{s}"]) for s in (1, 2, 3)]
    out = tmp_path / "cmp"
    assert main(["compare", "--a", *a, "--b", *b, "--out", str(out), "--no-rrd"]) == 0
    text = capsys.readouterr().out
    assert "3 pairs, paired by seed" in text and "p (sign flip, exact)" in text
    assert (out / "compare.png").is_file() and not (out / "compare.rrd").exists()
    assert main(["compare", a[0], "--a", *a, "--b", *b, "--out", str(tmp_path / "x")]) == 2
    assert "not both" in capsys.readouterr().err
    assert main(["compare", a[0], "--out", str(tmp_path / "y")]) == 2
    assert "at least two runs" in capsys.readouterr().err
    assert not (tmp_path / "y").exists()  # nothing written on a usage error
    assert main(["compare", a[0], str(tmp_path / "nope"), "--out", str(tmp_path / "z")]) == 2
    assert capsys.readouterr().err.strip() == f"formation compare: {tmp_path / 'nope'}: no such run directory"
