"""The float helpers of the hot path give numpy's answers, NaN and signed zeros included."""

from __future__ import annotations

import itertools
import math

import numpy as np

from formation.scalar import as_floats, clip, maximum, minimum, sign

VALUES = (math.nan, -0.0, 0.0, 2.0, -2.0, 0.5, -0.5, math.inf, -math.inf, 1.0, -1.0)


def same(a: float, b: float) -> bool:
    """Equal bits for our purposes: both NaN, or equal with the same sign (so 0.0 != -0.0)."""
    return (math.isnan(a) and math.isnan(b)) or (a == b and math.copysign(1.0, a) == math.copysign(1.0, b))


def test_maximum_minimum_and_clip_are_numpys():
    for x, y in itertools.product(VALUES, VALUES):
        assert same(maximum(x, y), float(np.maximum(np.array([x]), y)[0])), (x, y)
        assert same(minimum(x, y), float(np.minimum(np.array([x]), y)[0])), (x, y)
    for x in VALUES:
        assert same(clip(x, -1.0, 1.0), float(np.minimum(np.maximum(np.array([x]), -1.0), 1.0)[0])), x
        assert same(clip(x, 0.0, 5.0), float(np.minimum(np.maximum(np.array([x]), 0.0), 5.0)[0])), x


def test_sign_is_numpys():
    for x in VALUES:
        assert same(sign(x), float(np.sign(np.array([x]))[0])), x


def test_as_floats_gives_python_floats():
    for v in (np.array([1.5, -2.0]), (1.5, -2.0), [np.float64(1.5), -2]):
        a, b = as_floats(v)
        assert (type(a), type(b)) == (float, float) and (a, b) == (1.5, -2.0)
