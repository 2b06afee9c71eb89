"""Rows to Rerun columns: the buffer every kind of row goes through (:class:`Stream`) and the
``send_columns`` calls that write rows with their timelines (:class:`Sender`). One ``rr.log`` call
costs tens of microseconds; a monitor that follows a team at 100 Hz or more cannot afford one per
value, so everything temporal is sent as columns, many rows per call (one chunk in the file)."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
import rerun as rr

from formation.tools.recording.layout import SIM_TIME, WALL_TIME

Writer = Callable[[np.ndarray, "np.ndarray | None", tuple[Any, ...]], None]


def seconds_to_ns(t_s: np.ndarray) -> np.ndarray:
    """Seconds -> timedelta64[ns], rounded.

    Why not pass float seconds to ``rr.TimeColumn(duration=...)``: for float arrays rerun 0.41 does
    ``(t * 1e9).astype("timedelta64[ns]")``, which truncates (0.003 s -> 2 999 999 ns), while
    ``rr.set_time(duration=0.003)`` rounds. Rounding ourselves makes every path agree.
    """
    return np.round(np.asarray(t_s, dtype=float) * 1e9).astype(np.int64).astype("timedelta64[ns]")


class Stream:
    """Buffered rows of one kind: sim time (s), wall time (ns since the epoch, when kept) and a tuple
    of fields per row. ``write(t_s, wall_ns, fields)`` sends rows, each field with a leading row axis:
    stacked into an array, or left a list of per-row values when the stream is ``keyed`` (dicts whose
    keys come and go)."""

    __slots__ = ("write", "keyed", "t", "wall", "rows")

    def __init__(self, write: Writer, keyed: bool = False) -> None:
        self.write = write
        self.keyed = keyed
        self.t: list[float] = []
        self.wall: list[int] = []
        self.rows: list[tuple[Any, ...]] = []

    def __len__(self) -> int:
        return len(self.t)

    def add(self, t_s: float, wall_ns: int | None, fields: tuple[Any, ...]) -> None:
        self.t.append(float(t_s))
        if wall_ns is not None:
            self.wall.append(wall_ns)
        self.rows.append(fields)

    def send(self) -> None:
        """Write the buffered rows and empty the buffer (detached first: a re-entrant send, from a
        signal handler, sees only newer rows)."""
        if not self.t:
            return
        t, wall, rows = np.array(self.t), self.wall, self.rows
        self.t, self.wall, self.rows = [], [], []
        columns = tuple(zip(*rows, strict=True))
        fields = tuple(list(c) if self.keyed else np.stack(c) for c in columns)
        self.write(t, np.array(wall, np.int64) if len(wall) == len(t) else None, fields)


class Sender:
    """``send_columns`` on one recording stream, rows indexed by sim_time (and wall_time when given)."""

    def __init__(self, rec: rr.RecordingStream, named: set[str]) -> None:
        self.rec = rec
        self.named = named  # entities whose SeriesLines names were sent

    @staticmethod
    def indexes(t_s: np.ndarray, wall_ns: np.ndarray | None) -> list[rr.TimeColumn]:
        idx = [rr.TimeColumn(SIM_TIME, duration=seconds_to_ns(t_s))]
        if wall_ns is not None:
            idx.append(rr.TimeColumn(WALL_TIME, timestamp=np.asarray(wall_ns, np.int64).astype("datetime64[ns]")))
        return idx

    def scalars(self, entity: str, t_s: np.ndarray, wall_ns: np.ndarray | None, values: np.ndarray) -> None:
        """Rows of ``values`` (rows, k) as Scalars at ``entity``, one row per time."""
        values = np.asarray(values, dtype=np.float64)
        n = values.shape[0]
        if n == 0:
            return
        values = values.reshape(n, -1)
        cols = rr.Scalars.columns(scalars=values.reshape(-1)).partition(np.full(n, values.shape[1]))
        self.rec.send_columns(entity, indexes=self.indexes(t_s, wall_ns), columns=cols)

    def partitioned(
        self, entity: str, t_s: np.ndarray, wall_ns: np.ndarray | None, per_row: int, cols: rr.ComponentColumnList
    ) -> None:
        """Columns holding ``per_row`` instances per row (e.g. one point per robot)."""
        n = len(t_s)
        if n == 0 or per_row == 0:
            return
        self.rec.send_columns(entity, indexes=self.indexes(t_s, wall_ns), columns=cols.partition(np.full(n, per_row)))

    def keyed(
        self,
        t_s: np.ndarray,
        wall_ns: np.ndarray | None,
        rows: list[dict],
        entity_of: Callable[[Any], str],
        name_of: Callable[[Any], str],
    ) -> None:
        """Rows of {key: value} -> one scalar series per key (keys may come and go)."""
        per_key: dict[Any, list[int]] = {}
        for i, values in enumerate(rows):
            for key in values:
                per_key.setdefault(key, []).append(i)
        for key, where in per_key.items():
            entity = entity_of(key)
            if entity not in self.named:  # e.g. a link or source not in the scenario's graph
                self.rec.log(entity, rr.SeriesLines(names=[name_of(key)]), static=True)
                self.named.add(entity)
            idx = np.array(where)
            vals = np.array([rows[i][key] for i in where], dtype=float)
            self.scalars(entity, t_s[idx], None if wall_ns is None else wall_ns[idx], vals)

    def event(self, t_s: float, wall_ns: int | None, text: str, level: str) -> None:
        t = np.array([float(t_s)])
        wall = None if wall_ns is None else np.array([wall_ns], np.int64)
        columns = rr.TextLog.columns(text=[str(text)], level=[level])
        self.rec.send_columns("events", indexes=self.indexes(t, wall), columns=columns)
