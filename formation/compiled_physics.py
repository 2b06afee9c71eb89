"""The robots' RK4 physics compiled with Numba (the optional ``fast`` extra), bit-identical to Python's.

:func:`rk4_block` is :func:`formation.robot.rk4_steps_scalar` for every robot of a plant in one
call: the same floating-point operations in the same order, on IEEE doubles, with the same libm
``cos`` and ``sin`` (Numba is used without ``fastmath``, so nothing is reordered or contracted into
fused multiply-adds). The results are the same bits; ``tests/formation/test_compiled_physics.py``
checks that on random states and on whole runs.

Why it exists: in an in-process run of the paper team at 100 Hz control and 1 kHz physics, the
physics is about half of the CPU time (60 000 RK4 steps of 6 robots on Python floats, ~2 us each).
Compiled, a 10-step tick of 6 robots costs ~10 us instead of ~150 us, and a run ~40 % less, which
is what batch work needs (``formation tune`` does thousands of runs). A single run does not gain:
importing Numba and loading the cached machine code costs ~0.6 s per process, so the compiled
physics is used only where it is switched on (:func:`enable`): the tuner's, the sweep's and
``reproduce``'s worker processes, and any process started with ``FORMATION_COMPILED_PHYSICS=1``.
Without Numba installed, everything runs on the Python physics with the same results.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable

_ENV = "FORMATION_COMPILED_PHYSICS"
_kernel: Callable | None = None
_enabled = os.environ.get(_ENV, "") == "1"


def available() -> bool:
    """Numba can be imported here (the ``fast`` extra is installed)."""
    try:
        import numba  # noqa: F401
    except ImportError:
        return False
    return True


def enable(on: bool = True) -> bool:
    """Use the compiled physics in plants created from now on in this process, if Numba is installed.

    Returns whether it is in use. Idempotent; the first call that switches it on compiles (or loads
    from Numba's cache) the kernel.
    """
    global _enabled
    _enabled = bool(on) and available()
    if _enabled:
        kernel()
    return _enabled


def enabled() -> bool:
    """The compiled physics is switched on (by :func:`enable` or ``FORMATION_COMPILED_PHYSICS=1``) and usable."""
    return _enabled and available()


def kernel() -> Callable:
    """:func:`rk4_block`, compiled on the first call (Numba's on-disk cache makes later processes quick)."""
    global _kernel
    if _kernel is None:
        import numba

        _kernel = numba.njit(cache=True, nogil=True)(rk4_block)
    return _kernel


def rk4_block(states, taus, block, pos, n, params, h) -> None:  # pragma: no cover - run compiled
    """``n`` RK4 steps of ``h`` s for every robot row, torques held, in place on ``states``.

    ``states``: (robots, 5) of x, y (m), theta (rad), v (m/s), omega (rad/s); ``taus``: (robots, 2)
    wheel torques (N m, index 0 the right wheel); ``block``: (steps, robots, 3) disturbances, rows
    ``pos .. pos + n - 1`` used; ``params``: (robots, 5) of :func:`formation.robot.scalar_params`.
    Written exactly as :func:`formation.robot.rk4_steps_scalar` (keep the two the same, operation by
    operation: the bit-identity test fails otherwise).
    """
    for k in range(states.shape[0]):
        x, y, th, v, w = states[k, 0], states[k, 1], states[k, 2], states[k, 3], states[k, 4]
        d, r, big_r, m, yaw = params[k, 0], params[k, 1], params[k, 2], params[k, 3], params[k, 4]
        push = (taus[k, 0] + taus[k, 1]) / r
        turn = big_r * (taus[k, 0] - taus[k, 1]) / r
        half = 0.5 * h
        sixth = h / 6.0
        for j in range(pos, pos + n):
            dx, dy, dz = block[j, k, 0], block[j, k, 1], block[j, k, 2]
            c, s = math.cos(th), math.sin(th)
            a0 = c * v - d * s * w
            a1 = s * v + d * c * w
            a3 = (push - (c * dx + s * dy)) / m
            a4 = (turn - (d * (c * dy - s * dx) + dz)) / yaw
            th2, v2, w2 = th + half * w, v + half * a3, w + half * a4
            c, s = math.cos(th2), math.sin(th2)
            b0 = c * v2 - d * s * w2
            b1 = s * v2 + d * c * w2
            b3 = (push - (c * dx + s * dy)) / m
            b4 = (turn - (d * (c * dy - s * dx) + dz)) / yaw
            th3, v3, w3 = th + half * w2, v + half * b3, w + half * b4
            c, s = math.cos(th3), math.sin(th3)
            c0 = c * v3 - d * s * w3
            c1 = s * v3 + d * c * w3
            c3 = (push - (c * dx + s * dy)) / m
            c4 = (turn - (d * (c * dy - s * dx) + dz)) / yaw
            th4, v4, w4 = th + h * w3, v + h * c3, w + h * c4
            c, s = math.cos(th4), math.sin(th4)
            d0 = c * v4 - d * s * w4
            d1 = s * v4 + d * c * w4
            d3 = (push - (c * dx + s * dy)) / m
            d4 = (turn - (d * (c * dy - s * dx) + dz)) / yaw
            x = x + sixth * (a0 + 2.0 * (b0 + c0) + d0)
            y = y + sixth * (a1 + 2.0 * (b1 + c1) + d1)
            th = th + sixth * (w + 2.0 * (w2 + w3) + w4)
            v = v + sixth * (a3 + 2.0 * (b3 + c3) + d3)
            w = w + sixth * (a4 + 2.0 * (b4 + c4) + d4)
        states[k, 0], states[k, 1], states[k, 2], states[k, 3], states[k, 4] = x, y, th, v, w
