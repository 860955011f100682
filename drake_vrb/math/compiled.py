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

Threads: a kernel declared with ``parallel_kernel`` is compiled twice from one source, serial
and parallel over its items (numba's ``prange``), and runs the parallel one when it has at least
``min_items`` items and more than one thread is set. Each item (a quad, a pair, a (quad, shape)
entry) is computed by the same operations in either, with nothing summed across items, so the
results do not depend on the number of threads (tests/math/test_compiled.py runs 1 and 2).
Threads: ``DRAKE_VRB_THREADS`` read at import (default: numba's, all cores), or
:func:`set_num_threads` at run time; idle threads wait passively (``OMP_WAIT_POLICY``, unless
set).
"""

import contextlib
import os
import types as types_module

import numba
from numba import types

# Between parallel kernels numba's OpenMP threads would spin, busy, for the rest of the tick:
# twice the CPU for the same wall time, taken from whatever else runs (the suite's other
# workers, a sweep's other runs). Read when numba first starts its threads; a user's own
# setting stands.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

MODES = ("numba", "numpy")
_mode = os.environ.get("DRAKE_VRB_KERNELS", "numba").strip().lower() or "numba"
if _mode not in MODES:
    raise ValueError(f"DRAKE_VRB_KERNELS: expected one of {MODES}, got {_mode!r}")

ENABLED = _mode == "numba"
"""True: the systems run the numba kernels; False: the pure-numpy paths."""


def set_num_threads(count=None):
    """Run the parallel kernels on ``count`` threads (1 .. the cores numba was started with;
    None: all of them)."""
    count = numba.config.NUMBA_NUM_THREADS if count is None else count
    if not 1 <= int(count) <= numba.config.NUMBA_NUM_THREADS:
        raise ValueError(f"DRAKE_VRB_THREADS: expected 1 to {numba.config.NUMBA_NUM_THREADS} threads, got {count!r}")
    numba.set_num_threads(int(count))


def num_threads():
    """The threads the parallel kernels run on."""
    return numba.get_num_threads()


_threads = os.environ.get("DRAKE_VRB_THREADS", "").strip()
if _threads:
    if not _threads.isdigit():
        raise ValueError(f"DRAKE_VRB_THREADS: expected a whole number of threads, got {_threads!r}")
    set_num_threads(int(_threads))


# Argument types of the kernel signatures: C-contiguous float64 arrays, read-only inputs.
F8 = types.float64
IN1, IN2, IN3 = (types.Array(F8, d, "C", readonly=True) for d in (1, 2, 3))
OUT1, OUT2, OUT3 = (types.Array(F8, d, "C") for d in (1, 2, 3))
OUT_BOOL1 = types.Array(types.boolean, 1, "C")
IN2_STRIDED = types.Array(F8, 2, "A", readonly=True)  # e.g. the position columns of (N, 12) states
INDEX1, INDEX2 = (types.Array(types.int64, d, "C", readonly=True) for d in (1, 2))
OUT_INDEX1 = types.Array(types.int64, 1, "C")
OUT_INDEX2 = types.Array(types.int64, 2, "C")

CHUNK = 64
"""Items per chunk of a parallel kernel that needs scratch arrays (one set per chunk, not per
item; a fixed size, so the chunks do not depend on the number of threads)."""


def kernel(signature=None):
    """Decorator: compile with numba (nopython, cached on disk, no fast-math: IEEE results as
    numpy's, up to the order of additions) for ``signature`` (compiled at import), or lazily for
    the argument types of each call (helpers called by other kernels)."""
    def decorate(function):
        if signature is None:
            return numba.njit(cache=True, nogil=True)(function)
        return numba.njit([signature], cache=True, nogil=True)(function)
    return decorate


class ParallelKernel:
    """A kernel compiled serial and parallel over its items (see the module docstring); called
    as the function itself. The length of argument ``items_arg`` picks the variant. The
    parallel build is compiled (or loaded from the cache) when it is first needed: a process
    that never runs it does not pay for it."""

    def __init__(self, function, signature, min_items, items_arg):
        self.serial = numba.njit([signature], cache=True, nogil=True)(function)
        self._function, self._signature, self._parallel = function, signature, None
        self.min_items = min_items
        self.items_arg = items_arg
        self.__doc__, self.__name__ = function.__doc__, function.__name__

    @property
    def parallel(self):
        if self._parallel is None:
            self._parallel = numba.njit([self._signature], cache=True, nogil=True, parallel=True)(
                _renamed(self._function, "parallel"))
        return self._parallel

    def __call__(self, *args):
        if numba.get_num_threads() > 1 and args[self.items_arg].shape[0] >= self.min_items:
            return self.parallel(*args)
        return self.serial(*args)


def _renamed(function, suffix):
    """``function`` under another qualified name. numba's disk cache is keyed by a function's
    qualified name, line and signature, not by its compile options: the parallel build of the
    same function would load the serial build's machine code (and run on one thread)."""
    copy = types_module.FunctionType(function.__code__, function.__globals__, function.__name__,
                                     function.__defaults__, function.__closure__)
    copy.__qualname__ = f"{function.__qualname__}_{suffix}"
    copy.__doc__, copy.__module__ = function.__doc__, function.__module__
    return copy


def parallel_kernel(signature, min_items=1024, items_arg=0):
    """Decorator: :func:`kernel` for a function whose outer loop is ``numba.prange`` over
    independent items (as many as argument ``items_arg`` is long), compiled serial and parallel
    (:class:`ParallelKernel`); the parallel one runs from ``min_items`` items on (below that,
    waking the threads costs more than it saves)."""
    def decorate(function):
        return ParallelKernel(function, signature, min_items, items_arg)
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
