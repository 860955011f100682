"""Compiled kernels (numba, :mod:`drake_vrb.math.compiled`) of transformation planning.

* ``auction_phase``: one epsilon phase of Bertsekas' forward auction (Gauss-Seidel: one bidder
  at a time) for the minimum-sum squared-distance assignment, with the costs computed from the
  positions (no N x N matrix); ``c_transform`` (prices from a coarser level's values);
  ``least_values`` (the full scan that checks the auction's certificate).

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


@compiled.kernel()
def _cell_key(cx, cy, cz, nx, ny, mask):
    """Table slot of cell (cx, cy, cz) >= -1 of a box nx x ny x ... cells (one cell of border)."""
    return ((cx + 1) + nx * ((cy + 1) + ny * (cz + 1))) & mask


@compiled.kernel()
def _insert(keys, code):
    """Insert ``code`` (>= 0) into the open-addressing set ``keys`` (-1 = empty); True if new."""
    mask = keys.shape[0] - 1
    slot = (code * 0x9E3779B97F4A7C15) & mask
    while True:
        if keys[slot] == code:
            return False
        if keys[slot] < 0:
            keys[slot] = code
            return True
        slot = (slot + 1) & mask


@compiled.kernel()
def window_reach(coeffs, accel, u, half_width, reach):
    """``reach[i]``: how far quad i can get from its position at ``u`` within ``half_width`` of
    it: ``h |r'(u)| + h^2 / 2 accel_i`` (``accel``: bounds on |r''| over [0, 1])."""
    n = coeffs.shape[0]
    degree = coeffs.shape[2] - 1
    for i in range(n):
        norm = 0.0
        for a in range(3):
            value = degree * coeffs[i, a, degree]
            for m in range(degree - 1, 0, -1):
                value = value * u + m * coeffs[i, a, m]
            norm += value * value
        reach[i] = half_width * np.sqrt(norm) + 0.5 * half_width * half_width * accel[i]


@compiled.kernel(INT2(compiled.IN3, compiled.IN1, compiled.IN1, compiled.IN1, types.float64,
                     types.Array(types.boolean, 1, "C", readonly=True)))
