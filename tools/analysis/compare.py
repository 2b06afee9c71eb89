"""``formation compare``: two or more runs side by side, or two groups of runs over seeds.

``formation compare RUN_A RUN_B [...] --out DIR`` writes

- ``compare.md`` / ``compare.json``: the indices (convention labelled), final E, settling time and
  effort of every run, with the difference and ratio of every run to the first;
- ``compare.png``: E(t) of every run overlaid, and each follower's abs(e_x) + abs(e_y) overlaid;
- ``compare.rrd``: a Rerun file with one recording per run and an overlay recording, all of one
  application id (see :mod:`.compare_rrd`).

``formation compare --a DIR... --b DIR... --out DIR`` compares two groups (e.g. two laws over the
same seeds): mean and standard deviation per group, the mean difference, and paired tests over the
seeds (:mod:`.stats`). Runs are paired by their metrics.json seed, or in the order given when the
seeds do not pair up.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from formation.results import finite_or_null
from formation.rundir import Run, RunDirError

from . import stats
from .conventions import INDEX_NAMES, convention_note


def _metric(*keys: str) -> Callable[[Run], float | None]:
    def get(run: Run) -> float | None:
        v: Any = run.metrics
        for k in keys:
            v = v.get(k) if isinstance(v, dict) else None
        return float(v) if isinstance(v, (int, float)) else None

    return get


def quantities(convention: str) -> list[tuple[str, Callable[[Run], float | None]]]:
    """(row label, getter) of every compared figure."""
    rows = [(f"{k}" + (" (m)" if k == "RMSE" else ""), _metric("indices", convention, k)) for k in INDEX_NAMES]
    rows += [
        ("final E (m)", _metric("final_E")),
        ("settling time (s)", _metric("settling_time_s")),
        ("peak abs(u) (m/s^2)", _metric("max_abs_u_mps2")),
        ("total variation of u (m/s^2)", _metric("u_total_variation_mps2")),
    ]
    return rows


def unique_labels(runs: Sequence[Run]) -> list[str]:
    """Directory names, with parents added until they differ."""
    depth = 1
    while True:
        labels = ["/".join(r.path.resolve().parts[-depth:]) for r in runs]
        if len(set(labels)) == len(labels) or depth > 8:
            return labels
        depth += 1


def _fmt(v: float | None) -> str:
    if v is None or not math.isfinite(v):
        return "n/a"
    return f"{v:.0f}" if abs(v) >= 1e4 else f"{v:.4g}"  # 4 significant digits, never 1.7e+04


def _notes(runs: Sequence[Run], convention: str) -> list[str]:
    """The convention line and warnings about what makes the runs not comparable."""
    periods = sorted({r.sample_period_s for r in runs if r.sample_period_s})
    lines = [f"Indices: {convention_note(convention, periods[0] if len(periods) == 1 else None)}."]
    if len(periods) > 1:
        rates = ", ".join(f"{1 / p:.0f} Hz" for p in periods)
        extra = " (paper-convention sums are converted to 1 ms samples)" if convention == "paper" else ""
        lines.append(f"E was sampled at different rates: {rates}{extra}.")
    durations = sorted({r.metrics.get("duration_s") for r in runs if r.metrics.get("duration_s") is not None})
    if len(durations) > 1:
        lines.append(
            f"Durations differ ({', '.join(f'{d:g} s' for d in durations)}): ISE, ITSE, ITAE, IAE grow with "
            "the duration; compare RMSE."
        )
    return lines


def side_by_side(runs: Sequence[Run], convention: str = "paper") -> dict[str, Any]:
    """Every quantity of every run, and each run's difference and ratio to the first."""
    labels = unique_labels(runs)
    rows: dict[str, Any] = {}
    for name, get in quantities(convention):
        values = [get(r) for r in runs]
        base = values[0]
        rows[name] = {
            "values": dict(zip(labels, values)),
            "diff_to_first": {
                lab: (v - base if v is not None and base is not None else None)
                for lab, v in zip(labels[1:], values[1:])
            },
            "ratio_to_first": {
                lab: (v / base if v is not None and base not in (None, 0.0) else None)
                for lab, v in zip(labels[1:], values[1:])
            },
        }
    return {
        "runs": {lab: str(r.path) for lab, r in zip(labels, runs)},
        "controllers": {lab: r.metrics.get("controller") for lab, r in zip(labels, runs)},
        "convention": convention,
        "notes": _notes(runs, convention),
        "rows": rows,
    }


