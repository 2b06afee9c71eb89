"""The generators of docs/control.md's and docs/robots.md's tables (see :mod:`.tables`).

The runs are ``formation simulate``'s, lockstep-equal, with the scenarios' own seeds: a scenario is
a job by its complete TOML (``("scenario", text)``, see :mod:`.generators`), so it runs in the same
process pool as every other table's runs; where a table shows a ``formation reproduce`` run (seed 1
of ``paper`` or ``paper-100hz``) it asks for that job, so Table 1's runs are made once. The tables
of the operators, the disturbance and the base's velocity loop compute what they show in-process
with the project's own classes (milliseconds to a second).
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np

from .generators import Job, results
from .results_tables import REPRODUCE_LAWS, _grouped, _reproduce_jobs, _sig
from .tables import table

PAPER_100HZ = "paper-100hz"
SEED = 1  # every run of these tables: the built-ins' own seed


def _load(name: str):
    from formation import scenario as scenario_mod

    return scenario_mod.load(name)


def _job(s: Any, extra_toml: str = "") -> Job:
    """The run of scenario ``s`` (a Scenario), with TOML tables appended (links, outages)."""
    return ("scenario", s.to_toml() + extra_toml)


def _one(job: Job) -> dict[str, Any]:
    (res,) = results([job])
    return res


def _law(law: str, scenario: str = PAPER_100HZ, duration_s: float | None = None):
    return _load(scenario).with_overrides(controller=law, duration_s=duration_s, seed=SEED)


def _window(res: dict[str, Any], key: str, start: float, end: float) -> np.ndarray:
    """The per-tick series ``key`` of a run summary over control ticks in (start, end]."""
    t = res["t_control"]
    return res[key][(t > start) & (t <= end)]


def _at(res: dict[str, Any], key: str, t_s: float) -> float:
    """The per-tick series ``key`` at the last control tick at or before ``t_s``."""
    return float(res[key][int(np.searchsorted(res["t_control"], t_s + 1e-9)) - 1])


# ---------------------------------------------------------------- §2 the disturbance at the head point


ALONG = r"$-(\cos\theta\,\Delta_x + \sin\theta\,\Delta_y)/m$"
ACROSS = r"$-d\,[d(\cos\theta\,\Delta_y - \sin\theta\,\Delta_x) + \Delta_\theta]/(I - m d^2)$"


@table("control-disturbance")
def control_disturbance() -> str:
    """The paper robot's disturbance mapped to the head point (eq. 14): bound and RMS per body axis."""
    from formation.robot import head_acceleration

    p = _load(PAPER_100HZ).robot
    b = p.disturbance_bound
    theta = np.linspace(0.0, 2.0 * np.pi, 721)  # every half degree, 45 degrees included
    corners = np.array([[sx, sy, sz] for sx in (-b, b) for sy in (-b, b) for sz in (-b, b)])
    states = np.zeros((theta.size, 5))
    states[:, 2] = theta
    heading = np.stack([np.cos(theta), np.sin(theta)], axis=1)
    across = np.stack([-np.sin(theta), np.cos(theta)], axis=1)
    rest = head_acceleration(states, np.zeros((theta.size, 2)), np.zeros((theta.size, 3)), p)

    def delta(d: np.ndarray) -> np.ndarray:  # delta = head acceleration of the disturbance alone
        return head_acceleration(states, np.zeros((theta.size, 2)), np.broadcast_to(d, (theta.size, 3)), p) - rest

    peak = np.zeros(2)
    for c in corners:  # |delta| is largest at a corner of the box (it is linear in the disturbance)
        dv = delta(c)
        peak = np.maximum(peak, [np.abs((dv * heading).sum(1)).max(), np.abs((dv * across).sum(1)).max()])
    # RMS of a linear map of independent components uniform in +-b: b / sqrt(3) times the row's norm
    square = np.zeros((theta.size, 2))
    for unit in np.eye(3):
        dv = delta(unit)
        square += np.stack([(dv * heading).sum(1), (dv * across).sum(1)], axis=1) ** 2
    rms = b / math.sqrt(3.0) * np.sqrt(square.mean(axis=0))
    lines = [
        "| component (body frame) | formula | bound | RMS |",
        "|---|---|---|---|",
        f"| along the heading | {ALONG} | {peak[0]:.3g} m/s² | {rms[0]:.3g} m/s² |",
        f"| across the heading | {ACROSS} | {peak[1]:.3g} m/s² | {rms[1]:.3g} m/s² |",
    ]
    note = (
        f"`{PAPER_100HZ}`'s robot, each component of Δ uniform in ±{b:g}: the bound over every heading and "
        "disturbance (reached at a corner of the box, at a heading of 45°), the RMS over the disturbance "
        "(the same at every heading)."
    )
    return "\n".join([*lines, "", note])


