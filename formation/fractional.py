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
memory for runs of tens of seconds, or the bounded one:

Bounded memory (``memory="bounded"``): the last ``LOCAL_SAMPLES`` samples are weighted exactly;
the tail of the weights (j >= LOCAL_SAMPLES) is replaced by a sum of geometric sequences,
``c_j ~ sum_l beta_l r_l^j``, so the tail's contribution is a few dozen running sums updated in
O(1) per sample each: cost and memory per call are constant, whatever the run's length. The
geometric sequences come from an integral representation of each scheme's weights, exact for
every j (L1: ``b_j = (1-a)/Gamma(a) int_0^inf s^(a-2) (1 - e^-s) e^(-j s) ds``; GL:
``w_k = 1/(Gamma(-q) Gamma(1+q)) int_0^inf e^(q s) (1 - e^-s)^q e^(-k s) ds``), discretised by the
trapezoidal rule in log s (step ``TAIL_LOG_STEP``). Every tail weight up to ``TAIL_MAX_SAMPLES``
samples is then within ``TAIL_WEIGHT_RTOL`` of the exact one (relative; tested), so the operator's
value differs from full memory by at most that fraction of the tail's weighted absolute sum.
Beyond ``TAIL_MAX_SAMPLES`` (2.8 h at 1 kHz) the weights' error grows slowly; nothing breaks.
"""

from __future__ import annotations

import math

import numpy as np

LOCAL_SAMPLES = 64  # bounded memory: samples weighted exactly (newest first)
TAIL_LOG_STEP = 0.5  # trapezoidal step in log s of the tail's quadrature
TAIL_MAX_SAMPLES = 10_000_000  # the tail's weights are accurate up to this many samples back
TAIL_WEIGHT_RTOL = 1e-6  # stated bound on every tail weight's relative error (measured ~4e-7 worst)
MEMORIES = ("full", "bounded")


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


def _tail_nodes(decay_order: float) -> np.ndarray:
    """Nodes s_l (log-spaced) of the tail quadrature for an integrand ~ s^decay_order near 0."""
    # below s_lo the integrand's mass is < 1e-8 of the weight at j = TAIL_MAX_SAMPLES; above s_hi
    # e^(-LOCAL_SAMPLES s) < e^-40
    s_lo = 1e-8 ** (1.0 / decay_order) / TAIL_MAX_SAMPLES
    s_hi = 40.0 / LOCAL_SAMPLES
    x = np.arange(math.log(s_lo), math.log(s_hi) + TAIL_LOG_STEP, TAIL_LOG_STEP)
    return np.exp(x)


def l1_tail(a: float) -> tuple[np.ndarray, np.ndarray]:
    """(s_l, beta_l) with ``b_j ~ sum_l beta_l exp(-s_l j)`` for the L1 weights of order a < 1."""
    s = _tail_nodes(a)
    return s, (1.0 - a) / math.gamma(a) * TAIL_LOG_STEP * s ** (a - 1.0) * -np.expm1(-s)


def gl_tail(q: float) -> tuple[np.ndarray, np.ndarray]:
    """(s_l, beta_l) with ``w_k ~ sum_l beta_l exp(-s_l k)`` for the GL weights of order q (k > q)."""
    s = _tail_nodes(1.0 + q if q > -1.0 else 1.0)
    return s, TAIL_LOG_STEP * s * np.exp(q * s) * (-np.expm1(-s)) ** q / (math.gamma(-q) * math.gamma(1.0 + q))


class _ExponentialTail:
    """``sum_{j >= n0} c_j x_(k-j)`` with ``c_j = sum_l beta_l r_l^j``: O(len(s)) per sample.

    Mode l holds ``M_l = sum_(m>=0) r_l^m x_(k-n0-m)``; when sample k arrives, sample k-n0 leaves
    the exact window and enters every mode: ``M_l <- r_l M_l + x_(k-n0)``.
    """

    def __init__(self, s: np.ndarray, beta: np.ndarray, n0: int, channels: int):
        # one row per channel: an in-place product of equal shapes costs a quarter of a broadcast one
        self._r = np.tile(np.exp(-s), (channels, 1))
        self._coef = beta * np.exp(-n0 * s)  # beta_l r_l^n0
        self._modes = np.zeros((channels, s.shape[0]))

    def push(self, leaving: np.ndarray) -> None:
        """``leaving``: the sample that leaves the window, shape (channels, 1) (a column view)."""
        self._modes *= self._r
        self._modes += leaving

    def value(self) -> np.ndarray:
        return self._modes @ self._coef


class _BoundedHistory:
    """The last ``n0`` samples (newest first, as _History) plus the exponential tail of the rest."""

    def __init__(self, channels: int, n0: int, tail: _ExponentialTail):
        self._buf = np.zeros((channels, 2 * n0))
        self._n0 = n0
        self._head = 2 * n0  # valid slice [_head, _head + count)
        self.count = 0
        self.tail = tail

    def push(self, x: np.ndarray) -> None:
        n0 = self._n0
        if self.count == n0:
            oldest = self._head + n0 - 1  # the oldest leaves the window (a view: it is read at once)
            self.tail.push(self._buf[:, oldest : oldest + 1])
        else:
            self.count += 1
        if self._head == 0:  # move the newest n0 - 1 samples to the end, keep writing in front
            self._buf[:, n0 + 1 :] = self._buf[:, : n0 - 1]
            self._head = n0 + 1
        self._head -= 1
        self._buf[:, self._head] = x

    def newest_first(self) -> np.ndarray:
        return self._buf[:, self._head : self._head + self.count]


def _check_memory(memory: str, window: int | None) -> None:
    if memory not in MEMORIES:
        raise ValueError(f"memory = {memory!r}: must be one of {', '.join(MEMORIES)}")
    if memory == "bounded" and window is not None:
        raise ValueError("memory = 'bounded' keeps the whole past at bounded cost: it takes no window")


class _WeightedSum:
    """``sum_j c_j x_(k-j)`` over a stream: full (growing weights), windowed, or bounded (exact
    window + exponential tail)."""

    def __init__(self, channels: int, window: int | None, memory: str, weights, tail):
        _check_memory(memory, window)
        self._weights = weights  # n -> the first n weights
        self._bounded = memory == "bounded" and tail is not None
        if self._bounded:
            s, beta = tail()
            self._history = _BoundedHistory(channels, LOCAL_SAMPLES, _ExponentialTail(s, beta, LOCAL_SAMPLES, channels))
        else:
            self._history = _History(channels, window)
        self._c = weights(LOCAL_SAMPLES if self._bounded else 1024 if window is None else window)

    def amend_newest(self, delta: np.ndarray) -> None:
        """Add ``delta`` to the newest sample held (it is always in the exact part of the memory)."""
        self._history.newest_first()[:, 0] += delta

    def push(self, x: np.ndarray) -> np.ndarray:
        """Push the newest sample; return the weighted sum over the whole past (shape (channels,))."""
        self._history.push(x)
        hist = self._history.newest_first()
        n = hist.shape[1]
        if self._bounded:
            weights = self._c if n == LOCAL_SAMPLES else self._c[:n]
            return hist @ weights + self._history.tail.value()
        self._c = _grow(self._c, n, self._weights)
        return hist @ self._c[:n]


def _grow(weights: np.ndarray, needed: int, extend) -> np.ndarray:
    if weights.shape[0] >= needed:
        return weights
    return extend(max(needed, 2 * weights.shape[0]))


class GrunwaldLetnikov:
    """Riemann-Liouville D^q by Grunwald-Letnikov: ``h^-q sum_k w_k f(t - k h)``.

    Weights by the recursion ``w_0 = 1, w_k = w_(k-1) (1 - (q + 1) / k)``. ``q = 0`` is the
    identity exactly; ``q = 1`` the backward difference; ``q < 0`` a fractional integral.
    """

    def __init__(self, q: float, h: float, channels: int = 1, window: int | None = None, memory: str = "full"):
        if h <= 0:
            raise ValueError(f"step h = {h} must be > 0")
        self.q, self.h = q, h
        self._scale = h ** (-q)
        # q = 0: weights 1, 0, 0, ...: nothing to approximate
        self._sum = _WeightedSum(channels, window, memory, self._weights, None if q == 0.0 else lambda: gl_tail(q))

    def _weights(self, n: int) -> np.ndarray:
        k = np.arange(1, n, dtype=float)
        return np.concatenate([[1.0], np.cumprod(1.0 - (self.q + 1.0) / k)])

    def step(self, x: np.ndarray | float) -> np.ndarray:
        """Push the sample at the current instant; return D^q at that instant (shape (channels,))."""
        return self._scale * self._sum.push(x)

    def amend_newest(self, delta: np.ndarray) -> None:
        """Correct the newest sample by ``delta`` (anti-windup back-calculation: the sample becomes
        what was really applied); the next step's value uses the corrected history."""
        self._sum.amend_newest(np.asarray(delta, dtype=float))