def window_candidates(coeffs, accel, edges, lift, thr, query):
    """Pairs ``(P, 2)`` (i < j, sorted), at least one side with ``query`` set, that can come
    within ``thr`` in some window ``[edges[w], edges[w + 1]]`` of u: quad i stays within
    ``reach_i`` of its mid-window position (``window_reach``, with ``accel`` the bounds on
    |r''| over [0, 1]), plus ``lift_i`` in z (a
    bound on a vertical change of the path, for layering). A pair is kept if its mid-window
    distance is at most ``thr + reach_i + reach_j``, or (with a lift) its boxes come within
    ``thr``.

    ``coeffs`` ``(N, 3, D + 1)``: monomial coefficients in u. Per window the quads go into a
    hashed grid of cells ``thr + 2 r`` wide (r: the 90th percentile of reach); a quad scans the
    cells within ``thr + reach_i + max(reach)`` of it if its reach is above r (or if not every
    quad scans), else its neighbouring cells for the pairs with reach <= r: O(N) per window.
    """
    n = coeffs.shape[0]
    degree = coeffs.shape[2] - 1
    windows = edges.shape[0] - 1
    every = True
    highest = 0.0
    for i in range(n):
        every = every and query[i]
        highest = max(highest, lift[i])
    reach = np.empty(n)
    span = np.empty(n, dtype=np.int64)
    span_z = np.empty(n, dtype=np.int64)
    size = 1
    while size < 2 * n:
        size *= 2
    mask = size - 1
    head = np.empty(size, dtype=np.int64)
    chain = np.empty(n, dtype=np.int64)
    cells = np.empty((n, 3), dtype=np.int64)
    position = np.empty((n, 3))
    keys = np.full(1024, -1, dtype=np.int64)
    count = 0
    low = np.empty(3, dtype=np.int64)
    high = np.empty(3, dtype=np.int64)
    for w in range(windows):
        u = 0.5 * (edges[w] + edges[w + 1])
        window_reach(coeffs, accel, u, 0.5 * (edges[w + 1] - edges[w]), reach)
        typical = np.partition(reach, int(0.9 * (n - 1)))[int(0.9 * (n - 1))]
        largest = reach.max()
        cell = thr + 2.0 * typical
        for i in range(n):  # 1 for a slow quad (when every quad scans), else a scan wide enough
            wide = np.int64(np.ceil((thr + reach[i] + largest) / cell))
            span[i] = 1 if every and reach[i] <= typical and highest == 0.0 else max(wide, 1)
            span_z[i] = max(span[i], np.int64(np.ceil((thr + reach[i] + largest + lift[i] + highest) / cell)))
        head[:] = -1
        low[:] = np.iinfo(np.int64).max
        high[:] = np.iinfo(np.int64).min
        for i in range(n):
            for a in range(3):
                value = coeffs[i, a, degree]
                for m in range(degree - 1, -1, -1):
                    value = value * u + coeffs[i, a, m]
                position[i, a] = value
                cells[i, a] = np.int64(np.floor(value / cell))
                low[a] = min(low[a], cells[i, a])
                high[a] = max(high[a], cells[i, a])
        # Cell keys in row-major order over the occupied box (wrapped into the table): no
        # collisions while the box has fewer cells than the table, and neighbours in x adjacent.
        nx = high[0] - low[0] + 3
        ny = high[1] - low[1] + 3
        for i in range(n):
            key = _cell_key(cells[i, 0] - low[0], cells[i, 1] - low[1], cells[i, 2] - low[2], nx, ny, mask)
            chain[i] = head[key]
            head[key] = i
        for i in range(n):
            if not query[i]:
                continue
            r = span[i]
            slow = span[i] == 1 and every and reach[i] <= typical and highest == 0.0
            for cx in range(max(cells[i, 0] - r, low[0]), min(cells[i, 0] + r, high[0]) + 1):
                for cy in range(max(cells[i, 1] - r, low[1]), min(cells[i, 1] + r, high[1]) + 1):
                    for cz in range(max(cells[i, 2] - span_z[i], low[2]), min(cells[i, 2] + span_z[i], high[2]) + 1):
                        j = head[_cell_key(cx - low[0], cy - low[1], cz - low[2], nx, ny, mask)]
                        while j >= 0:
                            # A slow quad leaves the pairs with fast quads to their wider scans.
                            if j != i and (not slow or (j > i and reach[j] <= typical)):
                                d0 = position[i, 0] - position[j, 0]
                                d1 = position[i, 1] - position[j, 1]
                                d2 = position[i, 2] - position[j, 2]
                                limit = thr + reach[i] + reach[j]
                                near = d0 * d0 + d1 * d1 + d2 * d2 <= limit * limit
                                if not near and (lift[i] > 0.0 or lift[j] > 0.0):
                                    g0 = max(abs(d0) - reach[i] - reach[j], 0.0)
                                    g1 = max(abs(d1) - reach[i] - reach[j], 0.0)
                                    g2 = max(abs(d2) - reach[i] - reach[j] - lift[i] - lift[j], 0.0)
                                    near = g0 * g0 + g1 * g1 + g2 * g2 <= thr * thr
                                if near:
                                    if _insert(keys, min(i, j) * n + max(i, j)):
                                        count += 1
                                        if 2 * count > keys.shape[0]:
                                            grown = np.full(2 * keys.shape[0], -1, dtype=np.int64)
                                            for s in range(keys.shape[0]):
                                                if keys[s] >= 0:
                                                    _insert(grown, keys[s])
                                            keys = grown
                            j = chain[j]
    codes = np.sort(keys[keys >= 0])
    pairs = np.empty((codes.shape[0], 2), dtype=np.int64)
    for p in range(codes.shape[0]):
        pairs[p, 0] = codes[p] // n
        pairs[p, 1] = codes[p] % n
    return pairs


