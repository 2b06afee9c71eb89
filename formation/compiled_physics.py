"""The robots' RK4 physics compiled with Numba (the optional ``fast`` extra), bit-identical to Python's.

:func:`kernel` is :func:`formation.robot.rk4_block`, the plant's scalar physics, compiled: one source
for both, so the same floating-point operations in the same order, on IEEE doubles, with the same
libm ``cos`` and ``sin`` (Numba is used without ``fastmath``, so nothing is reordered or contracted
into fused multiply-adds). The results are the same bits; ``tests/formation/test_compiled_physics.py``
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
    """:func:`formation.robot.rk4_block` compiled, on the first call (Numba's on-disk cache makes later
    processes quick). Its arguments are numpy arrays: states (robots, 5), taus (robots, 2), blocks
    (robots, steps, 3), params (robots, 5)."""
    global _kernel
    if _kernel is None:
        import numba

        from .robot import rk4_block

        _kernel = numba.njit(cache=True, nogil=True)(rk4_block)
    return _kernel