# ---------------------------------------------------------------- §5 the fractional operators


def _stream(op: Any, f: np.ndarray) -> float:
    out = None
    for x in f:
        out = op.step(x)
    return float(np.asarray(out)[0])


@table("control-fractional-accuracy")
def control_fractional_accuracy() -> str:
    """The operators' error at t = 1 s against the closed forms, a = 0.78, two steps."""
    from formation.fractional import CaputoL1, GrunwaldLetnikov

    a = 0.78
    q = 1.0 - a
    steps = (1e-3, 1e-2)
    rows = (
        (f"Caputo L1, $D^{{{a:g}}}\\,t$", lambda h: CaputoL1(a, h), lambda t: t, 1.0 / math.gamma(2.0 - a)),
        (f"Caputo L1, $D^{{{a:g}}}\\,t^2$", lambda h: CaputoL1(a, h), lambda t: t * t, 2.0 / math.gamma(3.0 - a)),
        (f"GL, $D^{{{q:.2g}}}\\,t$", lambda h: GrunwaldLetnikov(q, h), lambda t: t, 1.0 / math.gamma(2.0 - q)),
    )
    lines = ["| test (value at t = 1 s) | " + " | ".join(f"h = {h * 1e3:g} ms" for h in steps) + " |", "|---|---|---|"]
    for label, make, f, exact in rows:
        cells = []
        for h in steps:
            t = np.arange(round(1.0 / h) + 1) * h
            err = abs(_stream(make(h), f(t)) - exact)
            # rounding alone (a few ulps, which the platform's libm may move): not printed as a number
            cells.append("< 1e-14" if err < 1e-14 else f"{err:.1e}".replace("e-0", "e-"))
        if cells[0] == "< 1e-14":
            cells[0] += " (exact for linear f)"
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


MEMORY_RUN_S, MEMORY_H = 60.0, 0.01


@table("control-memory-window")
def control_memory_window() -> str:
    """The error of a truncated GL memory on a constant signal after 60 s, predicted and measured."""
    from formation.fractional import GrunwaldLetnikov

    q = 1.0 - 0.78
    n = round(MEMORY_RUN_S / MEMORY_H) + 1
    exact = MEMORY_RUN_S**-q / math.gamma(1.0 - q)  # D^q of the constant 1 at the end of the run
    lines = ["| window | predicted | measured |", "|---|---|---|"]
    for window_s in (2.0, 15.0, None):
        op = GrunwaldLetnikov(q, MEMORY_H, window=None if window_s is None else round(window_s / MEMORY_H))
        measured = abs(_stream(op, np.ones(n)) - exact)
        if window_s is None:
            label, predicted = f"{MEMORY_RUN_S:g} s (whole run)", "0"
        else:
            label, predicted = f"{window_s:g} s", f"{window_s**-q / math.gamma(1.0 - q) - exact:.2f} F"
        fmt = f"{measured:.3f}" if measured >= 1e-3 else f"{measured:.0e}".replace("e-0", "e-")
        lines.append(f"| {label} | {predicted} | {fmt} F |")
    note = f"D^{q:.2g} (the RL operator of `adfoftsmc`), h = {MEMORY_H * 1e3:g} ms; measured against the closed form."
    return "\n".join([*lines, "", note])


# ---------------------------------------------------------------- §6 adfoftsmc


def _reproduce_run(scenario: str, law: str) -> Job:
    (job,) = [j for j in _reproduce_jobs(scenario, SEED) if j[-1] == law]
    return job


def _spike_jobs() -> list[Job]:
    return [_reproduce_run(s, "adfoftsmc") for s in ("paper", PAPER_100HZ)]


