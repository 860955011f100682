"""Compiled twin of the inter-quad field V3 (see drake_vrb.math.compiled).

:func:`drake_vrb.fields.fields.v3_pair_field` takes a dozen numpy passes over the candidate
pairs and two ``bincount`` scatters; at 5000 quads re-forming, with tens of thousands of
candidates, that is most of the fields' cost. :func:`pair_forces_kernel` does the same
arithmetic in one pass per pair, in the same order, and :func:`gather_kernel` sums each quad's
pair forces in pair order (as ``bincount`` adds them), so the result equals the numpy path's
(tests/fields/test_kernels.py). Both are parallel, over pairs and over quads: nothing is summed
across threads, so the result does not depend on their number.
"""

import math

import numpy as np
from numba import prange, types

from drake_vrb.math.compiled import F8, IN1, IN2, INDEX1, INDEX2, OUT1, OUT2, kernel, parallel_kernel


@kernel()
def _profile(distance, clearance, exponent_scale, floor, scale):
    """``fields.ShiftedGaussian.__call__`` for one distance, step by step as numpy does it."""
    x = max(distance - clearance, 0.0)
    x = math.exp((x * x) * exponent_scale) - floor
    return max(x, 0.0) * scale


@parallel_kernel(types.int64(IN2, INDEX2, IN2, F8, F8, F8, F8, F8, F8, F8, OUT2, OUT1), items_arg=1, min_items=4096)
def pair_forces_kernel(r, pairs, smoothed, planar, zero_beyond, clearance, exponent_scale, floor, scale, has_smoothed,
                       force, active):
    """The force of each candidate pair (i, j) of ``pairs`` ``(M, 2)`` on i: positions ``r``
    ``(N, 3)`` and ``smoothed`` (used when ``has_smoothed``), the profile's constants; writes
    ``force`` ``(M, 3)`` and ``active`` ``(M,)`` (1 where the pair is inside the cut-off, else
    0 and no force), returns the number of active pairs."""
    for m in prange(pairs.shape[0]):
        i, j = pairs[m, 0], pairs[m, 1]
        ox, oy, oz = r[i, 0] - r[j, 0], r[i, 1] - r[j, 1], r[i, 2] - r[j, 2]
        if planar != 0.0:
            oz = 0.0
        gap = math.sqrt(ox * ox + oy * oy + oz * oz)
        reach = gap
        if has_smoothed != 0.0:
            lx, ly = smoothed[i, 0] - smoothed[j, 0], smoothed[i, 1] - smoothed[j, 1]
            lz = smoothed[i, 2] - smoothed[j, 2]
            if planar != 0.0:
                lz = 0.0
            reach = min(gap, math.sqrt(lx * lx + ly * ly + lz * lz))
        if not reach < zero_beyond:
            active[m] = 0.0
            force[m, 0] = force[m, 1] = force[m, 2] = 0.0
            continue
        active[m] = 1.0
        magnitude = _profile(reach, clearance, exponent_scale, floor, scale)
        if gap <= 1e-12:    # coincident: pushed apart along x
            force[m, 0], force[m, 1], force[m, 2] = magnitude, 0.0, 0.0
        else:
            ratio = magnitude / max(gap, 1e-12)
            force[m, 0], force[m, 1], force[m, 2] = ox * ratio, oy * ratio, oz * ratio
    count = 0
    for m in range(pairs.shape[0]):
        count += active[m] != 0.0
    return count


@parallel_kernel(types.void(IN2, IN1, INDEX1, INDEX1, INDEX1, INDEX1, OUT2))
def gather_kernel(force, active, first_of_i, by_i, first_of_j, by_j, out):
    """``out`` ``(N, 3)``: for each quad q, the sum of the active forces of its pairs as i minus
    that of its pairs as j, each in pair order (``bincount``'s order). ``by_i`` lists the pairs
    by i (stably), ``first_of_i`` ``(N + 1,)`` where each quad's run starts; likewise for j."""
    for q in prange(out.shape[0]):
        for d in range(3):
            plus = 0.0
            for k in range(first_of_i[q], first_of_i[q + 1]):
                m = by_i[k]
                if active[m] != 0.0:
                    plus += force[m, d]
            minus = 0.0
            for k in range(first_of_j[q], first_of_j[q + 1]):
                m = by_j[k]
                if active[m] != 0.0:
                    minus += force[m, d]
            out[q, d] = plus - minus


def pair_index(pairs, num_quads):
    """``(first_of_i, by_i, first_of_j, by_j)`` of ``pairs`` ``(M, 2)`` for :func:`gather_kernel`."""
    out = []
    for end in (0, 1):
        by = np.argsort(pairs[:, end], kind="stable").astype(np.int64)
        first = np.zeros(num_quads + 1, np.int64)
        np.cumsum(np.bincount(pairs[:, end], minlength=num_quads), out=first[1:])
        out += [first, by]
    return tuple(out)
