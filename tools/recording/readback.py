"""Reading a team recording (.rrd) back with rerun's own reader: scalar series as arrays, entity
paths, row counts, and the default blueprint's timeline. Used by the tests and by tools that check
what a run recorded."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import rerun as rr

from formation.tools.recording.layout import SIM_TIME


def _entity(entity: str) -> str:
    return "/" + entity.strip("/")


def read_scalars(path: Path, entity: str) -> tuple[np.ndarray, np.ndarray]:
    """Read the Scalars of ``entity`` (e.g. "errors/E") from the .rrd ``path`` with rerun's reader.

    Returns (sim_time in s, shape (rows,), values (rows, k)), sorted by sim_time. Rows without a
    sim_time index are ignored. Raises KeyError when the entity has no scalars in the file.
    """
    ent = _entity(entity)
    stream = (
        rr.chunk.RrdReader(Path(path))
        .stream()
        .filter(content=ent, is_static=False, has_timeline=SIM_TIME, components="Scalars:scalars")
    )
    batches = [c.to_record_batch() for c in stream if c.entity_path == ent]
    if not batches:
        raise KeyError(f"{path}: no scalars at {ent}")
    times: list[np.ndarray] = []
    values: list[np.ndarray] = []
    for b in batches:
        t = b.column(SIM_TIME).cast(pa.int64()).to_numpy(zero_copy_only=False)
        col = b.column("Scalars:scalars")
        lengths = col.value_lengths().to_numpy(zero_copy_only=False)
        if lengths.size and np.any(lengths != lengths[0]):
            raise ValueError(f"{path}: rows of {ent} have different numbers of scalars: {sorted(set(lengths))}")
        flat = col.flatten().to_numpy(zero_copy_only=False).astype(np.float64)
        k = int(lengths[0]) if lengths.size else 0
        times.append(t)
        values.append(flat.reshape(len(t), k))
    ks = {v.shape[1] for v in values}
    if len(ks) > 1:
        raise ValueError(f"{path}: rows of {ent} have different numbers of scalars: {sorted(ks)}")
    t_ns = np.concatenate(times)
    order = np.argsort(t_ns, kind="stable")
    return t_ns[order] / 1e9, np.concatenate(values)[order]


def read_table(path: Path, entity: str, component: str | None = None) -> pa.Table:
    """Every temporal row of ``entity`` as one arrow table (columns: the timelines and components,
    e.g. "Points2D:positions"), sorted by sim_time."""
    ent = _entity(entity)
    kwargs: dict[str, Any] = {"content": ent, "is_static": False}
    if component is not None:
        kwargs["components"] = component
    chunks = rr.chunk.RrdReader(Path(path)).stream().filter(**kwargs)
    batches = [c.to_record_batch() for c in chunks if c.entity_path == ent]
    if not batches:
        raise KeyError(f"{path}: no temporal rows at {ent}")
    return pa.Table.from_batches(batches).sort_by(SIM_TIME)


def entity_paths(path: Path, temporal_only: bool = False) -> set[str]:
    """Every entity path (leading "/") in the recording at ``path``."""
    stream = rr.chunk.RrdReader(Path(path)).stream()
    if temporal_only:
        stream = stream.filter(is_static=False)
    return {c.entity_path for c in stream}


def row_count(path: Path, entity: str, component: str | None = None) -> int:
    """Number of temporal rows logged at ``entity`` (optionally only rows holding ``component``,
    e.g. "Points2D:positions")."""
    ent = _entity(entity)
    kwargs: dict[str, Any] = {"content": ent, "is_static": False}
    if component is not None:
        kwargs["components"] = component
    return sum(c.num_rows for c in rr.chunk.RrdReader(Path(path)).stream().filter(**kwargs) if c.entity_path == ent)


def timelines(path: Path, entity: str) -> set[str]:
    """The timelines the temporal rows of ``entity`` are indexed by."""
    ent = _entity(entity)
    chunks = rr.chunk.RrdReader(Path(path)).stream().filter(content=ent, is_static=False)
    return {name for c in chunks if c.entity_path == ent for name in c.timeline_names}


def chunk_count(path: Path, entity: str | None = None) -> int:
    """Number of chunks in the file, or of temporal chunks at ``entity`` (the viewer's cost to
    assemble a view grows with them)."""
    chunks = rr.chunk.RrdReader(Path(path)).stream()
    if entity is None:
        return sum(1 for _ in chunks)
    ent = _entity(entity)
    return sum(1 for c in chunks.filter(content=ent, is_static=False) if c.entity_path == ent)


def blueprint_timeline(path: Path) -> str | None:
    """The timeline the recording's default blueprint opens on (its time panel's), or None."""
    reader = rr.chunk.RrdReader(Path(path))
    for store in reader.blueprints():
        for chunk in reader.stream(store=store):
            if chunk.entity_path != "/time_panel":
                continue
            batch = chunk.to_record_batch()
            for name in batch.schema.names:
                if name.endswith(":timeline"):
                    values = [v for v in batch.column(name).to_pylist() if v]
                    if values:
                        return str(values[-1][0] if isinstance(values[-1], list) else values[-1])
    return None
