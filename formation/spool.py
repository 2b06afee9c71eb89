"""Rows of a long run kept in a file, not in the process's memory; and giving freed heap back.

A networked run's monitor and plant keep the full-rate record of the run (the monitor's
:class:`~formation.results.RunRecord`, the plant's ground truth) until the end, when it is written
to ``timeseries.npz`` / ``ground_truth.npz``. In RAM that record grows with the run (about 4.5 MB per
simulated minute of ``paper-100hz``, ten times that at 1 kHz). :class:`SpooledRows` has the interface
of :class:`~formation.results.Rows` but its array is a shared memory map of a file in a spool
directory: every ~1 MB of new rows its written pages are dropped from the process
(``madvise(MADV_DONTNEED)``), so the process's resident memory stays flat while the data stays in the
file (and in the kernel's page cache while there is room: that is not the process's memory, the kernel
writes the pages back and reclaims them when it needs the room). :meth:`SpooledRows.array` is a read-only view of the
file, so saving it (``np.savez``) streams from the file instead of copying it into RAM first.

:func:`trim_heap` returns freed heap memory to the system (glibc keeps it otherwise: 8-18 MB in the
monitor each time it was measured); :class:`HeapTrimmer` calls it at most every ``period_s``.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import logging
import mmap
import os
import time
from pathlib import Path
from typing import Any

import numpy as np

log = logging.getLogger("formation.spool")

RELEASE_BYTES = 1 << 20  # drop the written pages from the process every ~1 MB of new rows
SUFFIX = ".f64"  # a spool file: raw float64 rows, C order
SPOOL_DIR = ".spool"  # under a run's out dir: OUT/.spool/<role>/
TRIM_PERIOD_S = 10.0


def spool_dir(out: Path | str, role: str) -> Path | None:
    """``role``'s spool directory in a run's out dir (one per process), made now; None (keep the rows
    in memory, with a warning) when it cannot be made."""
    directory = Path(out) / SPOOL_DIR / f"{role.replace('/', '-')}-{os.getpid()}"
    try:
        directory.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        log.warning("cannot spool into %s (%s): the run's rows stay in memory", directory, exc.strerror or exc)
        return None
    return directory


class SpooledRows:
    """Rows of one shape appended into a float64 memory-mapped file that grows by doubling.

    ``capacity`` is the expected number of rows (from the schedule); the file is created sparse at
    that size, so an oversized capacity costs neither disk nor memory. A run that goes beyond it gets a
    file twice as large (the rows so far copied over: rare). Every ``release_rows`` rows (about
    :data:`RELEASE_BYTES`) :meth:`release` drops the written pages from the process; reading them
    again (``data``, :meth:`array`) maps them back from the file.
    """

    __slots__ = ("data", "n", "path", "release_rows", "_map", "_row_bytes", "_synced_bytes", "_next_release")

    def __init__(self, shape: tuple[int, ...], capacity: int, path: Path | str) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._row_bytes = 8 * int(np.prod(shape, dtype=np.int64))
        self.release_rows = max(1, RELEASE_BYTES // max(1, self._row_bytes))
        self.n = 0
        self._open(self.path, max(1, int(capacity)), shape)
        self._next_release = self.release_rows

    def _open(self, path: Path, capacity: int, shape: tuple[int, ...]) -> None:
        self._map = np.memmap(path, dtype=np.float64, mode="w+", shape=(capacity, *shape))
        # rows are written through a plain ndarray on the same pages: np.memmap's indexing is slower
        self.data = self._map.view(np.ndarray)
        self._synced_bytes = 0

    def __len__(self) -> int:
        return self.n

    def append(self, row: Any) -> None:
        if self.n == len(self.data):
            self._grow()
        self.data[self.n] = row
        self.n += 1
        if self.n >= self._next_release:
            self.release()

    def _grow(self) -> None:
        """A file twice as large: the rows so far copied in (in chunks of pages, each released), renamed over."""
        old, old_map, n = self.data, self._map, self.n
        bigger = self.path.with_name(self.path.name + ".grow")
        self._open(bigger, 2 * len(old), old.shape[1:])
        step = self.release_rows * 16
        for start in range(0, n, step):
            end = min(n, start + step)
            self.data[start:end] = old[start:end]
            self.n = end
            self.release()
        self.n = n
        os.replace(bigger, self.path)
        # the old mapping's pages go with it once nothing refers to it (views handed out keep it valid)
        del old, old_map

    def release(self, sync: bool = False) -> None:
        """Drop every fully written page of the file from this process (its resident memory); the data
        stays in the file. ``sync``: first write the pages written since the last sync to disk (msync).

        Not synced by default: the mapping is shared, so a dropped page's data stays in the kernel's
        page cache (dirty, written back by the kernel within its writeback interval), and msync blocks
        on the disk: 3.5 ms per MB median, 40 ms at worst on the test machine, too long for the
        plant's real-time loop (madvise alone: 0.06 ms).
        """
        self._next_release = self.n + self.release_rows
        written = self.n * self._row_bytes
        whole = written - written % mmap.PAGESIZE
        if whole <= 0:
            return
        raw = self._map._mmap  # numpy's memmap keeps the mmap.mmap it maps (offset 0 of the file)
        if raw is None:
            return
        if sync and whole > self._synced_bytes:
            raw.flush(self._synced_bytes, whole - self._synced_bytes)  # msync of the new pages
            self._synced_bytes = whole
        raw.madvise(mmap.MADV_DONTNEED, 0, whole)

    def array(self) -> np.ndarray:
        """The rows so far, as a read-only (rows, *shape) view of the file (no copy: valid after
        :meth:`remove`, until the view is dropped)."""
        view = self.data[: self.n]
        view.flags.writeable = False
        return view

    def remove(self) -> None:
        """Delete the spool file (views of it stay readable until they are dropped)."""
        self.path.unlink(missing_ok=True)
        self.path.with_name(self.path.name + ".grow").unlink(missing_ok=True)


def remove_spool(directory: Path | str | None) -> None:
    """Delete a process's spool directory (:func:`spool_dir`) and its files, and ``.spool`` once empty."""
    if directory is None:
        return
    directory = Path(directory)
    if not directory.is_dir():
        return
    for f in directory.iterdir():
        if f.is_file() and (f.suffix == SUFFIX or f.name.endswith(SUFFIX + ".grow")):
            f.unlink(missing_ok=True)
    for d in (directory, directory.parent):
        try:
            d.rmdir()  # only when empty: another process's spool (or a file not ours) stays
        except OSError:
            break
        if directory.parent.name != SPOOL_DIR:
            break


