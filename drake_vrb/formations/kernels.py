"""Compiled kernels (numba, :mod:`drake_vrb.math.compiled`) of CAPT's assignment.

* ``auction_phase``: one epsilon phase of Bertsekas' forward auction (Gauss-Seidel: one bidder
  at a time) for the minimum-sum squared-distance assignment, with the costs computed from the
  positions (no N x N matrix); ``c_transform`` (prices from a coarser level's values);
  ``least_values`` (the full scan that checks the auction's certificate).

The collision check's kernels are in :mod:`drake_vrb.formations.check_kernels`.

Every kernel is compiled without the GIL (``nogil``), so a planner thread runs beside the
simulation loop. The pure-numpy paths they are compared against live beside their callers.
"""

import numpy as np
from numba import types

from drake_vrb.math import compiled

INT1 = types.Array(types.int64, 1, "C")
INT2 = types.Array(types.int64, 2, "C")
INDEX1 = types.Array(types.int64, 1, "C", readonly=True)


@compiled.kernel()
def _squared_distance(X, i, Y, j):
    dx = X[i, 0] - Y[j, 0]
    dy = X[i, 1] - Y[j, 1]
    dz = X[i, 2] - Y[j, 2]
    return dx * dx + dy * dy + dz * dz


@compiled.kernel()
def _heap_replace_root(heap, index, value, item):
    """Replace the root of the max-heap (heap, index) by (value, item) and sift it down."""
    size = heap.shape[0]
    position = 0
    while True:
        child = 2 * position + 1
        if child >= size:
            break
        if child + 1 < size and heap[child + 1] > heap[child]:
            child += 1
        if heap[child] <= value:
            break
        heap[position] = heap[child]
        index[position] = index[child]
        position = child
    heap[position] = value
    index[position] = item


@compiled.kernel()
def _refresh_candidates(X, Y, prices, i, candidates, bound, blocks, block_box, block_slope, block_min,
                        block_bound):
    """Row ``i`` of ``candidates``: its k best targets at the current prices; ``bound[i]``: the
    (k+1)-th best value, a lower bound on every target not in the row.

    The targets are in blocks of consecutive indices (``blocks[b]:blocks[b + 1]``) with a
    bounding box and a plane below their prices, ``p_j >= block_min[b] + block_slope[b] . y_j``
    (prices only rise, so it stays below); blocks are scanned in the order of their lower bound
    ``min over the box of |x - y|^2 + block_min + slope . y`` (the box distance squared from
    ``x - slope / 2``, plus constants) until none can hold a better target."""
    k = candidates.shape[1]
    x0, x1, x2 = X[i, 0], X[i, 1], X[i, 2]
    num_blocks = blocks.shape[0] - 1
    for b in range(num_blocks):
        s0, s1, s2 = block_slope[b, 0], block_slope[b, 1], block_slope[b, 2]
        c0, c1, c2 = x0 - 0.5 * s0, x1 - 0.5 * s1, x2 - 0.5 * s2
        g0 = max(block_box[b, 0] - c0, 0.0, c0 - block_box[b, 3])
        g1 = max(block_box[b, 1] - c1, 0.0, c1 - block_box[b, 4])
        g2 = max(block_box[b, 2] - c2, 0.0, c2 - block_box[b, 5])
        block_bound[b] = (g0 * g0 + g1 * g1 + g2 * g2 + block_min[b] + s0 * x0 + s1 * x1 + s2 * x2
                          - 0.25 * (s0 * s0 + s1 * s1 + s2 * s2))
    # A max-heap of the k + 1 best (value, target) so far: its root is the (k+1)-th best.
    heap = np.full(k + 1, np.inf)
    index = np.full(k + 1, -1, dtype=np.int64)
    # The most promising block first (it makes the root small), then every other block that
    # may still hold a better target.
    first = np.argmin(block_bound)
    for ob in range(-1, num_blocks):
        b = first if ob < 0 else ob
        if ob == first or block_bound[b] >= heap[0]:
            continue
        for j in range(blocks[b], blocks[b + 1]):
            d0 = x0 - Y[j, 0]
            d1 = x1 - Y[j, 1]
            d2 = x2 - Y[j, 2]
            v = d0 * d0 + d1 * d1 + d2 * d2 + prices[j]
            if v < heap[0]:
                _heap_replace_root(heap, index, v, j)
    # The root holds the (k+1)-th best: the bound; the other k entries are the row.
    bound[i] = heap[0]
    for t in range(k):
        candidates[i, t] = index[t + 1]


@compiled.kernel()
def _plane_offset(Y, prices, blocks, block_slope, b):
    """The largest offset a with ``prices[j] >= a + slope . Y_j`` over block b."""
    offset = np.inf
    for j in range(blocks[b], blocks[b + 1]):
        offset = min(offset, prices[j] - (block_slope[b, 0] * Y[j, 0] + block_slope[b, 1] * Y[j, 1]
                                          + block_slope[b, 2] * Y[j, 2]))
    return offset


