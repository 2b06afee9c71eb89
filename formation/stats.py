"""Small summary statistics of measured figures (latencies, ages), as reported in diagnostics."""

from __future__ import annotations

from collections.abc import Collection

import numpy as np


def percentile(values: Collection[float], q: float) -> float | None:
    """The ``q``-th percentile of ``values`` (any sized iterable of numbers), None when there are none."""
    if not len(values):
        return None
    return float(np.percentile(np.fromiter(values, float, count=len(values)), q))
