"""Arithmetic on the two axes of a 2-vector as Python floats, matching numpy bit for bit.

The hot path of a control step works on 2-vectors. One numpy call costs about a microsecond
whatever the size, the same arithmetic on two Python floats a few dozen nanoseconds, and IEEE
+, -, *, / give the same bits either way (as do math.sin/cos and numpy's on this platform). The
helpers here are the numpy functions the laws and the plant use, for one float, with numpy's
answers for NaN and signed zeros.
"""

from __future__ import annotations

import numpy as np


def as_floats(x: np.ndarray | tuple[float, float]) -> tuple[float, float]:
    """The two axes of a 2-vector as Python floats."""
    if isinstance(x, np.ndarray):
        a, b = x.tolist()
        return a, b
    return float(x[0]), float(x[1])


def sign(x: float) -> float:
    """np.sign of one float: -1, 0 (for either zero) or 1; NaN stays NaN."""
    if x > 0.0:
        return 1.0
    if x < 0.0:
        return -1.0
    return 0.0 if x == 0.0 else x


def maximum(x: float, lo: float) -> float:
    """np.maximum(x, lo) of floats: a NaN x stays NaN, and of two equal values (0.0 and -0.0) the
    second is returned, as numpy does (Python's max returns the first)."""
    return x if x > lo or x != x else lo


def minimum(x: float, hi: float) -> float:
    """np.minimum(x, hi) of floats (see :func:`maximum`)."""
    return x if x < hi or x != x else hi


def clip(x: float, lo: float, hi: float) -> float:
    """np.minimum(np.maximum(x, lo), hi) of one float (:func:`maximum` then :func:`minimum`, inlined:
    it runs a few times per control step)."""
    x = x if x > lo or x != x else lo
    return x if x < hi or x != x else hi
