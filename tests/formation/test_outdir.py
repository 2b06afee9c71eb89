"""prepare_out: a non-empty output directory is refused unless --overwrite, which clears it."""

from __future__ import annotations

import pytest

from formation.errors import BadInput
from formation.outdir import OutDirError, prepare_out


def test_missing_directory_is_created(tmp_path):
    out = prepare_out(tmp_path / "a" / "b")
    assert out.is_dir() and not any(out.iterdir())


def test_empty_directory_is_used(tmp_path):
    (tmp_path / "run").mkdir()
    assert prepare_out(tmp_path / "run") == tmp_path / "run"


def test_non_empty_directory_is_refused_naming_it_and_the_fix(tmp_path):
    run = tmp_path / "run"
    run.mkdir()
    (run / "metrics.json").write_text("{}")
    with pytest.raises(OutDirError) as err:
        prepare_out(run)
    msg = str(err.value)
    assert "\n" not in msg and str(run) in msg and "--overwrite" in msg
    assert isinstance(err.value, BadInput) and err.value.exit_code == 2
    assert (run / "metrics.json").exists(), "a refused directory is left untouched"


def test_overwrite_clears_the_old_run(tmp_path):
    run = tmp_path / "run"
    (run / "logs").mkdir(parents=True)
    (run / "recording.rrd").write_text("old")
    (run / "logs" / "plant.log").write_text("old")
    prepare_out(run, overwrite=True)
    assert run.is_dir() and not any(run.iterdir())


def test_a_file_is_refused(tmp_path):
    f = tmp_path / "file"
    f.write_text("x")
    with pytest.raises(OutDirError, match="not a directory"):
        prepare_out(f, overwrite=True)


def test_resumable_directory_is_kept(tmp_path):
    run = tmp_path / "sweep"
    (run / "runs").mkdir(parents=True)
    (run / "runs" / "point").write_text("done")
    assert prepare_out(run, resumable=lambda p: (p / "runs").is_dir()) == run
    assert (run / "runs" / "point").exists()
    with pytest.raises(OutDirError):
        prepare_out(run, resumable=lambda p: False)
    prepare_out(run, overwrite=True, resumable=lambda p: True)  # --overwrite starts afresh
    assert not any(run.iterdir())


def test_never_clears_the_current_directory_or_a_checkout(tmp_path, monkeypatch):
    work = tmp_path / "work"
    (work / "sub").mkdir(parents=True)
    monkeypatch.chdir(work / "sub")
    with pytest.raises(OutDirError, match="current directory"):
        prepare_out(work, overwrite=True)
    repo = tmp_path / "repo"
    (repo / ".git").mkdir(parents=True)
    with pytest.raises(OutDirError, match="git"):
        prepare_out(repo, overwrite=True)
    assert (work / "sub").is_dir() and (repo / ".git").is_dir()


def test_a_command_that_reads_runs_never_clears_one(tmp_path):
    run = tmp_path / "run"
    run.mkdir()
    (run / "metrics.json").write_text("{}")
    for overwrite in (False, True):
        with pytest.raises(OutDirError, match=f"^{run}: is a run directory; give formation plot another --out$"):
            prepare_out(run, overwrite, reads_runs="formation plot")
    assert (run / "metrics.json").exists()
    other = tmp_path / "plots"
    other.mkdir()
    (other / "E.png").write_text("old")
    assert prepare_out(other, overwrite=True, reads_runs="formation plot") == other and not any(other.iterdir())