@compiled.kernel()
def _squared_norm_bernstein(control, weights, f):
    """Bernstein coefficients ``f`` (2D + 1) of |d(u)|^2 from the control points ``control``
    (3, D + 1) of d: ``f_k = sum_{i + j = k} weights[i, j] b_i . b_j``."""
    size = control.shape[1]
    f[:] = 0.0
    for i in range(size):
        for j in range(size):
            f[i + j] += weights[i, j] * (control[0, i] * control[0, j] + control[1, i] * control[1, j]
                                         + control[2, i] * control[2, j])


@compiled.kernel(types.float64(compiled.IN3, compiled.IN3, compiled.IN1, compiled.IN2, types.float64,
                               types.float64, types.float64, compiled.OUT1, compiled.OUT1))
def pair_minimum(difference, window_matrices, edges, weights, thr, required, tol, pair_sq, pair_u):
    """Branch and bound of |d(u)|^2 over [0, 1] per pair (``separation.pair_minimum``'s twin).

    ``difference`` ``(P, 3, D + 1)``: monomial coefficients of each pair's d = r_i - r_j;
    ``window_matrices`` ``(W, D + 1, D + 1)``: monomial -> Bernstein on the first windows
    ``edges``; ``weights`` ``(D + 1, D + 1)``: the product weights of |d|^2. Writes each pair's
    least achieved squared distance (inf if it never comes within ``thr``) and its u into
    ``pair_sq``, ``pair_u``; returns a proven lower bound on the least squared distance. A box
    is split (de Casteljau) while it may hold the least distance below ``thr`` or decide its
    pair's status against ``required``, until its bound is within ``tol`` (relative to thr^2).
    """
    num_pairs, _, size = difference.shape
    windows = window_matrices.shape[0]
    thr2 = thr * thr
    req2 = (required * (1.0 - 1e-9)) ** 2
    atol = tol * max(thr2, 1e-300)
    best = np.inf
    lower = np.inf
    depth = 64
    stack = np.empty((depth * 2 + windows, 3, size))
    stack_lo = np.empty(depth * 2 + windows)
    stack_hi = np.empty(depth * 2 + windows)
    f = np.empty(2 * size - 1)
    work = np.empty((3, size))
    for p in range(num_pairs):
        pair_sq[p] = np.inf
        pair_u[p] = 0.0
        top = 0
        for w in range(windows - 1, -1, -1):
            for a in range(3):
                for k in range(size):
                    value = 0.0
                    for m in range(size):
                        value += window_matrices[w, k, m] * difference[p, a, m]
                    stack[top, a, k] = value
            stack_lo[top] = edges[w]
            stack_hi[top] = edges[w + 1]
            top += 1
        while top > 0:
            top -= 1
            control = stack[top]
            lo = stack_lo[top]
            hi = stack_hi[top]
            _squared_norm_bernstein(control, weights, f)
            low = f.min()
            for end, u in ((f[0], lo), (f[2 * size - 2], hi)):
                if end < pair_sq[p]:
                    pair_sq[p] = end
                    pair_u[p] = u
            best = min(best, pair_sq[p])
            converged = min(f[0], f[2 * size - 2]) - low <= atol
            useful = low < min(best, thr2) - atol or (pair_sq[p] >= req2 and low < req2)
            if converged or not useful or top + 2 > stack.shape[0]:
                lower = min(lower, max(low, 0.0))
                continue
            # de Casteljau halves: the right half replaces this box, the left one goes on top.
            work[:, :] = control
            mid = 0.5 * (lo + hi)
            right = stack[top]
            for a in range(3):
                right[a, size - 1] = work[a, size - 1]
            left = stack[top + 1]
            for a in range(3):
                left[a, 0] = work[a, 0]
            for r in range(1, size):
                for a in range(3):
                    for k in range(size - r):
                        work[a, k] = 0.5 * (work[a, k] + work[a, k + 1])
                    left[a, r] = work[a, 0]
                    right[a, size - 1 - r] = work[a, size - 1 - r]
            stack_lo[top], stack_hi[top] = mid, hi
            stack_lo[top + 1], stack_hi[top + 1] = lo, mid
            top += 2
    return lower
