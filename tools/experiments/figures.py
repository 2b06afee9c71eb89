"""Static PNG figures in the style of the paper's Figs. 4-12 (needs the ``plots`` extra: matplotlib)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # headless: never try to open a window
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from formation.results import RunRecord  # noqa: E402
from formation.tools.analysis.plot import per_axis_figure, save_figure  # noqa: E402


def formation_snapshots(record: RunRecord, path: Path, moments: int = 6) -> Path:
    """Fig. 4/7/10: robots and the desired shape at several moments, the leader's path in black."""
    s = record.scenario
    xy = record.states[:, :, :2]
    fig, ax = plt.subplots(figsize=(9, 4))
    ax.plot(xy[:, -1, 0], xy[:, -1, 1], "k-", lw=1.2, label="leader path")
    colours = plt.cm.tab10(np.arange(len(s.followers)))
    for k, f in enumerate(s.followers):
        ax.plot(xy[:, k, 0], xy[:, k, 1], "-", color=colours[k], lw=0.6, alpha=0.6, label=f"robot {f.id}")
    offsets = np.array([f.offset_m for f in s.followers])
    for idx in np.linspace(0, len(record.t) - 1, moments).astype(int):
        pts = xy[idx]
        ax.scatter(pts[:-1, 0], pts[:-1, 1], c=colours, s=18, zorder=3)
        ax.scatter(pts[-1, 0], pts[-1, 1], c="k", marker="^", s=30, zorder=3)
        desired = pts[-1] + offsets
        ring = np.vstack([pts[-1], desired, pts[-1]])
        ax.plot(ring[:, 0], ring[:, 1], ":", color="grey", lw=0.8)
        ax.annotate(
            f"{record.t[idx]:.1f} s", pts[-1], textcoords="offset points", xytext=(0, 8), fontsize=7, ha="center"
        )
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_title(f"{s.controller}: formation at several moments (dotted: desired shape)")
    ax.legend(fontsize=7, ncol=4, loc="upper left")
    return save_figure(fig, path)


def tracking_errors(record: RunRecord, path: Path) -> Path:
    """Fig. 5/8/11: e_x and e_y of every follower."""
    s = record.scenario
    ids = [f.id for f in s.followers]
    title = f"{s.controller}: formation tracking errors"
    fig = per_axis_figure(record.t, record.errors, ids, ("e_x (m)", "e_y (m)"), title, lw=0.8, ncol=5)
    return save_figure(fig, path)


def torques(record: RunRecord, path: Path) -> Path:
    """Fig. 6/9/12: left and right wheel torques of every follower."""
    s = record.scenario
    ids = [f.id for f in s.followers]
    labels = ("tau_right (N m)", "tau_left (N m)")
    title = f"{s.controller}: wheel torques"
    fig = per_axis_figure(record.t_control, record.torques, ids, labels, title, lw=0.6, ncol=5)
    return save_figure(fig, path)


def compare_E(records: dict[str, RunRecord], path: Path) -> Path:
    """E(t) of every law on one axis (log scale)."""
    fig, ax = plt.subplots(figsize=(8, 4))
    for name, r in records.items():
        ax.semilogy(r.t, np.maximum(r.E, 1e-6), lw=0.9, label=name)
    ax.set_xlabel("t (s)")
    ax.set_ylabel("E(t) (m)")
    ax.set_title("Total formation error E(t), eq. (37)")
    ax.legend()
    return save_figure(fig, path)


def paper_figures(records: dict[str, RunRecord], out: Path) -> list[Path]:
    out = Path(out)
    paths = []
    for name, r in records.items():
        paths.append(formation_snapshots(r, out / f"{name}_formation.png"))
        paths.append(tracking_errors(r, out / f"{name}_errors.png"))
        paths.append(torques(r, out / f"{name}_torques.png"))
    paths.append(compare_E(records, out / "E_comparison.png"))
    return paths
