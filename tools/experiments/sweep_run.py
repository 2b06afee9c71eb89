"""Running a sweep's points: in a local process pool, on a Dask cluster, or networked; resuming.

Each point is a deterministic run of its own scenario (:func:`formation.tools.experiments.sweep.point_scenario`),
so where it runs does not change its result.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import TYPE_CHECKING, Any

from formation import scenario as scenario_mod
from formation.config import ScenarioError
from formation.scenario import Scenario

if TYPE_CHECKING:  # sweep.py imports this module: its names are used lazily
    from .sweep import Point, SweepSpec


def run_point(args: tuple[str, str, Point, str, bool]) -> dict[str, Any]:
    """Worker: run one point in-process, write its files, return its row."""
    base_text, spec_path, point, out, rerun = args
    import tomllib as _tomllib

    from .sweep import load_spec, point_scenario

    spec = load_spec(Path(spec_path))
    base = scenario_mod.parse(_tomllib.loads(base_text), spec.base)
    s = point_scenario(base, spec, point)
    from formation import compiled_physics
    from formation.simulation import simulate

    compiled_physics.enable()  # many points per worker: the compiled physics pays (same bits)
    record = simulate(s)
    run_dir = Path(out) / "runs" / point.id
    record.save(run_dir)
    if rerun:
        from formation.tools.recording import record_run

        record_run(record, run_dir / "recording.rrd")
    (run_dir / "scenario.toml").write_text(s.to_toml())
    return json.loads((run_dir / "metrics.json").read_text())


def run_point_files(args: tuple[str, str, Point, bool]) -> tuple[dict[str, Any], dict[str, bytes]]:
    """Worker on another machine: run one point in a scratch folder; return its metrics and files.

    A cluster's workers need not share a file system with the client, so the files travel back as
    bytes and the client writes them where a local run would have (resume then works the same way).
    """
    import tempfile

    base_text, spec_text, point, rerun = args
    with tempfile.TemporaryDirectory(prefix="formation-sweep-") as tmp:
        spec_file = Path(tmp) / "spec.toml"
        spec_file.write_text(spec_text)
        metrics = run_point((base_text, str(spec_file), point, tmp, rerun))
        run_dir = Path(tmp) / "runs" / point.id
        files = {p.name: p.read_bytes() for p in run_dir.iterdir() if p.is_file()}
    return metrics, files


def dask_client(address: str):
    """A distributed Client: ``local`` starts a LocalCluster here; anything else is a scheduler address."""
    try:
        from distributed import Client, LocalCluster
    except ImportError as exc:
        raise ScenarioError("--dask needs the optional extra 'dask': pip install 'formation-hil[dask]'") from exc
    if address == "local":
        # processes, one thread each: the simulation is pure Python + numpy, threads would share a GIL
        cluster = LocalCluster(
            n_workers=os.cpu_count() or 1, threads_per_worker=1, processes=True, dashboard_address=None
        )
        return Client(cluster), cluster
    try:
        return Client(address, timeout="20s"), None
    except OSError as exc:
        raise ScenarioError(f"--dask {address}: no Dask scheduler reachable there ({exc})") from exc


def run_on_dask(address: str, base_text: str, spec: SweepSpec, todo: list[Point], out: Path, rerun: bool, progress):
    """Run the points on a Dask cluster; yield (point, metrics) as they finish, files written under ``out``."""
    from distributed import as_completed

    client, cluster = dask_client(address)
    try:
        spec_text = Path(spec.source).read_text()
        futures = {client.submit(run_point_files, (base_text, spec_text, p, rerun), pure=False): p for p in todo}
        for n, fut in enumerate(as_completed(futures), 1):
            p = futures[fut]
            metrics, files = fut.result()
            run_dir = out / "runs" / p.id
            run_dir.mkdir(parents=True, exist_ok=True)
            for name, data in files.items():
                (run_dir / name).write_bytes(data)
            progress(n, len(todo))
            yield p, metrics
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


def run_networked(base: Scenario, spec: SweepSpec, point: Point, out: Path, clock: str, rerun: bool) -> dict[str, Any]:
    from formation.tools.launcher.launcher import Launcher

    run_dir = out / "runs" / point.id
    from .sweep import point_scenario

    s = point_scenario(base, spec, point)
    monitor = [] if rerun else ["--no-rerun"]
    code = Launcher(s, run_dir, clock, echo=False, extra_args={"monitor": monitor}).run()
    if code != 0:
        raise RuntimeError(f"networked run {point.id} failed (exit {code}); see {run_dir}/logs")
    return json.loads((run_dir / "metrics.json").read_text())


def finished(run_dir: Path, s: Scenario) -> dict[str, Any] | None:
    """The metrics of a run already in ``run_dir`` if it succeeded with this very scenario, else None
    (a failed run, or one made from a different base, duration or setting, is run again)."""
    try:
        m = json.loads((run_dir / "metrics.json").read_text())
        written = (run_dir / "scenario.toml").read_text()
    except (FileNotFoundError, json.JSONDecodeError):
        return None
    if m.get("run", {}).get("exit", "ok") != "ok":
        return None

    def body(text: str) -> str:  # the first line names where the scenario was resolved from
        return text.split("\n", 1)[1]

    return m if body(written) == body(s.to_toml()) else None
