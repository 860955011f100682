"""Neighbour candidates of the safety layer: the pairs of quads whose braking paths can meet,
on a uniform cell grid (compiled; numpy twins in :func:`drake_vrb.safety.certificates.candidate_pairs`
and ``candidate_pairs_of``, which tests/safety/test_kernels.py compares)."""

import math

import numpy as np
from numba import types

from drake_vrb.math.compiled import F8, IN1, IN2, INDEX1, OUT_BOOL1, OUT_INDEX2, kernel


@kernel()
def cell_grid(points, size):
    """A uniform grid of square cells (side >= ``size``) over the two axes of widest spread of
    ``points`` (N, 3), at most 4 N cells: ``(cell of each point, first member of each cell
    (cells + 1), members by cell, (cells along each axis), grid origin, side, the two axes)``."""
    n = points.shape[0]
    spread = np.empty(3)
    for d in range(3):
        spread[d] = points[:, d].max() - points[:, d].min()
    order = np.argsort(-spread)
    axes = np.array([order[0], order[1]])
    low = np.array([points[:, axes[0]].min(), points[:, axes[1]].min()])
    size = max(size, math.sqrt(spread[axes[0]] * spread[axes[1]] / (4.0 * n)), 1e-9)
    shape = np.array([int(spread[axes[0]] / size) + 1, int(spread[axes[1]] / size) + 1])
    while shape[0] * shape[1] > 4 * n + 4:
        size *= 1.5
        shape[0], shape[1] = int(spread[axes[0]] / size) + 1, int(spread[axes[1]] / size) + 1
    cells = np.empty(n, np.int64)
    first = np.zeros(shape[0] * shape[1] + 1, np.int64)
    for i in range(n):
        cells[i] = (cell_of(points[i, axes[0]] - low[0], size, shape[0]) * shape[1]
                    + cell_of(points[i, axes[1]] - low[1], size, shape[1]))
        first[cells[i] + 1] += 1
    for k in range(shape[0] * shape[1]):
        first[k + 1] += first[k]
    members = np.empty(n, np.int64)
    fill = first[:-1].copy()
    for i in range(n):
        members[fill[cells[i]]] = i
        fill[cells[i]] += 1
    return cells, first, members, shape, low, size, axes


@kernel()
def cell_of(offset, size, count):
    """The cell along one axis of a point ``offset`` from the origin (0 for NaN)."""
    v = offset / size
    return int(v) if 0.0 <= v < count else (count - 1 if v >= count else 0)


@kernel()
def cell_range(offset, reach, size, count):
    """The cells (lo, hi) along one axis within ``reach`` of a point ``offset`` from the origin."""
    return cell_of(offset - reach, size, count), cell_of(offset + reach, size, count)


@kernel()
def _grid_pairs(points, radii, D):
    """``(M, 2)`` pairs (i < j) with |p_i - p_j| < D + r_i + r_j. Each pair is found from its
    member of larger radius r (ties: the lower index), among the cells within D + 2 r of it
    (``free_certificates_kernel`` enumerates the same way, inline)."""
    cells, first, members, shape, low, size, axes = cell_grid(points, D + 2.0 * radii.mean())
    out = np.empty((8 * points.shape[0] + 8, 2), np.int64)
    count = 0
    for i in range(points.shape[0]):
        reach = D + 2.0 * radii[i]
        c0_lo, c0_hi = cell_range(points[i, axes[0]] - low[0], reach, size, shape[0])
        c1_lo, c1_hi = cell_range(points[i, axes[1]] - low[1], reach, size, shape[1])
        for c0 in range(c0_lo, c0_hi + 1):
            for c1 in range(c1_lo, c1_hi + 1):
                cell = c0 * shape[1] + c1
                for m in range(first[cell], first[cell + 1]):
                    j = members[m]
                    if radii[j] > radii[i] or (radii[j] == radii[i] and j <= i):
                        continue
                    dx = points[j, 0] - points[i, 0]
                    dy = points[j, 1] - points[i, 1]
                    dz = points[j, 2] - points[i, 2]
                    limit = D + radii[i] + radii[j]
                    if dx * dx + dy * dy + dz * dz < limit * limit:
                        if count == out.shape[0]:          # grow by doubling
                            grown = np.empty((2 * count, 2), np.int64)
                            grown[:count] = out
                            out = grown
                        out[count, 0], out[count, 1] = min(i, j), max(i, j)
                        count += 1
    return out[:count]


def grid_pairs(points, radii, D):
    """``candidate_pairs`` on a cell grid: ``(M, 2)`` pairs (i < j) of ``points`` ``(N, 3)``
    with ``|p_i - p_j| < D + radii_i + radii_j``. Cost N plus the neighbours within D + 2 r."""
    return _grid_pairs(np.ascontiguousarray(points, float), np.ascontiguousarray(radii, float), float(D))


@kernel(types.int64(IN2, IN1, F8, INDEX1, OUT_BOOL1, OUT_INDEX2))
def _pairs_touching(points, radii, D, quads, listed, out):
    """Pairs (i < j) with |p_i - p_j| < D + r_i + r_j and i or j in ``quads`` (``listed`` (N,)
    is set for them, in and out); fills ``out`` when it has room, returns the count."""
    count = 0
    for a in range(quads.shape[0]):
        i = quads[a]
        for j in range(points.shape[0]):
            if j == i or (listed[j] and j < i):
                continue
            dx = points[j, 0] - points[i, 0]
            dy = points[j, 1] - points[i, 1]
            dz = points[j, 2] - points[i, 2]
            limit = D + radii[i] + radii[j]
            if dx * dx + dy * dy + dz * dz < limit * limit:
                if count < out.shape[0]:
                    out[count, 0], out[count, 1] = min(i, j), max(i, j)
                count += 1
    return count


def pairs_touching(points, radii, D, quads):
    """``candidate_pairs`` restricted to the pairs with a member in ``quads`` (M,): ``(P, 2)``
    pairs (i < j) of ``points`` ``(N, 3)`` with ``|p_i - p_j| < D + radii_i + radii_j``. Cost
    M N: for the few quads a safety tick brakes."""
    points = np.ascontiguousarray(points, float)
    radii = np.ascontiguousarray(radii, float)
    quads = np.ascontiguousarray(quads, np.int64)
    listed = np.zeros(points.shape[0], np.bool_)
    listed[quads] = True
    out = np.empty((16 * quads.size, 2), np.int64)
    count = _pairs_touching(points, radii, float(D), quads, listed, out)
    if count > out.shape[0]:
        out = np.empty((count, 2), np.int64)
        _pairs_touching(points, radii, float(D), quads, listed, out)
    return out[:count]
