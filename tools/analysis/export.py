"""``formation export RUN --format csv|parquet``: a run's data as tidy long tables.

One file per table, into ``--out`` (default: ``RUN-export/`` beside the run; the run directory is
never written to):

- ``timeseries.<ext>``: every array of timeseries.npz, one row per value:
  ``time_s`` (s), ``robot`` (id; empty/null for E(t)), ``quantity`` (unit in the name:
  ``x_m``, ``e_x_m``, ``E_m``, ``tau_right_Nm``, ``u_x_mps2``, ``S_x``, ``rho_x``...), ``value``.
- ``ground_truth.<ext>``: the plant's true states (networked runs), same columns.
- ``events.<ext>``: safe stops, resumes, watchdog trips: ``time_s``, ``robot``, ``quantity`` (the
  event kind), ``value`` (its text).
- ``metrics.<ext>``: metrics.json flattened, ``key`` (dotted path) and ``value`` (as text).

Tables are written with pyarrow (a dependency), so pandas is not needed.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa

from formation.rundir import Run

FORMATS = ("csv", "parquet")


def arrow_table(columns: Mapping[str, np.ndarray]) -> pa.Table:
    """Tidy columns -> pyarrow Table; ``robot`` < 0 (not a robot's value) becomes null."""
    arrays: dict[str, pa.Array] = {}
    for name, values in columns.items():
        if name == "robot":
            values = np.asarray(values, dtype=np.int64)
            arrays[name] = pa.array(values, type=pa.int64(), mask=values < 0)
        elif values.dtype == object:
            arrays[name] = pa.array(values.tolist(), type=pa.string())
        else:
            arrays[name] = pa.array(values)
    return pa.table(arrays)


def flatten(value: Any, prefix: str = "") -> list[tuple[str, str]]:
    """metrics.json as (dotted key, leaf as text: strings as they are, the rest as JSON) pairs;
    lists of dicts or lists are unrolled with their index (``events[0].kind``)."""
    if isinstance(value, Mapping):
        out: list[tuple[str, str]] = []
        for k, v in value.items():
            out += flatten(v, f"{prefix}.{k}" if prefix else str(k))
        return out
    if isinstance(value, list) and any(isinstance(v, (Mapping, list)) for v in value):
        out = []
        for i, v in enumerate(value):
            out += flatten(v, f"{prefix}[{i}]")
        return out
    return [(prefix, value if isinstance(value, str) else json.dumps(value))]


def tables(run: Run) -> dict[str, pa.Table]:
    """Every table of the run (only those with data)."""
    out = {name: arrow_table(cols) for name, cols in run.tidy().items()}
    pairs = flatten(run.metrics)
    out["metrics"] = pa.table({"key": [k for k, _ in pairs], "value": [v for _, v in pairs]})
    return out


def write_table(table: pa.Table, path: Path, fmt: str) -> Path:
    if fmt == "csv":
        import pyarrow.csv as pacsv

        pacsv.write_csv(table, path)
    elif fmt == "parquet":
        import pyarrow.parquet as pq

        pq.write_table(table, path)
    else:
        raise ValueError(f"--format {fmt!r}: expected one of {', '.join(FORMATS)}")
    return path


def export(run: Run, out_dir: Path, fmt: str) -> list[Path]:
    """Write every table of ``run`` to ``out_dir`` as ``<table>.<fmt>``; return the paths."""
    if fmt not in FORMATS:
        raise ValueError(f"--format {fmt!r}: expected one of {', '.join(FORMATS)}")
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    return [write_table(t, out_dir / f"{name}.{fmt}", fmt) for name, t in tables(run).items()]
