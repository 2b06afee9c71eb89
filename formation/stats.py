"""Small summary statistics of measured figures (latencies, ages), as reported in diagnostics."""

from __future__ import annotations

import itertools
from collections.abc import Collection, Sequence

import numpy as np

# A process's periodic diagnostics summarise this many of the newest values, not the whole buffer:
# percentiles of a 200 000-value buffer cost ~10 ms, once a second, inside a real-time loop (the
# plant's loop latency p99 doubled over a 30-minute soak as its buffers filled). Final reports use all.
LIVE_WINDOW = 5000


def percentile(values: Collection[float], q: float) -> float | None:
    """The ``q``-th percentile of ``values`` (any sized iterable of numbers), None when there are none."""
    if not len(values):
        return None
    return float(np.percentile(np.fromiter(values, float, count=len(values)), q))


def newest(values: Sequence[float], n: int | None) -> Sequence[float]:
    """The ``n`` newest of ``values`` (a list or deque, oldest first); all of them when ``n`` is None."""
    if n is None or len(values) <= n:
        return values
    return list(itertools.islice(reversed(values), n))