class CaputoL1:
    """Caputo D^a, 0 < a <= 1, by the L1 scheme.

    ``D^a f(t_k) = h^-a / Gamma(2 - a) sum_{j=0}^{k-1} b_j (f_{k-j} - f_{k-j-1})`` with
    ``b_j = (j + 1)^(1-a) - j^(1-a)``. ``a = 1`` gives the backward difference.
    The first call (t = 0) returns 0: a Caputo derivative ignores the starting value.
    """

    def __init__(self, a: float, h: float, channels: int = 1, window: int | None = None, memory: str = "full"):
        if not 0.0 < a <= 1.0:
            raise ValueError(f"Caputo L1 order a = {a} must be in (0, 1]")
        if h <= 0:
            raise ValueError(f"step h = {h} must be > 0")
        self.a, self.h = a, h
        self._scale = h ** (-a) / math.gamma(2.0 - a)
        # the sum runs over differences f_m - f_(m-1); a = 1 (the backward difference) has no tail
        self._sum = _WeightedSum(channels, window, memory, self._weights, None if a == 1.0 else lambda: l1_tail(a))
        self._last: np.ndarray | None = None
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
        x = np.array(x, dtype=float)  # a copy, kept as the previous sample
        if self._last is None:
            self._last = x
            return self._zero.copy()
        diff = x - self._last
        self._last = x
        return self._scale * self._sum.push(diff)