def side_by_side_markdown(result: dict[str, Any]) -> str:
    labels = list(result["runs"])
    first, others = labels[0], labels[1:]
    head = ["quantity", *labels]
    for lab in others:
        head += [f"{lab} - {first}", f"{lab} / {first}"]
    lines = ["| " + " | ".join(head) + " |", "|---" * len(head) + "|"]
    for name, row in result["rows"].items():
        cells = [name, *(_fmt(row["values"][lab]) for lab in labels)]
        for lab in others:
            cells += [_fmt(row["diff_to_first"][lab]), _fmt(row["ratio_to_first"][lab])]
        lines.append("| " + " | ".join(cells) + " |")
    law = ", ".join(f"{lab}: {c}" for lab, c in result["controllers"].items())
    return "\n".join([*lines, "", f"Laws: {law}.", *result["notes"]]) + "\n"


def pair_up(a: Sequence[Run], b: Sequence[Run]) -> tuple[list[tuple[Run, Run]], str]:
    """Pairs of (a run, b run) by seed when the seeds match one to one, else in the given order."""
    seeds_a = [r.metrics.get("seed") for r in a]
    seeds_b = [r.metrics.get("seed") for r in b]
    if len(set(seeds_a)) == len(a) and set(seeds_a) == set(seeds_b) and None not in seeds_a:
        by_seed = {r.metrics.get("seed"): r for r in b}
        return [(r, by_seed[r.metrics.get("seed")]) for r in a], "paired by seed"
    if len(a) == len(b):
        return list(zip(a, b)), "paired in the order given (the seeds do not pair up one to one)"
    raise RunDirError(f"--a has {len(a)} runs and --b {len(b)}, and their seeds do not pair up: give matching runs")


def groups(a: Sequence[Run], b: Sequence[Run], convention: str = "paper") -> dict[str, Any]:
    """Mean, sd per group, mean difference b - a and the paired tests, per quantity."""
    pairs, how = pair_up(a, b)
    rows: dict[str, Any] = {}
    for name, get in quantities(convention):
        va = np.array([get(x) if get(x) is not None else np.nan for x, _ in pairs], float)
        vb = np.array([get(y) if get(y) is not None else np.nan for _, y in pairs], float)
        ok = np.isfinite(va) & np.isfinite(vb)
        t, p_t = stats.paired_t(va[ok], vb[ok])
        rows[name] = {
            "a_mean": float(np.mean(va[ok])) if ok.any() else None,
            "a_sd": float(np.std(va[ok], ddof=1)) if ok.sum() > 1 else None,
            "b_mean": float(np.mean(vb[ok])) if ok.any() else None,
            "b_sd": float(np.std(vb[ok], ddof=1)) if ok.sum() > 1 else None,
            "mean_diff_b_minus_a": float(np.mean(vb[ok] - va[ok])) if ok.any() else None,
            "pairs": int(ok.sum()),
            "t": t,
            "p_paired_t": p_t,
            "p_sign_flip": stats.sign_flip_p(va[ok], vb[ok]),
        }
    runs = [x for pair in pairs for x in pair]
    return {
        "a": [str(x.path) for x, _ in pairs],
        "b": [str(y.path) for _, y in pairs],
        "seeds": [x.metrics.get("seed") for x, _ in pairs],
        "pairing": how,
        "convention": convention,
        "notes": _notes(runs, convention),
        "rows": rows,
    }


