"""formation plot: every paper-style figure of one run, drawn from its files."""

from __future__ import annotations

import numpy as np
import pytest

from formation.rundir import load_run
from formation.tools.cli.main import main

plt = pytest.importorskip("matplotlib.pyplot", reason="figures need the plots extra")

FIGURES = {"formation.png", "E.png", "errors.png", "u.png", "rho.png", "S.png", "torques.png"}


def _drawn(path) -> bool:
    """Not a blank canvas: many distinct colours (packed to one integer per pixel, every 3rd pixel)."""
    img = (plt.imread(path)[::3, ::3, :3] * 255).astype(np.uint32)
    packed = (img[..., 0] << 16) | (img[..., 1] << 8) | img[..., 2]
    return img.shape[0] > 30 and np.unique(packed).size > 20


def test_every_figure_of_a_run(run_dirs, tmp_path, capsys):
    out = tmp_path / "plots"
    assert main(["plot", str(run_dirs["adf-s1"]), "--out", str(out)]) == 0
    assert {p.name for p in out.iterdir()} == FIGURES
    assert all(_drawn(p) for p in out.iterdir())
    assert capsys.readouterr().out.count("wrote ") == len(FIGURES)


def test_a_run_without_its_scenario_still_plots(run_dirs, tmp_path):
    from formation.tools.analysis.plot import plot_run

    src = run_dirs["cut"]
    bare = tmp_path / "bare"
    bare.mkdir()
    for name in ("metrics.json", "timeseries.npz"):
        (bare / name).write_bytes((src / name).read_bytes())
    run = load_run(bare)
    assert {p.name for p in plot_run(run, tmp_path / "out")} == FIGURES


def test_plot_errors_are_one_line(run_dirs, tmp_path, capsys):
    metrics_only = tmp_path / "m"
    metrics_only.mkdir()
    (metrics_only / "metrics.json").write_bytes((run_dirs["soca-s1"] / "metrics.json").read_bytes())
    assert main(["plot", str(metrics_only), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip()
    assert err == f"formation plot: {metrics_only}: no timeseries.npz, nothing to plot"
