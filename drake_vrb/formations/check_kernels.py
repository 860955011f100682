"""Compiled kernels (numba, :mod:`drake_vrb.math.compiled`) of the collision check of curved paths.

* ``window_candidates``: the candidate sweep (hashed grid per time window) with
  ``window_reach`` (a rigorous bound on each quad's motion within a window);
* ``pair_minimum``: the branch and bound of |d(u)|^2 per candidate pair.

Compiled without the GIL (``nogil``), so a planner thread runs beside the simulation loop; the
numpy twins are in :mod:`drake_vrb.formations.separation`.
"""

import numpy as np
from numba import types

from drake_vrb.math import compiled

INT2 = types.Array(types.int64, 2, "C")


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
    least achieved squared distance and its u into ``pair_sq``, ``pair_u``; returns a proven
    lower bound on the least squared distance. A box is split (de Casteljau) while it may hold
    the least distance below ``thr`` or decide its pair's status against ``required``, until its
    bound is within ``tol`` (relative to thr^2).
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