def groups_markdown(result: dict[str, Any]) -> str:
    n = len(result["a"])
    lines = [
        f"Group a: {', '.join(result['a'])}",
        f"Group b: {', '.join(result['b'])}",
        f"{n} pairs, {result['pairing']}; seeds {result['seeds']}.",
        "",
        "| quantity | a (mean ± sd) | b (mean ± sd) | b - a | p (paired t) | p (sign flip, exact) |",
        "|---|---|---|---|---|---|",
    ]
    for name, r in result["rows"].items():

        def ms(mean: float | None, sd: float | None) -> str:
            return _fmt(mean) + (f" ± {_fmt(sd)}" if sd is not None else "")

        lines.append(
            f"| {name} | {ms(r['a_mean'], r['a_sd'])} | {ms(r['b_mean'], r['b_sd'])} | "
            f"{_fmt(r['mean_diff_b_minus_a'])} | {_fmt(r['p_paired_t'])} | {_fmt(r['p_sign_flip'])} |"
        )
    floor = 2.0 / 2**n if n else float("nan")
    lines += [
        "",
        *result["notes"],
        f"With {n} pairs the exact sign-flip test cannot give p below {floor:.3g}; "
        "the t-test assumes normal seed-to-seed differences.",
    ]
    return "\n".join(lines) + "\n"


def figure(runs: Sequence[Run], path: Path, colours_by: Sequence[int] | None = None) -> Path:
    """E(t) overlaid (log scale) above one panel per follower of abs(e_x) + abs(e_y), overlaid."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    labels = unique_labels(runs)
    followers = sorted({f for r in runs for f in r.follower_ids})
    cols = min(3, max(1, len(followers)))
    grid_rows = 1 + math.ceil(len(followers) / cols)
    fig = plt.figure(figsize=(4 * cols, 2.6 * grid_rows))
    gs = fig.add_gridspec(grid_rows, cols)
    ax_e = fig.add_subplot(gs[0, :])
    palette = plt.cm.tab10(np.arange(10))
    keys = colours_by if colours_by is not None else range(len(runs))
    for r, lab, c in zip(runs, labels, keys):
        ax_e.semilogy(r.time_s, np.maximum(r.E_m, 1e-6), lw=0.9, color=palette[c % 10], label=lab)
    ax_e.set_ylabel("E(t) (m)")
    ax_e.set_xlabel("t (s)")
    ax_e.set_title("E(t) of every run, and each follower's abs(e_x) + abs(e_y)", fontsize=10)
    ax_e.legend(fontsize=7, ncol=min(4, len(runs)))
    for n, robot in enumerate(followers):
        ax = fig.add_subplot(gs[1 + n // cols, n % cols], sharex=ax_e)
        for r, c in zip(runs, keys):
            if robot in r.follower_ids:
                k = r.follower_ids.index(robot)
                ax.plot(r.time_s, np.abs(r.errors_m[:, k, :]).sum(axis=1), lw=0.7, color=palette[c % 10])
        ax.set_title(f"robot {robot}", fontsize=8)
        ax.set_ylabel("e_i (m)", fontsize=8)
        ax.tick_params(labelsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)


def compare(
    runs: Sequence[Run],
    out: Path,
    group_a: Sequence[Run] = (),
    group_b: Sequence[Run] = (),
    convention: str = "paper",
    rrd: bool = True,
) -> tuple[str, list[Path]]:
    """Write the comparison into ``out`` (created by the caller); return (markdown, written paths)."""
    out = Path(out)
    if group_a or group_b:
        result = groups(group_a, group_b, convention)
        text = groups_markdown(result)
        everything = [*group_a, *group_b]
        colour_keys = [0] * len(group_a) + [1] * len(group_b)
    else:
        if len(runs) < 2:
            raise RunDirError("give at least two runs (or --a DIR... --b DIR...)")
        result = side_by_side(runs, convention)
        text = side_by_side_markdown(result)
        everything, colour_keys = list(runs), None
    paths = [out / "compare.md", out / "compare.json"]
    paths[0].write_text(text)
    paths[1].write_text(json.dumps(finite_or_null(result), indent=2) + "\n")
    try:
        paths.append(figure(everything, out / "compare.png", colour_keys))
    except ImportError:
        text += "\nmatplotlib is not installed: no compare.png (pip install 'formation-hil[plots]')\n"
    if rrd:
        from .compare_rrd import write_compare_rrd

        paths.append(write_compare_rrd(everything, unique_labels(everything), out / "compare.rrd"))
    return text, paths