def _malloc_trim() -> Any:
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
    except OSError:
        return None
    trim = getattr(libc, "malloc_trim", None)  # glibc only (musl, macOS: none)
    if trim is not None:
        trim.argtypes, trim.restype = [ctypes.c_size_t], ctypes.c_int
    return trim


_TRIM = _malloc_trim()


def trim_heap() -> bool:
    """Give the heap's free memory back to the system (glibc ``malloc_trim(0)``); False when there
    is no glibc (nothing done) or nothing could be released."""
    return bool(_TRIM(0)) if _TRIM is not None else False


class HeapTrimmer:
    """Calls :func:`trim_heap` from a loop, at most every ``period_s`` of wall time (s)."""

    __slots__ = ("period_s", "next_s", "calls")

    def __init__(self, period_s: float = TRIM_PERIOD_S) -> None:
        self.period_s = period_s
        self.next_s = time.monotonic() + period_s
        self.calls = 0

    def maybe(self) -> None:
        now = time.monotonic()
        if now >= self.next_s:
            self.next_s = now + self.period_s
            self.calls += 1
            trim_heap()


# One per process (a hosting process runs many control loops; the plant and the monitor call it too):
# freed heap back to the system every ~10 s, which glibc would otherwise keep.
HEAP_TRIMMER = HeapTrimmer()
