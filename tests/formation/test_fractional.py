"""Streaming fractional operators against closed forms, their convergence order and their memory."""

from __future__ import annotations

import math

import numpy as np
import pytest

from formation.fractional import CaputoL1, GrunwaldLetnikov

A = 0.78  # the paper's Caputo order
Q = 1.0 - A  # the RL order the consistent law uses


def run(op, values) -> np.ndarray:
    """Feed samples one by one; return the outputs stacked (samples, channels)."""
    return np.array([op.step(v) for v in values])


def grid(h: float, T: float) -> np.ndarray:
    return np.arange(int(round(T / h)) + 1) * h


def rl_power(k: float, q: float, t: np.ndarray) -> np.ndarray:
    """Riemann-Liouville (and Caputo, for k >= 1) D^q t^k = Gamma(k+1)/Gamma(k+1-q) t^(k-q)."""
    return math.gamma(k + 1) / math.gamma(k + 1 - q) * t ** (k - q)


def gl_direct(q: float, h: float, f: np.ndarray, window: int | None = None) -> float:
    """GL sum at the last sample, weights by the recursion, computed from scratch."""
    n = f.shape[0] if window is None else min(window, f.shape[0])
    w = np.empty(n)
    w[0] = 1.0
    for k in range(1, n):
        w[k] = w[k - 1] * (1.0 - (q + 1.0) / k)
    return h ** (-q) * float(np.dot(w, f[::-1][:n]))


def l1_direct(a: float, h: float, f: np.ndarray, window: int | None = None) -> float:
    """L1 Caputo sum at the last sample, from scratch (window counts differences)."""
    diffs = np.diff(f)[::-1]  # newest first
    n = diffs.shape[0] if window is None else min(window, diffs.shape[0])
    j = np.arange(n, dtype=float)
    b = (j + 1) ** (1 - a) - j ** (1 - a)
    return h ** (-a) / math.gamma(2 - a) * float(np.dot(b, diffs[:n]))


def observed_order(errors: list[float]) -> list[float]:
    """log2 of successive error ratios for steps halving each time."""
    return [math.log2(errors[k] / errors[k + 1]) for k in range(len(errors) - 1)]


# ---------------------------------------------------------------- Caputo L1, a = 0.78


def test_caputo_of_t_matches_closed_form_at_every_sample():
    # L1 interpolates linearly, so it is exact on f = t (up to rounding) at every h
    for h in (1e-2, 1e-3):
        t = grid(h, 1.0)
        out = run(CaputoL1(A, h), t)[:, 0]
        exact = t ** (1 - A) / math.gamma(2 - A)
        np.testing.assert_allclose(out, exact, rtol=0, atol=1e-12)


def test_caputo_of_t_squared_converges_at_order_two_minus_a():
    T = 1.0
    exact = 2 * T ** (2 - A) / math.gamma(3 - A)
    errors = []
    for h in (1e-2, 5e-3, 2.5e-3, 1.25e-3):
        out = run(CaputoL1(A, h), grid(h, T) ** 2)
        errors.append(abs(out[-1, 0] - exact))
    assert errors[-1] < 3e-4
    for p in observed_order(errors):
        assert 2 - A - 0.1 < p < 2 - A + 0.1, (errors, p)


def test_caputo_of_t_squared_whole_trajectory():
    h = 1e-3
    t = grid(h, 2.0)
    out = run(CaputoL1(A, h), t**2)[:, 0]
    exact = 2 * t ** (2 - A) / math.gamma(3 - A)
    assert np.max(np.abs(out - exact)) < 5e-4


def test_caputo_of_constant_is_zero_exactly():
    # also past the initial buffer capacity (4096) to exercise regrowth
    out = run(CaputoL1(A, 1e-3), np.full(5000, 3.7))
    assert np.array_equal(out, np.zeros_like(out))


def test_caputo_ignores_starting_value():
    h = 1e-3
    t = grid(h, 0.5)
    a = run(CaputoL1(A, h), t**2)
    b = run(CaputoL1(A, h), t**2 + 5.0)
    np.testing.assert_allclose(a, b, rtol=0, atol=1e-9)


def test_caputo_order_one_is_backward_difference():
    rng = np.random.default_rng(0)
    h = 0.01
    x = rng.normal(size=300)
    out = run(CaputoL1(1.0, h), x)[:, 0]
    assert out[0] == 0.0
    np.testing.assert_allclose(out[1:], np.diff(x) / h, rtol=1e-12, atol=1e-12)


def test_caputo_long_full_memory_matches_direct_sum():
    rng = np.random.default_rng(1)
    h = 1e-3
    x = np.cumsum(rng.normal(size=6000)) * 1e-2
    op = CaputoL1(A, h)
    outs = run(op, x)[:, 0]
    for k in (10, 4095, 4097, 5999):
        assert outs[k] == pytest.approx(l1_direct(A, h, x[: k + 1]), rel=1e-10, abs=1e-12)


@pytest.mark.parametrize("a", [0.0, -0.1, 1.5])
def test_caputo_rejects_order_outside_zero_one(a):
    with pytest.raises(ValueError):
        CaputoL1(a, 1e-3)


