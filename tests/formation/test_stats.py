"""Summary statistics of diagnostics: percentiles, and the newest values a live report summarises."""

from __future__ import annotations

from collections import deque

from formation.stats import LIVE_WINDOW, newest, percentile


def test_percentile_of_nothing_is_none_and_of_values_numpy_s():
    assert percentile([], 99) is None
    assert percentile(deque([1.0, 2.0, 3.0, 4.0]), 50) == 2.5


def test_a_live_report_summarises_the_newest_values_only():
    # a late spike long ago no longer shows in the live figures, the final report still has it
    values = deque([500.0] + [1.0] * (2 * LIVE_WINDOW), maxlen=200_000)
    assert max(newest(values, LIVE_WINDOW)) == 1.0 and len(newest(values, LIVE_WINDOW)) == LIVE_WINDOW
    assert max(newest(values, None)) == 500.0
    assert list(newest(deque([1.0, 2.0]), LIVE_WINDOW)) == [1.0, 2.0]
    assert sorted(newest(deque(range(10)), 3)) == [7, 8, 9]
