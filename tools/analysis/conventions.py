"""Index conventions, labelled: every printed ISE says whether it is the paper's sum or an integral.

metrics.json holds the indices of E(t) in two conventions (see :mod:`formation.metrics`):

- ``paper``: what the paper's Table 1 prints. ISE, ITSE, ITAE and IAE are sums over 1 ms samples
  (the integral divided by 1 ms), whatever rate E(t) was sampled at: a 100 Hz run is converted.
- ``integral``: the same definitions read as integrals over time (rectangle rule at the run's
  own sample rate), in m^2 s (ISE), m^2 s^2 (ITSE), m s^2 (ITAE), m s (IAE).

RMSE (m) is the same in both. Use :func:`convention_note` under a table and
:func:`format_indices` on the console.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from formation.metrics import PAPER_SAMPLE_S

INDEX_NAMES = ("RMSE", "ISE", "ITSE", "ITAE", "IAE")
CONVENTIONS = ("paper", "integral")
INTEGRAL_UNITS = {"RMSE": "m", "ISE": "m^2 s", "ITSE": "m^2 s^2", "ITAE": "m s^2", "IAE": "m s"}


def rate_text(sample_period_s: float | None) -> str:
    """'E sampled at 100 Hz' (or 'E's sample rate unknown')."""
    if not sample_period_s:
        return "E's sample rate unknown"
    hz = 1.0 / sample_period_s
    return f"E sampled at {hz:.0f} Hz" if abs(hz - round(hz)) < 1e-6 else f"E sampled every {sample_period_s:g} s"


def convention_note(convention: str, sample_period_s: float | None) -> str:
    """One sentence naming the convention and the rate, e.g. for under a table."""
    rate = rate_text(sample_period_s)
    if convention == "paper":
        ms = PAPER_SAMPLE_S * 1e3
        native = sample_period_s is not None and abs(sample_period_s - PAPER_SAMPLE_S) < 1e-12
        how = "" if native else f"; converted: integral / {ms:g} ms"
        return (
            f"paper convention: ISE, ITSE, ITAE, IAE are sums over {ms:g} ms samples as in the paper's "
            f"Table 1 ({rate}{how}); RMSE (m) = sqrt(integral of E^2 / T)"
        )
    if convention == "integral":
        units = ", ".join(f"{k} {INTEGRAL_UNITS[k]}" for k in INDEX_NAMES[1:])
        return f"integral convention: integrals over time, rectangle rule ({rate}); {units}; RMSE in m"
    raise ValueError(f"unknown index convention {convention!r} (known: {', '.join(CONVENTIONS)})")


def short_label(convention: str, sample_period_s: float | None) -> str:
    """A few words for a console line: '[paper: sums over 1 ms samples, E at 100 Hz]'."""
    hz = f"E at {1.0 / sample_period_s:.0f} Hz" if sample_period_s else "rate unknown"
    if convention == "paper":
        return f"[paper convention: sums over {PAPER_SAMPLE_S * 1e3:g} ms samples; {hz}]"
    return f"[integrals over time; {hz}]"


def format_indices(
    indices: Mapping[str, Any], convention: str = "paper", sample_period_s: float | None = None, extra: str = ""
) -> str:
    """'RMSE 0.6032 m  ISE 1819.5  ITSE ...  [paper convention: ...]'. ``indices``: metrics['indices']
    (both conventions) or one convention's dict."""
    idx = indices.get(convention, indices)
    cells = []
    for k in INDEX_NAMES:
        v = idx.get(k)
        if v is None:
            cells.append(f"{k} n/a")
        elif k == "RMSE":
            cells.append(f"RMSE {v:.4f} m")
        else:
            unit = f" {INTEGRAL_UNITS[k]}" if convention == "integral" else ""
            cells.append(f"{k} {v:.5g}{unit}" if convention == "integral" else f"{k} {v:.1f}")
    if extra:
        cells.append(extra)
    return "  ".join(cells) + "  " + short_label(convention, sample_period_s)


def console_line(metrics: Mapping[str, Any], convention: str = "paper") -> str:
    """The end-of-run summary for the console, convention labelled (metrics.json content)."""
    final = metrics.get("final_E")
    tail = f"final E {final:.4f} m" if isinstance(final, (int, float)) else "final E n/a"
    return format_indices(metrics.get("indices", {}), convention, metrics.get("sample_period_s"), extra=tail)