def test_operators_reject_non_positive_step():
    with pytest.raises(ValueError):
        CaputoL1(A, 0.0)
    with pytest.raises(ValueError):
        GrunwaldLetnikov(Q, -1e-3)


# ---------------------------------------------------------------- Grunwald-Letnikov (RL)


@pytest.mark.parametrize("k", [1, 2])
def test_gl_rl_derivative_of_powers_converges_at_first_order(k):
    T = 1.0
    exact = rl_power(k, Q, np.array(T))
    errors = []
    for h in (1e-2, 5e-3, 2.5e-3, 1.25e-3):
        out = run(GrunwaldLetnikov(Q, h), grid(h, T) ** k)
        errors.append(abs(out[-1, 0] - exact))
    assert errors[-1] < 5e-4
    for p in observed_order(errors):
        assert 0.9 < p < 1.1, (errors, p)


@pytest.mark.parametrize("k", [1, 2])
def test_gl_fractional_integral_converges(k):
    q = -0.5  # I^0.5
    T = 1.0
    exact = rl_power(k, q, np.array(T))
    errors = []
    for h in (1e-2, 5e-3, 2.5e-3):
        out = run(GrunwaldLetnikov(q, h), grid(h, T) ** k)
        errors.append(abs(out[-1, 0] - exact))
    assert errors[-1] < 2e-3
    for p in observed_order(errors):
        assert 0.85 < p < 1.15, (errors, p)


def test_gl_rl_derivative_of_constant_is_not_zero():
    # Riemann-Liouville (unlike Caputo): D^q 1 = t^-q / Gamma(1 - q)
    h = 1e-3
    t = grid(h, 1.0)
    out = run(GrunwaldLetnikov(Q, h), np.ones_like(t))[:, 0]
    exact = t[-1] ** (-Q) / math.gamma(1 - Q)
    assert out[-1] == pytest.approx(exact, rel=2e-3)


def test_gl_order_zero_is_identity_exactly():
    rng = np.random.default_rng(2)
    x = rng.normal(size=2000)
    out = run(GrunwaldLetnikov(0.0, 1e-3), x)[:, 0]
    assert np.array_equal(out, x)


def test_gl_order_one_is_backward_difference():
    rng = np.random.default_rng(3)
    h = 0.01
    x = rng.normal(size=300)
    out = run(GrunwaldLetnikov(1.0, h), x)[:, 0]
    assert out[0] == pytest.approx(x[0] / h)
    np.testing.assert_allclose(out[1:], np.diff(x) / h, rtol=1e-12, atol=1e-10)


def test_gl_long_full_memory_matches_direct_sum():
    rng = np.random.default_rng(4)
    h = 1e-3
    x = rng.normal(size=6000)
    outs = run(GrunwaldLetnikov(Q, h), x)[:, 0]
    for k in (0, 1023, 1024, 4097, 5999):
        assert outs[k] == pytest.approx(gl_direct(Q, h, x[: k + 1]), rel=1e-10, abs=1e-10)


# ---------------------------------------------------------------- memory windows


@pytest.mark.parametrize("kind", ["caputo", "gl"])
def test_window_equals_full_memory_until_full_then_differs(kind):
    n = 50
    h = 1e-2
    x = np.sin(grid(h, 3.0)) + 0.5  # 301 samples
    make = (lambda w: CaputoL1(A, h, window=w)) if kind == "caputo" else (lambda w: GrunwaldLetnikov(Q, h, window=w))
    full = run(make(None), x)[:, 0]
    win = run(make(n), x)[:, 0]
    np.testing.assert_allclose(win[: n - 1], full[: n - 1], rtol=1e-13, atol=1e-13)
    assert np.all(np.abs(win[2 * n :] - full[2 * n :]) > 1e-6)


def test_gl_window_is_the_truncated_sum_past_buffer_capacity():
    rng = np.random.default_rng(5)
    h, n = 1e-3, 100
    x = rng.normal(size=9000)  # > window + 4096: the windowed buffer is recycled twice
    outs = run(GrunwaldLetnikov(Q, h, window=n), x)[:, 0]
    for k in (n - 1, n, 4195, 4196, 4197, 8999):
        assert outs[k] == pytest.approx(gl_direct(Q, h, x[: k + 1], window=n), rel=1e-10, abs=1e-10)


def test_caputo_window_is_the_truncated_sum_past_buffer_capacity():
    rng = np.random.default_rng(6)
    h, n = 1e-3, 100
    x = np.cumsum(rng.normal(size=9000)) * 1e-2
    outs = run(CaputoL1(A, h, window=n), x)[:, 0]
    for k in (n, n + 1, 4196, 4197, 4198, 8999):
        assert outs[k] == pytest.approx(l1_direct(A, h, x[: k + 1], window=n), rel=1e-10, abs=1e-12)


# ---------------------------------------------------------------- vector channels