@table("control-startup-spike", slow=True, needs=_spike_jobs)
def control_startup_spike() -> str:
    """`adfoftsmc`'s peak |u| over the run and after 1 s, `formation reproduce`, seed 1."""
    lines = ["| scenario | peak \\|u\\| over the run | peak \\|u\\| after 1 s |", "|---|---|---|"]
    for scenario, job in zip(("paper", PAPER_100HZ), _spike_jobs()):
        res = _one(job)
        after = _window(res, "u_peak", 1.0, res["metrics"]["duration_s"]).max()
        label = f"`{scenario}` (1 kHz)" if scenario == "paper" else f"`{scenario}`"
        lines.append(f"| {label} | {res['u_peak'].max():.3g} m/s² | {after:.2g} m/s² |")
    return "\n".join([*lines, "", "|u|: the largest component of a follower's u (metrics.json's `max_abs_u_mps2`)."])


def _cyclic_team(late_ms: float) -> Job:
    """8 followers of `formation scenario generate`, each row a 2-cycle: 20 ms on every share link,
    ``late_ms`` on the links that close a cycle (tests/formation/controllers/test_input_changes.py)."""
    from formation.tools.experiments.scenario_gen import team

    s = team(8, seed=SEED)
    specs = list(s.followers)
    ids = [f.id for f in specs]
    for k in range(0, len(specs) - 1, 2):  # the first of each row also hears the second: a cycle
        specs[k] = dataclasses.replace(specs[k], hears=(*specs[k].hears, ids[k + 1]))
    s = dataclasses.replace(s, followers=tuple(specs)).with_overrides(controller="adfoftsmc", latency_ms=20.0)
    links = "".join(
        f'\n[[network.links]]\nchannel = "share"\nsender = {ids[k + 1]}\nreceiver = {ids[k]}\ndelay_ms = {late_ms}\n'
        for k in range(0, len(ids) - 1, 2)
    )
    return _job(s, links)


OUTAGE = {"sender": 5, "receiver": 4, "start_s": 2.0, "end_s": 3.0}


def _outage_job() -> Job:
    o = OUTAGE
    text = f'\n[[network.outages]]\nchannel = "share"\nsender = {o["sender"]}\nreceiver = {o["receiver"]}\n'
    return _job(_law("adfoftsmc"), text + f"start_s = {o['start_s']}\nend_s = {o['end_s']}\n")


LOSS, STALE_AFTER_MS = 0.2, 15.0


def _loss_job() -> Job:
    s = _law("adfoftsmc").with_overrides(loss=LOSS)
    agent = dataclasses.replace(s.agent, stale_policy="absent", stale_after_ms=STALE_AFTER_MS)
    return _job(dataclasses.replace(s, agent=agent))


def _input_set_jobs() -> list[Job]:
    return [_cyclic_team(30.0), _cyclic_team(20.0), _outage_job(), _loss_job()]


@table("control-input-set", needs=_input_set_jobs)
def control_input_set() -> str:
    """`adfoftsmc` when its input set changes (the memory restarts): cyclic team, cut link, loss."""
    late, together, outage, loss = results(_input_set_jobs())
    o = OUTAGE
    lo, hi = o["start_s"] + 0.4, o["end_s"] + 0.6
    rows = (
        ("cyclic team, the cycle-closing input 30 ms late (one tick after the first): peak \\|u\\|", late),
        ("cyclic team, 20 ms on every link (every input at the same tick): peak \\|u\\|", together),
    )
    lines = ["| case | restart on change (this code) |", "|---|---|"]
    for label, res in rows:
        lines.append(f"| {label} | {res['u_norm_peak'].max():.3g} m/s² |")
    peak = _window(outage, "u_norm_peak", lo - 1e-9, hi).max()
    itae = outage["metrics"]["indices"]["paper"]["ITAE"]
    lines.append(
        f"| link {o['sender']} → {o['receiver']} cut in [{o['start_s']:g}, {o['end_s']:g}) s: peak \\|u\\| in "
        f"[{lo:g}, {hi:g}] s, ITAE | {peak:.3g} m/s², {_grouped(itae)} |"
    )
    lines.append(
        f'| {LOSS:.0%} loss, `stale_policy = "absent"`, `stale_after_ms = {STALE_AFTER_MS:g}` (inputs come and go): '
        f"ISE | {_grouped(loss['metrics']['indices']['paper']['ISE'])} |".replace("%", " %", 1)
    )
    seconds = {r["metrics"]["duration_s"] for r in (late, together, outage, loss)}
    assert len(seconds) == 1, "every run of the table is as long"
    note = (
        f"`{PAPER_100HZ}` (the cyclic team: 100 Hz too), seed {SEED}, {seconds.pop():g} s; |u|: the largest "
        "Euclidean norm of a follower's u; indices in the paper convention."
    )
    return "\n".join([*lines, "", note])


