"""``formation plot RUN --out DIR``: the paper-style figures of any one run or simulation.

Writes PNGs (needs the ``plots`` extra, matplotlib): ``formation.png`` (trajectories and the
formation at several moments; Figs. 4/7/10), ``E.png`` (E(t), log scale), ``errors.png`` (e_x, e_y
of every follower; Figs. 5/8/11), ``torques.png`` (Figs. 6/9/12), ``u.png``, ``rho.png`` and ``S.png``
(the law's internals, per follower and axis). Every title names the run, its law and the index
convention of the numbers quoted in it.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # headless: never try to open a window
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from formation.rundir import Run, RunDirError  # noqa: E402

from .conventions import short_label  # noqa: E402

DPI = 120

# (key, file stem, y labels per axis, title)
PER_FOLLOWER = (
    ("errors", "errors", ("e_x (m)", "e_y (m)"), "formation tracking errors e_i"),
    ("u", "u", ("u_x (m/s^2)", "u_y (m/s^2)"), "commanded head acceleration u"),
    ("rho", "rho", ("rho_x", "rho_y"), "adaptive gains rho"),
    ("S", "S", ("S_x", "S_y"), "sliding variables S"),
)


def _title(run: Run, what: str) -> str:
    law = run.metrics.get("controller", "?")
    return f"{run.label} ({law}): {what}"


def plot_E(run: Run, path: Path) -> Path:
    """E(t) on a log scale, with the RMSE and ISE in the title, convention labelled."""
    fig, ax = plt.subplots(figsize=(8, 3.6))
    ax.semilogy(run.time_s, np.maximum(run.E_m, 1e-6), lw=0.9)
    idx = run.metrics.get("indices", {}).get("paper", {})
    if idx.get("RMSE") is not None:
        note = f"RMSE {idx['RMSE']:.4f} m, ISE {idx['ISE']:.1f} {short_label('paper', run.sample_period_s)}"
        ax.text(0.99, 0.97, note, transform=ax.transAxes, ha="right", va="top", fontsize=7)
    ax.set_xlabel("t (s)")
    ax.set_ylabel("E(t) (m)")
    ax.set_title(_title(run, "total formation error E(t), eq. (37)"), fontsize=10)
    return save_figure(fig, path)


def per_axis_figure(
    t: np.ndarray,
    values: np.ndarray,
    robot_ids: tuple[int, ...] | list[int],
    ylabels: tuple[str, str],
    title: str,
    *,
    lw: float,
    ncol: int,
    title_size: float | None = None,
):
    """Two panels (index 0 and 1 of the last axis: x/y, or the two wheels), one line per robot, of
    ``values`` (samples, robots, 2) against ``t`` (s). Returns the matplotlib figure."""
    fig, axes = plt.subplots(2, 1, figsize=(8, 5), sharex=True)
    for k, robot in enumerate(robot_ids):
        for a, ax in enumerate(axes):
            ax.plot(t, values[:, k, a], lw=lw, label=f"robot {robot}")
    for ax, label in zip(axes, ylabels):
        ax.set_ylabel(label)
    axes[1].set_xlabel("t (s)")
    axes[0].legend(fontsize=7, ncol=ncol)
    axes[0].set_title(title, **({} if title_size is None else {"fontsize": title_size}))
    return fig


def plot_per_follower(run: Run, key: str, ylabels: tuple[str, str], what: str, path: Path) -> Path:
    """One panel per axis (x, y), one line per follower, of ``run.series[key]`` (samples, followers, 2)."""
    t = run.time_s if key == "errors" else run.array("time_control")
    title = _title(run, what)
    fig = per_axis_figure(t, run.array(key), run.follower_ids, ylabels, title, lw=0.7, ncol=6, title_size=10)
    return save_figure(fig, path)


def plot_torques(run: Run, path: Path) -> Path:
    """Left and right wheel torques of every follower (the leader's are not the law's)."""
    fig = per_axis_figure(
        run.array("time_control"),
        run.array("torques"),
        run.follower_ids,
        ("tau_right (N m)", "tau_left (N m)"),
        _title(run, "wheel torques"),
        lw=0.6,
        ncol=6,
        title_size=10,
    )
    return save_figure(fig, path)


def plot_formation(run: Run, path: Path, moments: int = 6) -> Path:
    """Trajectories, the robots at several moments and, when the scenario is known, the desired shape."""
    xy = run.array("states")[:, :, :2]
    t = run.time_s
    try:
        offsets = np.array([f.offset_m for f in run.scenario().followers], dtype=float)
    except RunDirError:
        offsets = None  # a file scenario without scenario.toml: no desired shape to draw
    fig, ax = plt.subplots(figsize=(9, 4))
    colours = plt.cm.tab10(np.arange(len(run.follower_ids)) % 10)
    ax.plot(xy[:, -1, 0], xy[:, -1, 1], "k-", lw=1.2, label=f"leader {run.leader_id}")
    for k, robot in enumerate(run.follower_ids):
        ax.plot(xy[:, k, 0], xy[:, k, 1], "-", color=colours[k], lw=0.6, alpha=0.7, label=f"robot {robot}")
    for i in np.linspace(0, len(t) - 1, moments).astype(int) if len(t) else ():
        pts = xy[i]
        ax.scatter(pts[:-1, 0], pts[:-1, 1], color=colours, s=18, zorder=3)
        ax.scatter(pts[-1, 0], pts[-1, 1], c="k", marker="^", s=30, zorder=3)
        if offsets is not None and offsets.shape == (len(run.follower_ids), 2):
            desired = pts[-1] + offsets
            ax.scatter(desired[:, 0], desired[:, 1], facecolors="none", edgecolors="grey", s=30, lw=0.7)
        ax.annotate(f"{t[i]:.1f} s", pts[-1], textcoords="offset points", xytext=(0, 8), fontsize=7, ha="center")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_aspect("equal", adjustable="datalim")
    shape = "; open circles: desired slots" if offsets is not None else ""
    ax.set_title(_title(run, f"paths and the formation at {moments} moments{shape}"), fontsize=10)
    ax.legend(fontsize=7, ncol=4, loc="upper left")
    return save_figure(fig, path)


def save_figure(fig, path: Path) -> Path:
    """Lay ``fig`` out, write it as a PNG at :data:`DPI` and close it (an open figure keeps its memory)."""
    fig.tight_layout()
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    return Path(path)


def plot_run(run: Run, out: Path) -> list[Path]:
    """Every figure of ``run`` into ``out``; arrays the run lacks are skipped, not faked."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    if "time" not in run.series:
        raise RunDirError(f"{run.path}: no timeseries.npz, nothing to plot")
    paths = [plot_formation(run, out / "formation.png"), plot_E(run, out / "E.png")]
    for key, stem, ylabels, what in PER_FOLLOWER:
        if key in run.series and len(run.series[key]):
            paths.append(plot_per_follower(run, key, ylabels, what, out / f"{stem}.png"))
    if "torques" in run.series and len(run.series["torques"]):
        paths.append(plot_torques(run, out / "torques.png"))
    return paths
