"""Figures of a network-fault sweep (needs matplotlib): index against delay and loss, a
Gilbert-Elliott heat map, and E(t) with a scheduled fault window shaded."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from formation.scenario import Scenario  # noqa: E402
from formation.tools.analysis.plot import save_figure  # noqa: E402

INDEX = "RMSE_paper"


def _zero(v: Any) -> bool:
    return v == "" or v == 0 or v == 0.0


def _mean_std(rows: list[dict[str, Any]], key: str, index: str = INDEX) -> dict[str, tuple[list, list, list]]:
    """Per controller: x values, mean and std over seeds of ``index``."""
    out: dict[str, dict[float, list[float]]] = {}
    for r in rows:
        out.setdefault(r["controller"], {}).setdefault(float(r[key]), []).append(float(r[index]))
    res = {}
    for c, by_x in out.items():
        xs = sorted(by_x)
        res[c] = (xs, [float(np.mean(by_x[x])) for x in xs], [float(np.std(by_x[x])) for x in xs])
    return res


def consensus_delay_margin_s(base: Scenario) -> float:
    """Olfati-Saber & Murray (2004): x' = -L x(t - tau) is stable iff tau < pi / (2 lambda_max(L)).

    Drawn for reference with lambda_max of L-bar + B-bar. It is the margin of first-order consensus
    with unit gain; the Jacobi-coupled second-order laws here factor their linearised characteristic
    equation into det(D - A e^(-s tau)) (s^2 + k_v s + k_p), which has no delay margin (see
    docs/experiments.md), so their indices degrade with delay without a stability limit.
    """
    g = base.graph
    lam = max(abs(np.linalg.eigvals(g.follower_laplacian() + g.pinning())))
    return math.pi / (2.0 * lam)


_ONE_AXIS_KEYS = ("delay_ms", "loss", "ge_p", "jitter_ms")


def _one_axis(rows, key: str) -> list[dict[str, Any]]:
    """Rows where ``key`` varies and the other fault keys are zero (one grid of the spec)."""
    others = [k for k in _ONE_AXIS_KEYS if k != key]
    return [r for r in rows if not r["outage"] and r[key] != "" and all(_zero(r[k]) for k in others)]


def _index_plot(sel, key: str, xlabel: str, title: str, path: Path, decorate=None) -> Path | None:
    """RMSE (mean +- std over seeds) against ``key``, one line per law."""
    if len({float(r[key]) for r in sel}) < 2:
        return None
    fig, ax = plt.subplots(figsize=(7, 4))
    for c, (xs, m, s) in _mean_std(sel, key).items():
        ax.errorbar(xs, m, yerr=s, marker="o", capsize=3, label=c)
    if decorate is not None:
        decorate(ax, max(float(r[key]) for r in sel))
    ax.set_xlabel(xlabel)
    ax.set_ylabel("RMSE of E(t) (m)")
    ax.set_title(f"{title} (mean +- std over seeds)")
    ax.legend(fontsize=8)
    return save_figure(fig, path)


def index_vs_delay(rows, base: Scenario, out: Path) -> Path | None:
    margin_ms = consensus_delay_margin_s(base) * 1000.0

    def margin(ax, xmax: float) -> None:
        if margin_ms <= 1.5 * xmax:
            ax.axvline(margin_ms, color="k", ls="--", lw=1, label="first-order consensus margin")
        else:
            ax.text(
                0.98,
                0.03,
                f"first-order consensus delay margin pi/(2 lambda_max) = {margin_ms:.0f} ms (off scale)",
                transform=ax.transAxes,
                ha="right",
                fontsize=7,
            )

    return _index_plot(
        _one_axis(rows, "delay_ms"),
        "delay_ms",
        "delay on every inter-robot link (ms)",
        "Formation error against network delay",
        out / "index_vs_delay.png",
        margin,
    )


def index_vs_loss(rows, out: Path) -> Path | None:
    return _index_plot(
        _one_axis(rows, "loss"),
        "loss",
        "probability a share is lost (Bernoulli)",
        "Formation error against packet loss",
        out / "index_vs_loss.png",
    )


def ge_heatmaps(rows, out: Path) -> list[Path]:
    sel = [r for r in rows if not r["outage"] and r["ge_p"] != "" and r["ge_r"] != ""]
    paths = []
    for c in sorted({r["controller"] for r in sel}):
        rs = [r for r in sel if r["controller"] == c]
        ps = sorted({float(r["ge_p"]) for r in rs})
        qs = sorted({float(r["ge_r"]) for r in rs})
        if len(ps) < 2 or len(qs) < 2:
            continue
        grid = np.full((len(qs), len(ps)), np.nan)
        for i, q in enumerate(qs):
            for j, p in enumerate(ps):
                vals = [float(r[INDEX]) for r in rs if float(r["ge_p"]) == p and float(r["ge_r"]) == q]
                if vals:
                    grid[i, j] = np.mean(vals)
        fig, ax = plt.subplots(figsize=(6, 4.5))
        im = ax.imshow(grid, origin="lower", cmap="viridis", aspect="auto")
        ax.set_xticks(range(len(ps)), [f"{p:g}" for p in ps])
        ax.set_yticks(range(len(qs)), [f"{q:g}" for q in qs])
        for i, q in enumerate(qs):
            for j, p in enumerate(ps):
                loss = p / (p + q) if p + q > 0 else 0.0  # stationary loss with 1-h = 1, 1-k = 0
                ax.text(j, i, f"{grid[i, j]:.3f}\n(loss {loss:.0%})", ha="center", va="center", fontsize=7, color="w")
        ax.set_xlabel("p: good -> bad per message")
        ax.set_ylabel("r: bad -> good per message")
        ax.set_title(f"{c}: RMSE under Gilbert-Elliott burst loss")
        fig.colorbar(im, ax=ax, label="RMSE (m)")
        paths.append(save_figure(fig, out / f"ge_heatmap_{c}.png"))
    return paths


def outage_E(rows, spec, out: Path) -> Path | None:
    sel = [r for r in rows if r["outage"]]
    if not sel or spec.outage is None:
        return None
    first_seed = min(r["seed"] for r in sel)
    fig, ax = plt.subplots(figsize=(8, 4))
    for r in sel:
        if r["seed"] != first_seed:
            continue
        ts = np.load(out / "runs" / r["point"] / "timeseries.npz")
        ax.semilogy(ts["time"], np.maximum(ts["E"], 1e-4), lw=0.9, label=r["controller"])
    o = spec.outage
    ax.axvspan(float(o["start_s"]), float(o["end_s"]), color="red", alpha=0.15, label="fault window")
    what = ", ".join(f"{k} {o[k]}" for k in ("channel", "robot", "sender", "receiver") if k in o) or "every link"
    ax.set_title(f"E(t) with a scheduled cut ({what}), seed {first_seed}")
    ax.set_xlabel("t (s)")
    ax.set_ylabel("E(t) (m)")
    ax.legend(fontsize=8)
    return save_figure(fig, out / "outage_E.png")


def all_figures(rows, spec, base: Scenario, out: Path) -> list[Path]:
    paths = [
        index_vs_delay(rows, base, out),
        index_vs_loss(rows, out),
        *ge_heatmaps(rows, out),
        outage_E(rows, spec, out),
    ]
    return [p for p in paths if p is not None]