@pytest.mark.parametrize("kind", ["caputo", "gl"])
def test_two_channels_behave_like_two_scalar_operators(kind):
    h = 1e-3
    t = grid(h, 5.0)  # 5001 samples: past the first buffer regrowth
    x = np.stack([t**2, np.cos(3 * t)], axis=1)
    if kind == "caputo":
        make = lambda c: CaputoL1(A, h, channels=c)  # noqa: E731
    else:
        make = lambda c: GrunwaldLetnikov(Q, h, channels=c)  # noqa: E731
    both = run(make(2), x)
    assert both.shape == (t.shape[0], 2)
    for c in range(2):
        single = run(make(1), x[:, c])[:, 0]
        np.testing.assert_allclose(both[:, c], single, rtol=1e-12, atol=1e-12)
    assert not np.allclose(both[:, 0], both[:, 1])


# ---------------------------------------------------------------- bounded memory (exponential tail)

from formation import fractional  # noqa: E402


def exact_l1_weights(a: float, j: np.ndarray) -> np.ndarray:
    return (j + 1.0) ** (1.0 - a) - j ** (1.0 - a)


def exact_gl_weights(q: float, n: int) -> np.ndarray:
    k = np.arange(1, n, dtype=float)
    return np.concatenate([[1.0], np.cumprod(1.0 - (q + 1.0) / k)])


@pytest.mark.parametrize("a", [0.78, 0.5, 0.2, 0.95])
def test_l1_tail_weights_within_the_stated_tolerance_up_to_the_stated_length(a):
    s, beta = fractional.l1_tail(a)
    j = np.unique(np.logspace(math.log10(fractional.LOCAL_SAMPLES), 7, 300).astype(np.int64)).astype(float)
    approx = (beta[None, :] * np.exp(-np.outer(j, s))).sum(axis=1)
    assert np.abs(approx / exact_l1_weights(a, j) - 1.0).max() < fractional.TAIL_WEIGHT_RTOL


@pytest.mark.parametrize("q", [0.22, 0.5, -0.3, 0.8])
def test_gl_tail_weights_within_the_stated_tolerance_up_to_the_stated_length(q):
    s, beta = fractional.gl_tail(q)
    n = fractional.TAIL_MAX_SAMPLES + 1
    exact = exact_gl_weights(q, n)
    k = np.unique(np.logspace(math.log10(fractional.LOCAL_SAMPLES), 7, 300).astype(np.int64))
    approx = (beta[None, :] * np.exp(-np.outer(k.astype(float), s))).sum(axis=1)
    assert np.abs(approx / exact[k] - 1.0).max() < fractional.TAIL_WEIGHT_RTOL


@pytest.mark.parametrize(
    "make", [lambda m: CaputoL1(A, 1e-3, 2, memory=m), lambda m: GrunwaldLetnikov(Q, 1e-3, 2, memory=m)]
)
def test_bounded_memory_equals_full_memory_within_the_bound(make):
    rng = np.random.default_rng(7)
    n = 12_000
    t = np.arange(n)[:, None] * 1e-3
    x = np.cumsum(rng.normal(size=(n, 2)), axis=0) * 0.01 + np.sin(t * np.array([1.0, 3.0]))
    full, bounded = make("full"), make("bounded")
    y_full = run(full, x)
    y_bounded = run(bounded, x)
    # identical while the whole past fits in the exact window
    assert np.array_equal(y_full[: fractional.LOCAL_SAMPLES], y_bounded[: fractional.LOCAL_SAMPLES])
    scale = np.abs(y_full).max()
    assert np.abs(y_full - y_bounded).max() <= 10 * fractional.TAIL_WEIGHT_RTOL * scale
    assert not np.array_equal(y_full, y_bounded)  # the tail really is approximated, not kept


def test_bounded_memory_keeps_constant_storage():
    op = CaputoL1(A, 1e-3, 2, memory="bounded")
    for v in np.linspace(0.0, 1.0, 5_000):
        op.step(np.array([v, -v]))
    sizes = {arr.size for arr in vars(op._sum._history).values() if isinstance(arr, np.ndarray)}
    assert max(sizes) <= 4 * fractional.LOCAL_SAMPLES


def test_bad_memory_choices_are_refused_with_the_reason():
    with pytest.raises(ValueError, match="memory = 'short'"):
        CaputoL1(A, 1e-3, memory="short")
    with pytest.raises(ValueError, match="takes no window"):
        GrunwaldLetnikov(Q, 1e-3, window=100, memory="bounded")


@pytest.mark.parametrize("memory", ["full", "bounded"])
def test_amending_the_newest_sample_equals_having_pushed_the_corrected_one(memory):
    rng = np.random.default_rng(5)
    x = rng.normal(size=(300, 2))
    delta = np.array([0.3, -0.2])
    amended, direct = GrunwaldLetnikov(Q, 1e-3, 2, memory=memory), GrunwaldLetnikov(Q, 1e-3, 2, memory=memory)
    for k, v in enumerate(x):
        amended.step(v)
        direct.step(v + delta if k == 150 else v)
        if k == 150:
            amended.amend_newest(delta)
    assert np.allclose(amended.step(x[0]), direct.step(x[0]), rtol=1e-12, atol=1e-12)
