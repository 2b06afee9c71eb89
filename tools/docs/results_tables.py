"""The generators of docs/results.md's tables (see :mod:`.tables` and :mod:`.generators`).

Table 1 and its companions run ``formation reproduce``'s scenarios (its ``table`` of rows); the
held-out tables run ``formation reproduce --tuned examples/tuned`` (its ``evaluation_jobs``,
``run_one`` and ``markdown``): the shipped tuned gains and the defaults on seeds 6-25. Every run
goes through :func:`~.generators.results` (one pool, cached for the process).
"""

from __future__ import annotations

import functools
from typing import Any

import numpy as np

from formation.tools.experiments.reproduce import CONTROLLERS as REPRODUCE_LAWS

from .generators import LAW_TITLES, LAWS, TUNED_DIR, Job, results
from .tables import table

FIVE_SEEDS = (1, 2, 3, 4, 5)
BUDGET_MPS2 = 4.0


def _reproduce_jobs(scenario: str = "paper", seed: int | None = None, budget: float | None = None) -> list[Job]:
    """The runs of ``formation reproduce [--scenario S] [--seed N] [--budget B]``, one per law.

    The seed is always explicit, so that ``--seed 1`` and the scenario's own seed 1 are one run."""
    if seed is None:
        seed = _scenario_seed(scenario)
    return [("reproduce", scenario, seed, budget, c) for c in REPRODUCE_LAWS]


@functools.cache
def _scenario_seed(name: str) -> int:
    from formation import scenario as scenario_mod

    return scenario_mod.load(name).seed


def _reproduce(scenario: str = "paper", seed: int | None = None, budget: float | None = None) -> dict[str, Any]:
    """``reproduce``'s rows (its ``table``: indices, ratios to SOCA, effort) of those runs."""
    from formation.tools.experiments.reproduce import table as reproduce_table

    return reproduce_table(dict(zip(REPRODUCE_LAWS, _metrics(_reproduce_jobs(scenario, seed, budget)))))


def _metrics(jobs: list[Job]) -> list[dict[str, Any]]:
    """metrics.json of each run of ``jobs`` (reproduce or scenario jobs)."""
    return [r["metrics"] for r in results(jobs)]


def _grouped(v: float) -> str:
    """A whole number, its thousands set off by a space from 10 000 on (117 831; 8393)."""
    return f"{v:,.0f}".replace(",", " ") if abs(v) >= 10_000 else f"{v:.0f}"


def _sig(v: float, digits: int) -> str:
    """``digits`` significant digits, never in exponent form for numbers >= 1."""
    return f"{v:.0f}" if abs(v) >= 10 ** (digits - 1) else f"{v:.{digits}g}"


def _law_header(first: str = "index", laws: tuple[str, ...] = REPRODUCE_LAWS) -> list[str]:
    return [
        f"| {first} | ".replace("|  |", "| |") + " | ".join(LAW_TITLES[c] for c in laws) + " |",
        "|---" * (len(laws) + 1) + "|",
    ]


@table("results-table1", slow=True, needs=_reproduce_jobs)
def results_table1() -> str:
    """Table 1 on the paper's scenario (15 s, seed 1), paper convention, beside the printed values."""
    from formation import scenario as scenario_mod
    from formation.metrics import PAPER_TABLE1
    from formation.tools.analysis.conventions import INDEX_NAMES, convention_note

    base = scenario_mod.load("paper")
    rows = _reproduce()
    idx = {c: rows[c]["measured"] for c in REPRODUCE_LAWS}
    head = "| index | " + " | ".join(f"{c} | printed" if c in PAPER_TABLE1 else c for c in REPRODUCE_LAWS) + " |"
    cols = sum(2 if c in PAPER_TABLE1 else 1 for c in REPRODUCE_LAWS)
    lines = [head, "|---" * (cols + 1) + "|"]
    for k in INDEX_NAMES:
        cells = []
        for c in REPRODUCE_LAWS:
            digits = 4 if k == "RMSE" else 1  # as Table 1 prints them
            cells.append(f"{idx[c][k]:.{digits}f}")
            if c in PAPER_TABLE1:
                cells.append(f"{PAPER_TABLE1[c][k]:.{digits}f}")
        lines.append(f"| {k} | " + " | ".join(cells) + " |")
    period = 1.0 / base.rates.sensor_hz
    return "\n".join([*lines, "", f"{convention_note('paper', period)}; {base.duration_s:g} s, seed {base.seed}."])