LEAKAGES = (0.0, 0.1)
LONG_S = 60.0


def _leakage_jobs() -> list[Job]:
    from formation.api import with_gains

    short = [_reproduce_run(PAPER_100HZ, "adfoftsmc") if leak == 0.1 else None for leak in LEAKAGES]
    jobs = []
    for leak, shared in zip(LEAKAGES, short):
        jobs.append(shared or _job(with_gains(_law("adfoftsmc"), "adfoftsmc", leakage=leak)))
        jobs.append(_job(with_gains(_law("adfoftsmc", duration_s=LONG_S), "adfoftsmc", leakage=leak)))
    return jobs


@table("control-leakage", needs=_leakage_jobs)
def control_leakage() -> str:
    """`adfoftsmc` without and with its leakage, `paper-100hz`, seed 1, 15 s and 60 s runs."""
    default = _law("adfoftsmc").gains["adfoftsmc"]
    assert default.leakage == LEAKAGES[1], "the table's second column is the default leakage"
    runs = results(_leakage_jobs())
    (s0, l0), (s1, l1) = runs[0:2], runs[2:4]
    m = [[r["metrics"] for r in pair] for pair in ((s0, l0), (s1, l1))]

    def last10(res: dict[str, Any]) -> float:
        return float(_window(res, "rho_mean", LONG_S - 10.0, LONG_S).mean())

    itae = [x[0]["indices"]["paper"]["ITAE"] for x in m]
    tv_long = [x[1]["u_total_variation_mps2"] for x in m]
    rows = [
        ("ITAE, 15 s", [_grouped(itae[0]), f"{_grouped(itae[1])} ({itae[1] / itae[0] - 1:+.0%})".replace("%", " %")]),
        ("ISE, 15 s", [_grouped(x[0]["indices"]["paper"]["ISE"]) for x in m]),
        ("final E, 15 s", [f"{x[0]['final_E']:.3f} m" for x in m]),
        ("total variation of u, 15 s", [f"{_grouped(x[0]['u_total_variation_mps2'])} m/s²" for x in m]),
        (f"max ρ, {LONG_S:g} s run (cap {default.rho_max:g})", [f"{x[1]['max_rho']:.2f}" for x in m]),
        (f"mean ρ over the last 10 s of {LONG_S:g} s", [f"{last10(r):.2f}" for r in (l0, l1)]),
        (
            f"total variation of u, {LONG_S:g} s",
            [f"{_grouped(tv_long[0])} m/s²", f"{_grouped(tv_long[1])} m/s² ({tv_long[0] / tv_long[1]:.1f}x less)"],
        ),
        (f"final E, {LONG_S:g} s", [f"{x[1]['final_E']:.3f} m" for x in m]),
    ]
    lines = ["| | `leakage = 0` | `leakage = 0.1` (default) |", "|---|---|---|"]
    lines += [f"| {label} | " + " | ".join(cells) + " |" for label, cells in rows]
    note = (
        "max ρ: the largest of any follower's two axes, mean ρ: over every follower and axis; the 15 s default "
        f"run is `formation reproduce --scenario {PAPER_100HZ}`'s; indices in the paper convention."
    )
    return "\n".join([*lines, "", note])


# ---------------------------------------------------------------- §6 adfoftsmc-paper at 100 Hz, 60 s


def _without_torque_limit(s: Any) -> Any:
    robot = dataclasses.replace(s.robot, max_torque_Nm=math.inf)
    return dataclasses.replace(
        s,
        robot=robot,
        leader=dataclasses.replace(s.leader, params=robot),
        followers=tuple(dataclasses.replace(f, params=robot) for f in s.followers),
    )


