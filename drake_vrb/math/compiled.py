"""Compiled kernels (numba) for the hot loops, with the pure-numpy paths kept beside them.

At swarm sizes the per-step cost of the plant, the controller and the composer is numpy's: a
few hundred array operations per step, each a pass over N-long rows in memory (and ~1 us of
call overhead). A numba kernel does one pass over the quads with every intermediate in
registers. Each kernel has a numpy twin (the reference implementation, also used for AutoDiffXd
/ symbolic scalars and for vehicles a kernel does not cover), and the tests compare the two.

Selection: the environment variable ``DRAKE_VRB_KERNELS`` (``numba``, the default, or ``numpy``)
read at import, or at run time the module flag ``compiled.ENABLED`` (e.g.
``compiled.ENABLED = False`` before running a simulation, or :func:`use_kernels` as a context
manager). Each kernel is compiled for one explicit signature when its module is imported and
cached on disk (``cache=True``, in ``__pycache__`` next to the module), so only the first
import ever compiles (a few seconds); later processes load the machine code. Inputs are typed
read-only, so both Drake's read-only state views and ordinary (writable) arrays are accepted
by the one compiled version.
"""

import contextlib
import os

import numba
from numba import types

MODES = ("numba", "numpy")
_mode = os.environ.get("DRAKE_VRB_KERNELS", "numba").strip().lower() or "numba"
if _mode not in MODES:
    raise ValueError(f"DRAKE_VRB_KERNELS: expected one of {MODES}, got {_mode!r}")

ENABLED = _mode == "numba"
"""True: the systems run the numba kernels; False: the pure-numpy paths."""


# Argument types of the kernel signatures: C-contiguous float64 arrays, read-only inputs.
F8 = types.float64
IN1, IN2, IN3 = (types.Array(F8, d, "C", readonly=True) for d in (1, 2, 3))
OUT1, OUT2, OUT3 = (types.Array(F8, d, "C") for d in (1, 2, 3))
OUT_BOOL1 = types.Array(types.boolean, 1, "C")
IN2_STRIDED = types.Array(F8, 2, "A", readonly=True)  # e.g. the position columns of (N, 12) states
INDEX1, INDEX2 = (types.Array(types.int64, d, "C", readonly=True) for d in (1, 2))
OUT_INDEX2 = types.Array(types.int64, 2, "C")


def kernel(signature=None):
    """Decorator: compile with numba (nopython, cached on disk, no fast-math: IEEE results as
    numpy's, up to the order of additions) for ``signature`` (compiled at import), or lazily for
    the argument types of each call (helpers called by other kernels)."""
    def decorate(function):
        if signature is None:
            return numba.njit(cache=True, nogil=True)(function)
        return numba.njit([signature], cache=True, nogil=True)(function)
    return decorate


@contextlib.contextmanager
def use_kernels(enabled):
    """Context manager: run the enclosed code with the kernels on (True) or off (False)."""
    global ENABLED
    previous = ENABLED
    ENABLED = bool(enabled)
    try:
        yield
    finally:
        ENABLED = previous