@table("results-table1-ratios", slow=True, needs=_reproduce_jobs)
def results_table1_ratios() -> str:
    """Table 1's ratios to SOCA, measured (and as printed in the paper), `paper`, seed 1."""
    from formation.metrics import INDICES

    rows = _reproduce()
    others = REPRODUCE_LAWS[1:]
    lines = _law_header("index", others)
    for k in INDICES:
        cells = []
        for c in others:
            printed = rows[c]["paper_ratio_to_soca"]
            cells.append(f"{rows[c]['ratio_to_soca'][k]:.2f}" + (f" ({printed[k]:.2f})" if printed else ""))
        lines.append(f"| {k} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


@table("results-table1-effort", slow=True, needs=_reproduce_jobs)
def results_table1_effort() -> str:
    """Control effort and convergence of the Table 1 runs (`paper`, seed 1)."""
    from formation.results import SETTLING_FRACTION

    rows = _reproduce()
    metrics = dict(zip(REPRODUCE_LAWS, _metrics(_reproduce_jobs())))
    e0 = {metrics[c]["settling_band_m"] / SETTLING_FRACTION for c in REPRODUCE_LAWS}
    assert len(e0) == 1, "every law starts from the same formation"
    lines = _law_header("")
    for key, label, fmt in (
        ("max_abs_u_mps2", "peak abs(u), m/s²", "{:.2f}".format),
        ("u_total_variation_mps2", "total variation of u, m/s²", _grouped),
        ("final_E", "final E, m", "{:.3f}".format),
        (
            "settling_time_s",
            f"settling time (E within {SETTLING_FRACTION:.0%} of E(0) = {e0.pop():.2f} m), s".replace("%", " %"),
            "{:.2f}".format,
        ),
    ):
        cells = ["never" if rows[c][key] is None else fmt(rows[c][key]) for c in REPRODUCE_LAWS]
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


@table("results-five-seeds", slow=True, needs=lambda: [j for s in FIVE_SEEDS for j in _reproduce_jobs(seed=s)])
def results_five_seeds() -> str:
    """Table 1's indices over seeds 1-5 (`formation reproduce --seed N`), mean ± standard deviation."""
    from formation.metrics import INDICES

    per_seed = [_reproduce(seed=s) for s in FIVE_SEEDS]
    lines = _law_header()
    for k in INDICES:
        cells = []
        for c in REPRODUCE_LAWS:
            v = np.array([rows[c]["measured"][k] for rows in per_seed])
            fmt = "{:.3f}".format if k == "RMSE" else _grouped
            cells.append(f"{fmt(v.mean())} ± {fmt(v.std(ddof=1))}")
        lines.append(f"| {k} | " + " | ".join(cells) + " |")
    seeds = f"{FIVE_SEEDS[0]}-{FIVE_SEEDS[-1]}"
    return "\n".join([*lines, "", f"Mean ± standard deviation over seeds {seeds}; `paper`, 15 s; paper convention."])


@table("results-budget", slow=True, needs=lambda: _reproduce_jobs(budget=BUDGET_MPS2))
def results_budget() -> str:
    """`formation reproduce --budget 4`: Table 1 with every law's |u| capped, and the ratio to SOCA."""
    from formation.metrics import INDICES

    rows = _reproduce(budget=BUDGET_MPS2)
    lines = [
        "| index | " + " | ".join(LAW_TITLES[c] for c in REPRODUCE_LAWS) + " | ADFOFTSMC / SOCA |",
        "|---" * (len(REPRODUCE_LAWS) + 2) + "|",
    ]
    for k in INDICES:
        cells = [
            f"{rows[c]['measured'][k]:.4f}" if k == "RMSE" else _grouped(rows[c]["measured"][k]) for c in REPRODUCE_LAWS
        ]
        cells.append(f"{rows['adfoftsmc']['ratio_to_soca'][k]:.2f}")
        lines.append(f"| {k} | " + " | ".join(cells) + " |")
    note = f"`paper`, 15 s, seed 1, every law's |u| ≤ {BUDGET_MPS2:g} m/s²; paper convention."
    return "\n".join([*lines, "", note])


@table("results-100hz", needs=lambda: _reproduce_jobs("paper-100hz"))
def results_100hz() -> str:
    """`formation reproduce --scenario paper-100hz`: the laws at deployment rates, hand-picked gains."""
    rows = _reproduce("paper-100hz")
    lines = _law_header()
    for label, get, fmt in (
        ("RMSE", lambda r: r["measured"]["RMSE"], "{:.4f}".format),
        ("ISE", lambda r: r["measured"]["ISE"], _grouped),
        ("ITAE", lambda r: r["measured"]["ITAE"], _grouped),
        ("final E, m", lambda r: r["final_E"], "{:.3f}".format),
        ("peak abs(u), m/s²", lambda r: r["max_abs_u_mps2"], lambda v: _sig(v, 3)),
    ):
        lines.append(f"| {label} | " + " | ".join(fmt(get(rows[c])) for c in REPRODUCE_LAWS) + " |")
    return "\n".join([*lines, "", "15 s, seed 1, paper convention (E sampled at 100 Hz)."])


# ---------------------------------------------------------------- results.md: formation reproduce --tuned

HELD_OUT = "6-25"  # reproduce --tuned's default seeds
TRAIN = "1-5"  # the seeds the shipped gains were tuned on (the tune command in results.md)


def _tuned() -> tuple[dict[str, Any], dict[str, Any]]:
    """The shipped tuned scenarios (examples/tuned) and the same with each law's documented defaults."""
    from formation.tools.experiments.tune_reproduce import defaults_of, load_tuned

    tuned = load_tuned(TUNED_DIR)
    return tuned, {law: defaults_of(s, law) for law, s in tuned.items()}


def _networks() -> dict[str, dict[str, float]]:
    from formation.tools.experiments.tune_reproduce import NETWORKS

    return NETWORKS


def _evaluation_jobs(which: str, net: dict[str, float], seeds: str = HELD_OUT) -> list[Job]:
    """``reproduce --tuned``'s runs of the tuned (or default) gains of every law on ``seeds``."""
    from formation.tools.experiments.tune import parse_seeds
    from formation.tools.experiments.tune_reproduce import evaluation_jobs

    scenarios = _tuned()[0 if which == "tuned" else 1]
    jobs = evaluation_jobs(scenarios, parse_seeds(seeds), net)
    return [("evaluation", text, seed, tuple(sorted(n.items()))) for text, seed, n, _ in jobs]


def _evaluate(which: str, net: dict[str, float], seeds: str = HELD_OUT) -> dict[str, dict[str, np.ndarray]]:
    """Per law and measure, the values over ``seeds`` (reproduce --tuned's ``evaluate``)."""
    from formation.tools.experiments.tune import parse_seeds
    from formation.tools.experiments.tune_reproduce import per_law

    scenarios = _tuned()[0 if which == "tuned" else 1]
    return per_law(scenarios, parse_seeds(seeds), results(_evaluation_jobs(which, net, seeds)))


def _held_out_jobs(title: str) -> list[Job]:
    net = _networks()[title]
    return _evaluation_jobs("tuned", net) + _evaluation_jobs("default", net)


def _held_out(title: str) -> str:
    """``reproduce --tuned examples/tuned``'s table of one network, without its heading."""
    from formation.tools.experiments.tune import parse_seeds
    from formation.tools.experiments.tune_reproduce import markdown

    net = _networks()[title]
    text = markdown(title, _evaluate("tuned", net), _evaluate("default", net), {}, parse_seeds(HELD_OUT))
    heading, blank, *rest = text.split("\n")
    assert heading == f"### {title}" and blank == "", "tune_reproduce.markdown starts with its heading"
    return "\n".join(rest)


CLEAN, FAULTY = "clean", "faulty (20 ms delay, 20 % loss)"


@table("results-held-out-clean", slow=True, needs=lambda: _held_out_jobs(CLEAN))
def results_held_out_clean() -> str:
    """`formation reproduce --tuned examples/tuned`: tuned and default gains, seeds 6-25, clean network."""
    return _held_out(CLEAN)


@table("results-held-out-faulty", slow=True, needs=lambda: _held_out_jobs(FAULTY))
def results_held_out_faulty() -> str:
    """The same, with 20 ms delay and 20 % loss on every share link."""
    return _held_out(FAULTY)


@table("results-search-space")
def results_search_space() -> str:
    """What `formation tune` searches: every law's gains and their bounds (tune_space.SPACES)."""
    from formation.tools.experiments.tune_space import markdown_table

    return markdown_table()


def _tuned_gains_jobs() -> list[Job]:
    return _evaluation_jobs("default", {}, TRAIN) + _evaluation_jobs("tuned", {}, TRAIN)


@table("results-tuned-gains", slow=True, needs=_tuned_gains_jobs)
def results_tuned_gains() -> str:
    """The shipped tuned gains (examples/tuned) beside the defaults, with their training ISE (seeds 1-5)."""
    from formation.tools.experiments.tune_space import SPACES

    tuned, defaults = _tuned()
    ise = {"default": _evaluate("default", {}, TRAIN), "tuned": _evaluate("tuned", {}, TRAIN)}

    def gains(s: Any, law: str, fmt: str) -> str:
        return ", ".join(f"{k} {getattr(s.gains[law], k):{fmt}}" for k in SPACES[law])

    lines = ["| law | default gains (training ISE) | tuned gains (training ISE) |", "|---|---|---|"]
    for law in tuned:
        d = f"{gains(defaults[law], law, 'g')} ({ise['default'][law]['ISE'].mean():.0f})"
        t = f"{gains(tuned[law], law, '.3g')} ({ise['tuned'][law]['ISE'].mean():.0f})"
        lines.append(f"| `{law}` | {d} | {t} |")
    note = (
        f"Training ISE: the mean ISE (paper convention) over seeds {TRAIN}, |u| ≤ "
        f"{next(iter(tuned.values())).agent.max_accel_mps2:g} m/s², the tuner's objective."
    )
    return "\n".join([*lines, "", note])


def _claim_jobs() -> list[Job]:
    return _reproduce_jobs() + _held_out_jobs(CLEAN) + _held_out_jobs(FAULTY)


@table("results-claim", slow=True, needs=_claim_jobs)
def results_claim() -> str:
    """The claim, four ways: ADFOFTSMC's ISE ratios and the ranking on ISE in every setting."""
    from formation.metrics import PAPER_TABLE1

    def ratio(r: float) -> str:
        return f"{r:.2f}" + (f" ({r:.3f})" if abs(r - 1) < 0.02 else "")

    def row(setting: str, ise: dict[str, float]) -> str:
        ranking = ", ".join(LAW_TITLES[c] for c in sorted(ise, key=ise.__getitem__))
        a = ise["adfoftsmc"]
        return f"| {setting} | {ratio(a / ise['soca'])} | {ratio(a / ise['dsmc'])} | {ranking} |"

    def held_out(which: str, title: str) -> dict[str, float]:
        return {c: float(v["ISE"].mean()) for c, v in _evaluate(which, _networks()[title]).items()}

    rows = _reproduce()
    budget = next(iter(_tuned()[0].values())).agent.max_accel_mps2
    cap = f"\\|u\\| ≤ {budget:g} m/s²"
    seeds = f"held-out seeds {HELD_OUT}"
    lines = [
        "| setting | ADFOFTSMC / SOCA, ISE | ADFOFTSMC / DSMC, ISE | ranking on ISE (best first) |",
        "|---|---|---|---|",
        row("as printed in the paper (Table 1)", {c: PAPER_TABLE1[c]["ISE"] for c in LAWS}),
        row(
            "the paper's gains and our documented defaults, `paper` (1 kHz), no cap, seed 1",
            {c: rows[c]["measured"]["ISE"] for c in REPRODUCE_LAWS},
        ),
        row(f"the same gains, `paper-100hz`, {cap}, {seeds}", held_out("default", CLEAN)),
        row(
            f"**every law tuned the same way** (200 trials each), `paper-100hz`, {cap}, {seeds}, clean network",
            held_out("tuned", CLEAN),
        ),
        row("the same tuned gains, 20 ms delay and 20 % loss on every share link", held_out("tuned", FAULTY)),
    ]
    return "\n".join(lines)
