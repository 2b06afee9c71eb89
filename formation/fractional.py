"""Streaming fractional-order operators on uniformly sampled signals.

Both operators take one new sample per call and return the operator's value at that sample,
using every sample since the start (full memory) or only the last ``window`` samples.

- :class:`CaputoL1`: Caputo derivative D^a, 0 < a < 1, by the L1 scheme, error O(h^(2-a)).
  Caputo (not Riemann-Liouville) because formation errors start non-zero: the RL derivative of a
  non-zero start has a t^-a spike that would drive sign(S) and the adaptation.
- :class:`GrunwaldLetnikov`: Riemann-Liouville D^q (any real q; q < 0 integrates) by the
  Grunwald-Letnikov sum on the raw samples, error O(h).

Cost per call is O(memory) (a dot product over the history); both keep the history in a
contiguous buffer written back to front, so the dot product needs no copy.

Truncating the memory (the "short memory principle") costs accuracy: for D^q the neglected tail
of a signal of size F is about |F w_L|/h^q with w_L ~ L^-(1+q) / Gamma(-q), so a window of
L samples leaves an error of order F (L h)^-q / |Gamma(1-q)|, which for q = 0.22 decays very
slowly (measured: 0.4 F to 0.7 F for a 2 s window, depending on the run's length). Use full
memory for runs of tens of seconds.
"""

from __future__ import annotations

import math

import numpy as np


class _History:
    """Samples of a vector signal, newest first, in a growing buffer of shape (channels, capacity).

    Each channel's samples are contiguous (a matrix-vector product over rows is ~35 % faster than
    over columns); the newest sample is written just before the previous one, so the valid slice
    ``[:, head:cap]`` is already in newest-first order for the weights.
    """

    def __init__(self, channels: int, window: int | None, capacity: int = 4096):
        self.window = window
        self.channels = channels
        cap = capacity if window is None else max(window, 1) + capacity
        self._buf = np.zeros((channels, cap))
        self._head = cap  # index of the newest sample; the valid slice is [_head, _cap)
        self._cap = cap
        self.count = 0  # samples stored (<= window when windowed)

    def push(self, x: np.ndarray) -> None:
        if self._head == 0:
            self._regrow()
        self._head -= 1
        self._buf[:, self._head] = x
        if self.window is not None and self.count == self.window:
            # drop the oldest sample: it is the last column of the valid slice
            self._cap -= 1
        else:
            self.count += 1

    def _regrow(self) -> None:
        valid = self._buf[:, self._head : self._cap]
        if self.window is None:
            new = np.zeros((self.channels, 2 * self._buf.shape[1]))
        else:
            new = np.zeros_like(self._buf)  # windowed: same size, just move the valid slice to the end
        n = valid.shape[1]
        new[:, new.shape[1] - n :] = valid
        self._buf = new
        self._cap = new.shape[1]
        self._head = self._cap - n

    def newest_first(self) -> np.ndarray:
        """(channels, n): column 0 is the newest sample."""
        return self._buf[:, self._head : self._cap]


def _grow(weights: np.ndarray, needed: int, extend) -> np.ndarray:
    if weights.shape[0] >= needed:
        return weights
    return extend(max(needed, 2 * weights.shape[0]))


class GrunwaldLetnikov:
    """Riemann-Liouville D^q by Grunwald-Letnikov: ``h^-q sum_k w_k f(t - k h)``.

    Weights by the recursion ``w_0 = 1, w_k = w_(k-1) (1 - (q + 1) / k)``. ``q = 0`` is the
    identity exactly; ``q = 1`` the backward difference; ``q < 0`` a fractional integral.
    """

    def __init__(self, q: float, h: float, channels: int = 1, window: int | None = None):
        if h <= 0:
            raise ValueError(f"step h = {h} must be > 0")
        self.q, self.h = q, h
        self._scale = h ** (-q)
        self._history = _History(channels, window)
        self._w = self._weights(1024 if window is None else window)

    def _weights(self, n: int) -> np.ndarray:
        k = np.arange(1, n, dtype=float)
        return np.concatenate([[1.0], np.cumprod(1.0 - (self.q + 1.0) / k)])

    def step(self, x: np.ndarray | float) -> np.ndarray:
        """Push the sample at the current instant; return D^q at that instant (shape (channels,))."""
        self._history.push(x)
        hist = self._history.newest_first()
        n = hist.shape[1]
        self._w = _grow(self._w, n, self._weights)
        return self._scale * (hist @ self._w[:n])


class CaputoL1:
    """Caputo D^a, 0 < a <= 1, by the L1 scheme.

    ``D^a f(t_k) = h^-a / Gamma(2 - a) sum_{j=0}^{k-1} b_j (f_{k-j} - f_{k-j-1})`` with
    ``b_j = (j + 1)^(1-a) - j^(1-a)``. ``a = 1`` gives the backward difference.
    The first call (t = 0) returns 0: a Caputo derivative ignores the starting value.
    """

    def __init__(self, a: float, h: float, channels: int = 1, window: int | None = None):
        if not 0.0 < a <= 1.0:
            raise ValueError(f"Caputo L1 order a = {a} must be in (0, 1]")
        if h <= 0:
            raise ValueError(f"step h = {h} must be > 0")
        self.a, self.h = a, h
        self._scale = h ** (-a) / math.gamma(2.0 - a)
        self._history = _History(channels, window)  # holds differences f_m - f_(m-1)
        self._last: np.ndarray | None = None
        self._b = self._weights(1024 if window is None else window)
        self._zero = np.zeros(channels)

    def _weights(self, n: int) -> np.ndarray:
        j = np.arange(n + 1, dtype=float)
        p = j ** (1.0 - self.a)
        b = p[1:] - p[:-1]
        if self.a == 1.0:
            b[:] = 0.0
            b[0] = 1.0  # 0^0 - is taken as 0 here: a = 1 is the backward difference
        return b

    def step(self, x: np.ndarray | float) -> np.ndarray:
        """Push the sample at the current instant; return D^a at that instant (shape (channels,))."""
        x = np.asarray(x, dtype=float)
        if self._last is None:
            self._last = x.copy()
            return self._zero.copy()
        self._history.push(x - self._last)
        self._last = x.copy()
        hist = self._history.newest_first()
        n = hist.shape[1]
        self._b = _grow(self._b, n, self._weights)
        return self._scale * (hist @ self._b[:n])