@compiled.kernel(types.int64(compiled.IN2, compiled.IN2, compiled.OUT1, INT2, compiled.OUT1,
                             types.float64, INT1, INT1, INDEX1, compiled.IN2, compiled.IN2))
def auction_phase(X, Y, prices, candidates, bound, epsilon, person_to_target, target_to_person,
                  blocks, block_box, block_slope):
    """One epsilon phase of the forward auction, from no assignment to a complete one.

    Bidder i takes its best target j1 (least ``c_ij + p_j``, ``c`` the squared distance) and
    raises its price so that i's value equals its second best w2 plus ``epsilon``: afterwards
    every assigned i satisfies epsilon-complementary slackness
    ``c_i,a(i) + p_a(i) <= min_j (c_ij + p_j) + epsilon``. Prices only rise, so each row's
    ``bound`` (a lower bound on the values of the targets not in its candidate row) stays valid;
    a row whose best value is above its bound is rebuilt (``_refresh_candidates``; the targets
    are in spatial blocks ``blocks``, ``block_box`` rows [lo xyz, hi xyz], ``block_slope`` the
    slopes of the planes under their prices). Returns the number of bids. ``prices``, ``candidates``, ``bound`` are
    updated in place.
    """
    n = X.shape[0]
    k = candidates.shape[1]
    num_blocks = blocks.shape[0] - 1
    block_min = np.empty(num_blocks)
    block_of = np.empty(n, dtype=np.int64)
    for b in range(num_blocks):
        block_min[b] = _plane_offset(Y, prices, blocks, block_slope, b)
        for j in range(blocks[b], blocks[b + 1]):
            block_of[j] = b
    block_bound = np.empty(num_blocks)
    person_to_target[:] = -1
    target_to_person[:] = -1
    queue = np.empty(n, dtype=np.int64)  # circular FIFO of unassigned bidders (at most n)
    for i in range(n):
        queue[i] = i
    head = 0
    size = n
    bids = 0
    while size > 0:
        i = queue[head]
        head = (head + 1) % n
        size -= 1
        for attempt in range(2):
            w1 = np.inf
            w2 = np.inf
            j1 = -1
            for t in range(k):
                j = candidates[i, t]
                if j < 0:
                    continue
                v = _squared_distance(X, i, Y, j) + prices[j]
                if v < w1:
                    w2 = w1
                    w1 = v
                    j1 = j
                elif v < w2:
                    w2 = v
            if w1 <= bound[i] or attempt == 1:
                break
            _refresh_candidates(X, Y, prices, i, candidates, bound, blocks, block_box, block_slope,
                                block_min, block_bound)
        if w2 > bound[i]:
            w2 = bound[i]  # a target outside the row may be second best: bid no higher
        b = block_of[j1]
        below = prices[j1] - (block_slope[b, 0] * Y[j1, 0] + block_slope[b, 1] * Y[j1, 1]
                              + block_slope[b, 2] * Y[j1, 2])
        prices[j1] = w2 - _squared_distance(X, i, Y, j1) + epsilon
        if below == block_min[b]:  # the plane touched this price: it may rise too
            block_min[b] = _plane_offset(Y, prices, blocks, block_slope, b)
        previous = target_to_person[j1]
        target_to_person[j1] = i
        person_to_target[i] = j1
        bids += 1
        if previous >= 0:
            person_to_target[previous] = -1
            queue[(head + size) % n] = previous
            size += 1
    return bids

@compiled.kernel(types.void(compiled.IN2, compiled.IN1, compiled.IN2, compiled.OUT1))
def c_transform(X, values, Y, prices):
    """``prices[j] = max_i (values[i] - |X_i - Y_j|^2)``: the least prices of the targets Y
    under which no person i of X can do better than ``values[i]``."""
    for j in range(Y.shape[0]):
        best = -np.inf
        y0, y1, y2 = Y[j, 0], Y[j, 1], Y[j, 2]
        for i in range(X.shape[0]):
            d0 = X[i, 0] - y0
            d1 = X[i, 1] - y1
            d2 = X[i, 2] - y2
            v = values[i] - (d0 * d0 + d1 * d1 + d2 * d2)
            if v > best:
                best = v
        prices[j] = best


@compiled.kernel(types.void(compiled.IN2, compiled.IN2, compiled.IN1, compiled.OUT1))
def least_values(X, Y, prices, out):
    """``out[i] = min_j (|X_i - Y_j|^2 + prices[j])`` by a full scan (O(N M), no pruning)."""
    m = Y.shape[0]
    y0 = np.empty(m)
    y1 = np.empty(m)
    y2 = np.empty(m)
    for j in range(m):
        y0[j] = Y[j, 0]
        y1[j] = Y[j, 1]
        y2[j] = Y[j, 2]
    for i in range(X.shape[0]):
        x0, x1, x2 = X[i, 0], X[i, 1], X[i, 2]
        best = np.inf
        for j in range(m):
            d0 = x0 - y0[j]
            d1 = x1 - y1[j]
            d2 = x2 - y2[j]
            best = min(best, d0 * d0 + d1 * d1 + d2 * d2 + prices[j])
        out[i] = best
