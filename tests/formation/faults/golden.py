"""Golden figures of the fault model, computed by the code before the split of formation/faults.py
into the package formation/faults/ (stored in golden.json, checked by test_golden.py).

- ``link``: delivery times and counters of single links (every feature, every jitter distribution);
- ``injector``: the order in which an injector hands over the messages of several links, and its counters;
- ``runs``: the per-link counters (exact floats included) of in-process runs of paper-100hz with faults. They
  depend only on the fault model and the schedule (which messages are sent when), not on the control
  numerics, so other work on the control core does not move them.

``python -m tests.formation.faults.golden`` prints these figures; with ``--arrays`` it also prints the sha256
of every array of the runs (the whole pipeline, control core included): run it before and after a change
to the fault code, in the same tree, and compare.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math

import numpy as np

from formation.faults import FaultInjector, LinkFaults, LinkFaultSpec, NetworkSpec, Outage

LINK_SPECS = (
    LinkFaultSpec(),
    LinkFaultSpec(delay_ms=20.0, jitter_ms=5.0, loss=0.2),
    LinkFaultSpec(delay_ms=20.0, jitter_ms=8.0, jitter_distribution="normal", delay_correlation=0.5),
    LinkFaultSpec(delay_ms=20.0, jitter_ms=8.0, jitter_distribution="pareto", duplicate=0.1),
    LinkFaultSpec(ge_p=0.05, ge_r=0.3, ge_1_h=0.9, ge_1_k=0.02, delay_ms=5.0),
    LinkFaultSpec(delay_ms=30.0, reorder=0.3, reorder_gap=3, duplicate=0.05, jitter_ms=2.0),
    LinkFaultSpec(rate_limit_bps=64_000.0, delay_ms=1.0, duplicate=0.1),
    LinkFaultSpec(delay_ms=1.0, jitter_ms=10.0, jitter_distribution="normal"),  # clipped at zero
)
LINKS = (("share", 1, 2), ("share", 6, 1), ("sensor", 3, 3), ("actuation", 2, 2))


# the counters the model had before the split; counters added since (new drop reasons) are left out
COUNTERS = (
    "sent",
    "delivered",
    "dropped_random",
    "dropped_burst",
    "dropped_outage",
    "duplicated",
    "reordered",
    "delayed",
    "delay_mean_ms",
    "delay_p50_ms",
    "delay_p99_ms",
)


def _old(counters: dict) -> dict:
    return {k: counters[k] for k in COUNTERS}


def _sha(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def link_digest(n: int = 1_500) -> str:
    h = hashlib.sha256()
    for k, spec in enumerate(LINK_SPECS):
        for link in LINKS:
            outages = ((3.0, 4.5),) if k % 2 else ()
            lf = LinkFaults(spec, 7 + k, *link, outages=outages)
            times = []
            for m in range(n):
                got = lf.admit(m * 0.01, 60 + (m % 5) * 20)
                times.extend([float(m), *got, math.nan])  # NaN separates messages
            h.update(np.asarray(times, dtype=np.float64).tobytes())
            h.update(json.dumps(_old(lf.counters()), sort_keys=True).encode())
    return h.hexdigest()


def injector_digest(n: int = 1_500) -> str:
    net = NetworkSpec(
        sensor=LinkFaultSpec(delay_ms=2.0, jitter_ms=1.0, jitter_distribution="normal"),
        share=LinkFaultSpec(delay_ms=25.0, jitter_ms=10.0, loss=0.1, duplicate=0.05, reorder=0.2),
        outages=(Outage(5.0, 6.0, channel="share", sender=3),),
    )
    inj = FaultInjector(net, 3)
    order = []
    for m in range(n):
        t = m * 0.01
        inj.receive("sensor", 1, 1, t, ("sensor", m))
        for j in (2, 3):
            inj.receive("share", j, 1, t, ("share", j, m))
        if m % 2:
            order.extend(msg for _, _, msg in inj.due(t))
            order.append(("next_due", inj.next_due_s(), inj.pending))
    order.extend(msg for _, _, msg in inj.due(math.inf))
    counters = {name: _old(c) for name, c in inj.counters().items()}
    return _sha(json.dumps([order, counters], sort_keys=True).encode())


def run_scenarios() -> dict:
    from formation import scenario as scenario_mod

    base = scenario_mod.load("paper-100hz").with_overrides(duration_s=6.0)
    share = LinkFaultSpec(
        delay_ms=15.0,
        jitter_ms=6.0,
        jitter_distribution="pareto",
        delay_correlation=0.3,
        ge_p=0.05,
        ge_r=0.25,
        ge_1_h=0.9,
        ge_1_k=0.01,
        duplicate=0.05,
        reorder=0.2,
        reorder_gap=2,
    )
    net = NetworkSpec(
        sensor=LinkFaultSpec(delay_ms=2.0, jitter_ms=1.0, jitter_distribution="normal"),
        actuation=LinkFaultSpec(delay_ms=3.0, loss=0.02, rate_limit_bps=200_000.0),
        share=share,
        outages=(Outage(2.0, 2.5, channel="share", robot=6),),
    )
    return {
        "cli-20ms-5ms-0.2": base.with_overrides(latency_ms=20.0, jitter_ms=5.0, loss=0.2),
        "gilbert-elliott-all": dataclasses.replace(base, network=net),
    }


ARRAYS = ("t", "states", "errors", "t_control", "torques", "u", "S", "rho")


def run_figures(arrays: bool = False) -> dict:
    """Per scenario: the digest of its fault counters (and with ``arrays`` the sha256 of every array)."""
    from formation.simulation import simulate

    out = {}
    for name, s in run_scenarios().items():
        rec = simulate(s)
        links = {role: {k: _old(c) for k, c in d["links"].items()} for role, d in sorted(rec.extra["faults"].items())}
        out[name] = {"counters": _sha(json.dumps(links, sort_keys=True).encode())}
        if arrays:
            out[name]["arrays"] = {
                k: _sha(np.ascontiguousarray(getattr(rec, k), dtype=np.float64).tobytes()) for k in ARRAYS
            }
    return out


def figures(arrays: bool = False) -> dict:
    return {"link": link_digest(), "injector": injector_digest(), "runs": run_figures(arrays)}


if __name__ == "__main__":
    import sys

    print(json.dumps(figures(arrays="--arrays" in sys.argv[1:]), indent=1, sort_keys=True))
