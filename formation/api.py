"""The Python API, for notebooks and scripts: what the ``formation`` command does, as functions.

>>> from formation import api
>>> s = api.scenario("paper", duration_s=5.0)          # a built-in scenario, or a TOML file
>>> s = api.with_gains(s, "adfoftsmc", k_s=3.0)         # change one gain of one law
>>> rec = api.simulate(s)                               # in-process; a RunRecord of arrays
>>> rec.metrics()["indices"]["paper"]["RMSE"]

``run`` starts the team as processes over Zenoh (``formation run``), ``sweep`` runs an experiment
grid (``formation sweep``) and ``load_run`` reads any run directory back. The command line is a thin
layer on these functions. Failures raise the exceptions of :mod:`formation.errors` (a bad scenario:
:class:`~formation.config.ScenarioError`).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import TYPE_CHECKING, Any

from .errors import EXIT_INTERRUPTED, BadInput, Diverged, RunFailed
from .options import RecordingOptions, ScenarioChoice
from .results import RunRecord
from .scenario import Scenario
from .simulation import Progress

if TYPE_CHECKING:
    from .rundir import Run

__all__ = ["RunRecord", "Scenario", "load_run", "run", "scenario", "simulate", "sweep", "with_gains"]


def scenario(source: str | Path | Scenario = "paper", **overrides: Any) -> Scenario:
    """A scenario: a built-in name (``paper``, ``paper-100hz``), a TOML file, or a Scenario, with
    overrides ``controller``, ``duration_s``, ``seed``, ``latency_ms``, ``jitter_ms``, ``loss``."""
    if isinstance(source, Scenario):
        return source.with_overrides(**overrides) if overrides else source
    return ScenarioChoice(source, **overrides).load()


def with_gains(s: Scenario, law: str | None = None, **gains: Any) -> Scenario:
    """``s`` with some gains of ``law`` (default: the scenario's controller) changed, e.g. ``k_s=3.0``."""
    law = law or s.controller
    if law not in s.gains:
        raise BadInput(f"law {law!r}: not one of {', '.join(s.gains)}")
    current = s.gains[law]
    known = {f.name for f in dataclasses.fields(current)}
    unknown = sorted(set(gains) - known)
    if unknown:
        raise BadInput(f"gains.{law}: no gain named {', '.join(unknown)} (known: {', '.join(sorted(known))})")
    return dataclasses.replace(s, gains={**s.gains, law: dataclasses.replace(current, **gains)})


def simulate(s: Scenario | str | Path, progress: Progress | None = None) -> RunRecord:
    """Run the whole team in this process (the reference simulation); the record of the run.

    ``rec.metrics()`` is metrics.json's content, ``rec.save(DIR)`` writes it and timeseries.npz.
    """
    from .simulation import simulate as _simulate

    return _simulate(scenario(s), progress)


def run(
    s: Scenario | str | Path,
    out: Path | str | None = None,
    clock: str = "wall",
    *,
    namespace: str | None = None,
    lockstep_timeout_s: float | None = None,
    bridge: tuple[int, ...] = (),
    port: int | None = None,
    recording: RecordingOptions | None = None,
    echo: bool = True,
    restart: str | None = None,
    secure: bool = False,
    tls_dir: Path | str | None = None,
    bridge_cmd: str | None = None,
    fake_robots: bool = False,
    agents_per_process: int | None = None,
) -> Path:
    """Run the team as processes over Zenoh on 127.0.0.1 (``formation run``); returns the run directory.

    ``clock`` "wall" (real time) or "lockstep" (deterministic, equal to :func:`simulate`). Raises
    RunFailed when a process failed (the directory then holds what was written), Diverged when the
    control diverged, and KeyboardInterrupt when interrupted. ``restart="agents"``: an agent that
    crashes is started again instead of ending the run (wall clock). ``secure`` (or a ``tls_dir``
    holding the run's certificates): mutual TLS and the access policy on every link (docs/security.md).
    ``bridge``: robots driven by a bridge (role ``plant/<ids>``); ``bridge_cmd="ros2"`` starts it here
    (``formation bridge ros2``), ``fake_robots`` also ROS-free fake TurtleBot3s for it (docs/robots.md).
    ``agents_per_process``: followers hosted by each agent process (None: chosen from the team's size).
    """
    from .tools.launcher.launcher import Launcher, default_out

    sc = scenario(s)
    out_dir = Path(out) if out is not None else default_out(sc)
    launcher = Launcher(
        sc,
        out_dir,
        clock,
        namespace=namespace,
        echo=echo,
        bridged=tuple(bridge),
        listen_port=port,
        lockstep_timeout_s=lockstep_timeout_s,
        recording=recording,
        restart=restart,
        secure=secure,
        tls_dir=Path(tls_dir) if tls_dir is not None else None,
        bridge_cmd=bridge_cmd,
        fake_robots=fake_robots,
        agents_per_process=agents_per_process,
    )
    code = launcher.run()
    if code == EXIT_INTERRUPTED:
        raise KeyboardInterrupt
    if code == Diverged.exit_code:  # exit 4: robot and time in the message, "exit": "diverged" in metrics.json
        d = launcher.diverged or {}
        raise Diverged(f"run in {out_dir} {launcher.failure}", robot=d.get("robot"), t_s=d.get("t_s"))
    if code:
        raise RunFailed(f"run in {out_dir} failed: {launcher.failure or launcher.monitor_failure}")
    return out_dir


def sweep(
    spec: Path | str,
    out: Path | str,
    clock: str = "lockstep",
    *,
    networked: bool = False,
    jobs: int | None = None,
    rerun: bool = False,
    dask: str | None = None,
) -> Path:
    """Run (or resume) the experiment grid of ``spec`` (``formation sweep``); returns ``out``, which
    holds results.csv, summary.json and the figures. ``dask``: a Dask scheduler address or
    ``"local"`` to run the points on a Dask cluster (None: the local process pool)."""
    from .tools.experiments.sweep import run_sweep

    code = run_sweep(Path(spec), Path(out), clock=clock, networked=networked, jobs=jobs, rerun=rerun, dask=dask)
    if code:
        raise RunFailed(f"sweep {spec}: {code} (see {out})")
    return Path(out)


def load_run(path: Path | str, **kwargs: Any) -> Run:
    """Read a run directory back (metrics, time series and ground truth as arrays): see
    :func:`formation.rundir.load_run`."""
    from .rundir import load_run as _load_run

    return _load_run(path, **kwargs)
