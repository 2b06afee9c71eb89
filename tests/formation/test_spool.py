"""Spooled rows: the same rows as in RAM, kept in a file whose pages leave the process."""

from __future__ import annotations

import mmap

import numpy as np
import pytest

from formation import scenario as scenario_mod
from formation.results import Rows, RunRecord
from formation.simulation import simulate
from formation.spool import SPOOL_DIR, HeapTrimmer, SpooledRows, remove_spool, spool_dir, trim_heap


def _rows(n: int, shape=(6, 5)) -> np.ndarray:
    return np.random.default_rng(1).normal(size=(n, *shape))


def _resident_pages(rows: SpooledRows) -> int:
    """Pages of the spool mapping resident in this process (mincore would also count the page
    cache; /proc/self/smaps counts what is mapped into the process)."""
    start = rows._map.ctypes.data
    with open("/proc/self/smaps") as f:
        lines = f.read().splitlines()
    for k, line in enumerate(lines):
        head = line.split()[0]
        if "-" in head and all(c in "0123456789abcdef-" for c in head):
            lo, hi = (int(x, 16) for x in head.split("-"))
            if lo <= start < hi:
                for entry in lines[k + 1 :]:
                    if entry.startswith("Rss:"):
                        return int(entry.split()[1]) * 1024 // mmap.PAGESIZE
    raise AssertionError("spool mapping not found in /proc/self/smaps")


def test_spooled_rows_hold_the_same_rows_as_rows_in_ram(tmp_path):
    data = _rows(1000)
    ram, spooled = Rows((6, 5), 1000), SpooledRows((6, 5), 1000, tmp_path / "states.f64")
    for row in data:
        ram.append(row)
        spooled.append(row)
    assert len(spooled) == len(ram) == 1000
    np.testing.assert_array_equal(spooled.array(), ram.array())
    assert spooled.array().dtype == np.float64 and spooled.array().shape == (1000, 6, 5)
    t = SpooledRows((), 4, tmp_path / "t.f64")
    for x in (0.0, 0.01, 0.02):
        t.append(x)
    assert t.array().tolist() == [0.0, 0.01, 0.02]


def test_rows_beyond_the_capacity_grow_the_file_and_keep_every_row(tmp_path):
    data = _rows(5000, (2,))
    rows = SpooledRows((2,), 10, tmp_path / "u.f64")
    held = None
    for k, row in enumerate(data):
        rows.append(row)
        if k == 5:
            held = rows.data[:6]  # a view handed out before the growth stays valid
    np.testing.assert_array_equal(rows.array(), data)
    assert len(rows.data) >= 5000 and (tmp_path / "u.f64").stat().st_size == len(rows.data) * 2 * 8
    assert not (tmp_path / "u.f64.grow").exists()
    np.testing.assert_array_equal(held, data[:6])


def test_release_drops_the_written_pages_from_the_process_and_keeps_the_data(tmp_path):
    data = _rows(20_000)  # 4.8 MB
    rows = SpooledRows((6, 5), 20_000, tmp_path / "states.f64")
    for row in data[:10_000]:
        rows.append(row)
    rows.release(sync=True)  # written to disk too
    # at most the last, partly written page (and what the last automatic release left) is resident
    assert _resident_pages(rows) <= 2
    for row in data[10_000:]:
        rows.append(row)
    # automatic releases every ~1 MB: resident memory is bounded by that, not by the 4.8 MB written
    assert _resident_pages(rows) * mmap.PAGESIZE <= 1.1 * (1 << 20)
    np.testing.assert_array_equal(rows.array(), data)  # read back from the file
    on_disk = np.fromfile(tmp_path / "states.f64", dtype=np.float64)[: data.size].reshape(data.shape)
    np.testing.assert_array_equal(on_disk, data)


def test_array_is_a_read_only_view_of_the_file_not_a_copy(tmp_path):
    rows = SpooledRows((2,), 100, tmp_path / "rho.f64")
    for row in _rows(50, (2,)):
        rows.append(row)
    view = rows.array()
    assert np.shares_memory(view, rows.data) and not view.flags.writeable
    with pytest.raises(ValueError):
        view[0, 0] = 1.0
    rows.data[0, 0] = 42.0  # the view follows the file
    assert view[0, 0] == 42.0


def test_remove_deletes_the_spool_files_and_the_arrays_stay_readable(tmp_path):
    directory = spool_dir(tmp_path, "plant/3-4")
    assert directory.parent == tmp_path / SPOOL_DIR and directory.name.startswith("plant-3-4-")
    rows = SpooledRows((3,), 8, directory / "x.f64")
    for row in _rows(20, (3,)):
        rows.append(row)
    view = rows.array()
    other = tmp_path / SPOOL_DIR / "monitor-1"  # another process's spool stays
    other.mkdir()
    remove_spool(directory)
    assert not directory.exists() and other.exists()
    np.testing.assert_array_equal(view, _rows(20, (3,)))
    remove_spool(other)
    assert not (tmp_path / SPOOL_DIR).exists()  # the last one out removes .spool
    remove_spool(None)
    remove_spool(tmp_path / "never-made")


def test_a_spooled_record_writes_the_same_results_as_one_in_ram(tmp_path):
    s = scenario_mod.load("paper-100hz").with_overrides(duration_s=1.0)
    ref = simulate(s)  # in RAM
    spool = spool_dir(tmp_path, "monitor")
    record = RunRecord.empty(s, spool)
    for t, st in zip(ref.t, ref.states):
        record.add_ground_truth(float(t), st)
    for k, t in enumerate(ref.t_control):
        record.add_control(float(t), ref.torques[k], ref.u[k], ref.S[k], ref.rho[k])
    assert isinstance(record._buffers()["states"], SpooledRows)
    record.finish()
    record.extra = ref.extra  # simulate's fault report: not rows
    assert not record.states.flags.writeable  # a view of the file, not a copy in RAM
    m = record.save(tmp_path / "spooled")
    remove_spool(spool)
    ref.save(tmp_path / "ram")
    assert m == ref.metrics()
    with np.load(tmp_path / "spooled" / "timeseries.npz") as a, np.load(tmp_path / "ram" / "timeseries.npz") as b:
        assert sorted(a.files) == sorted(b.files)
        for name in a.files:
            np.testing.assert_array_equal(a[name], b[name], err_msg=name)
    assert not (tmp_path / SPOOL_DIR).exists()


def test_trim_heap_runs_and_the_trimmer_waits_its_period():
    assert trim_heap() in (True, False)
    trimmer = HeapTrimmer(period_s=3600.0)
    trimmer.maybe()
    assert trimmer.calls == 0
    trimmer.next_s = 0.0
    trimmer.maybe()
    assert trimmer.calls == 1


def test_an_out_dir_that_cannot_hold_a_spool_keeps_the_rows_in_memory(tmp_path, caplog):
    blocker = tmp_path / "file"
    blocker.write_text("not a directory")
    assert spool_dir(blocker, "monitor") is None
    assert "cannot spool into" in caplog.text and "stay in memory" in caplog.text