def _divergence_jobs() -> list[Job]:
    s = _law("adfoftsmc-paper", duration_s=LONG_S)
    return [_job(s), _job(_without_torque_limit(s))]


def _round(v: float) -> str:
    return "NaN" if not math.isfinite(v) else _sig(v, 2)


@table("control-paper-divergence", needs=_divergence_jobs)
def control_paper_divergence() -> str:
    """`adfoftsmc-paper` on `paper-100hz` for 60 s: the adaptation's growth, with and without the torque limit."""
    limited, free = results(_divergence_jobs())
    limit = _law("adfoftsmc-paper").robot.max_torque_Nm
    times = [10.0 * k for k in range(1, round(LONG_S / 10.0) + 1)]

    def e_max(res: dict[str, Any], t_s: float) -> float:
        t, E = res["t"], res["E"]
        sel = (t > t_s - 1.0) & (t <= t_s + 1e-9)
        return float(np.max(E[sel])) if np.isfinite(E[sel]).all() else math.nan

    def u_max(res: dict[str, Any], t_s: float) -> float:
        u = _window(res, "u_peak", t_s - 1.0, t_s + 1e-9)
        return float(u.max()) if np.isfinite(u).all() else math.nan

    def tau_max(t_s: float) -> str:
        return f"{_window(limited, 'torque_peak', t_s - 1.0, t_s + 1e-9).max():.2g}"

    def e_cell(v: float) -> str:
        return "NaN" if not math.isfinite(v) else f"{v:.3f}"

    rows = [
        ("max $\\hat\\Delta$", [_round(_at(limited, "rho_max", t)) for t in times]),
        ("max \\|u\\| in the last second (m/s²)", [_round(u_max(limited, t)) for t in times]),
        ("max E in the last second (m)", [e_cell(e_max(limited, t)) for t in times]),
        (f"largest wheel torque in the last second (N m; limit {limit:g})", [tau_max(t) for t in times]),
        ("no torque limit: max $\\hat\\Delta$", [_round(_at(free, "rho_max", t)) for t in times]),
        ("no torque limit: max E in the last second (m)", [e_cell(e_max(free, t)) for t in times]),
    ]
    lines = ["| t (s) | " + " | ".join(f"{t:g}" for t in times) + " |", "|---" * (len(times) + 1) + "|"]
    lines += [f"| {label} | " + " | ".join(cells) + " |" for label, cells in rows]
    bad = free["t"][~np.isfinite(free["E"])]
    end = f"its state is NaN from {bad[0]:.2f} s" if bad.size else "its state stays finite"
    note = (
        f"`formation simulate --scenario {PAPER_100HZ} --controller adfoftsmc-paper --duration {LONG_S:g}`, seed "
        f'{SEED}, with the built-in torque limit of {limit:g} N m (`[robot] max_torque_Nm`). The rows "no torque '
        f"limit\": the same run with `max_torque_Nm = inf`; {end}. $\\hat\\Delta$: the largest of the followers' "
        "two axes at t; |u|: its largest component."
    )
    return "\n".join([*lines, "", note])


# ---------------------------------------------------------------- §6 baselines: the effort of every law


def _peak_u_jobs() -> list[Job]:
    return _reproduce_jobs("paper", SEED) + _reproduce_jobs(PAPER_100HZ, SEED)


@table("control-peak-u", slow=True, needs=_peak_u_jobs)
def control_peak_u() -> str:
    """Every law's peak |u| in `formation reproduce` (seed 1), at 1 kHz and at 100 Hz."""
    lines = ["| scenario | " + " | ".join(REPRODUCE_LAWS) + " |", "|---" * (len(REPRODUCE_LAWS) + 1) + "|"]
    for scenario in ("paper", PAPER_100HZ):
        cells = []
        for res in results(_reproduce_jobs(scenario, SEED)):
            k = int(np.argmax(res["u_peak"]))
            when = "the first step" if k == 1 else f"t = {res['t_control'][k]:.3g} s"  # tick 0 has no law step
            cells.append(f"{_sig(res['u_peak'][k], 3)} m/s² ({when})")
        label = f"`{scenario}` (1 kHz)" if scenario == "paper" else f"`{scenario}`"
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    note = "|u|: the largest component of a follower's u (`max_abs_u_mps2`), and when it occurs."
    return "\n".join([*lines, "", note])
