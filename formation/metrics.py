"""Formation error E(t) (eq. 37) and the indices of Table 1, in two conventions.

- "integral": the paper's definitions read as integrals, ISE = int E^2 dt etc. (rectangle rule
  over the samples, t_k = k dt).
- "paper": what Table 1 actually prints. RMSE = sqrt(ISE / N) reproduces the three printed RMSE
  values with N = 15 000, so the printed ISE, ITSE, ITAE and IAE are sums over 1 ms samples of a
  15 s run: the integral divided by 1 ms. This convention is independent of the rate E was
  sampled at (a 100 Hz run is converted to 1 ms units).
RMSE is the same in both: sqrt(integral of E^2 / T).
"""

from __future__ import annotations

import math

import numpy as np

PAPER_SAMPLE_S = 1e-3  # Table 1 sums over samples 1 ms apart
INDICES = ("RMSE", "ISE", "ITSE", "ITAE", "IAE")  # Table 1's indices, in its order

# Table 1 of the paper, for side-by-side output.
PAPER_TABLE1 = {
    "soca": {"RMSE": 0.3845, "ISE": 2217.5, "ITSE": 1676.9, "ITAE": 6316.4, "IAE": 2767.7},
    "dsmc": {"RMSE": 0.3724, "ISE": 2080.1, "ITSE": 1612.0, "ITAE": 5891.9, "IAE": 2683.1},
    "adfoftsmc": {"RMSE": 0.2803, "ISE": 1178.3, "ITSE": 399.6, "ITAE": 1269.0, "IAE": 1268.2},
}


def total_error(errors: np.ndarray) -> np.ndarray:
    """E(t) = sum_i |e_xi| + |e_yi| (m). ``errors``: (samples, followers, 2) -> (samples,)."""
    return np.abs(errors).sum(axis=(-1, -2))


def indices(E: np.ndarray, dt: float, t: np.ndarray | None = None) -> dict[str, dict[str, float]]:
    """RMSE, ISE, ITSE, ITAE, IAE of E sampled every ``dt`` s, both conventions.

    ``t`` (s) are the sample instants when some are missing (a wall-clock monitor that lost an
    instant); by default t_k = k dt. Each present sample stands for ``dt`` of the integral.
    """
    E = np.asarray(E, dtype=float)
    t = np.arange(E.shape[0]) * dt if t is None else np.asarray(t, dtype=float)
    integral = {
        "ISE": float(np.sum(E**2) * dt),
        "ITSE": float(np.sum(t * E**2) * dt),
        "ITAE": float(np.sum(t * np.abs(E)) * dt),
        "IAE": float(np.sum(np.abs(E)) * dt),
    }
    duration = E.shape[0] * dt
    rmse = math.sqrt(integral["ISE"] / duration) if duration > 0 else float("nan")
    paper = {k: v / PAPER_SAMPLE_S for k, v in integral.items()}
    return {"paper": {"RMSE": rmse, **paper}, "integral": {"RMSE": rmse, **integral}}


def settling_time(E: np.ndarray, dt: float, band: float, t: np.ndarray | None = None) -> float | None:
    """First time (s) after which E stays at or below ``band`` (m); None if it never settles.

    ``t``: the sample instants (default k dt), as in :func:`indices`.
    """
    above = np.nonzero(np.asarray(E) > band)[0]
    if above.size == 0:
        return 0.0
    last = int(above[-1])
    if last == len(E) - 1:
        return None
    return float(t[last + 1]) if t is not None else (last + 1) * dt


def total_variation(u: np.ndarray) -> float:
    """Sum over samples of |u_k - u_(k-1)|, all channels (m/s^2): a measure of chattering."""
    u = np.asarray(u)
    if u.shape[0] < 2:
        return 0.0
    return float(np.abs(np.diff(u, axis=0)).sum())
