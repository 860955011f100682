"""Exact minimum pairwise distance of a transformation's paths (the collision check).

Every function returns a ``Separation``: the minimum distance found (achieved by a pair at a
time), a proven lower bound on the true minimum, and EVERY pair that comes closer than the
required separation (the conflicts, for the layering). Paths are polynomials in u = t / T.

* ``straight_all_pairs``: CAPT's synchronised straight lines ``a + s (b - a)``; each pair's
  difference is linear in the scalar s, so its minimum over s in [0, 1] is closed form. All
  pairs, O(N^2) time in row blocks (the reference, and the path without a certificate).
* ``straight_pruned``: the same result in O(N log N) given the assignment's certificate ``tau``
  (``assignment.Assignment``): every pair has ``d0 . d1 >= -tau`` (d0, d1 its differences at
  the start and at the end), so ``|d(s)|^2 >= (1 - s)^2 |d0|^2 + s^2 |d1|^2 - 2 s (1 - s) tau
  >= (min(|d0|^2, |d1|^2) - tau) / 2``: only pairs closer than ``sqrt(2 thr^2 + tau)`` at the
  start or at the end can come below ``thr`` = max(required, closest pair at either end), an
  upper bound on the minimum. Two KD-tree range queries find them; each gets the closed form.
* ``polynomial_separation``: any polynomial paths (Hermite from moving jets, layered paths).
  Candidate pairs come from a sweep over time windows (``window_edges``: about thr / 2 of
  travel per window for 3 quads in 4), with a rigorous bound on how far each quad gets from its
  mid-window position, ``reach_i = h |r_i'(mid)| + h^2 / 2 max |r_i''|`` (the latter from
  Bernstein control points): a pair can only come within ``thr`` on a window if its
  mid-window distance is at most ``thr + reach_i + reach_j``. The sweep is complete (no
  sampling error): a hashed grid per window (``check_kernels.window_candidates``), or a
  KD-tree per window (pure path). Each candidate pair then gets a branch and bound on the
  Bernstein form of ``|d(u)|^2`` (degree 20, de Casteljau halving, ``pair_minimum``) which
  returns an achieved value and a PROVEN lower bound; every pair's conflict status is decided
  against ``required``. A layering re-check reuses the sweep (``base``).
* ``layered_straight_separation``: straight paths plus vertical bumps: the certificate pruning
  (a vertical offset only adds distance to a planar move; otherwise the radius grows by the
  largest level difference), then the branch and bound on the candidates.
"""

import dataclasses
from math import comb

import numpy as np
from scipy.spatial import cKDTree

from drake_vrb.formations import check_kernels
from drake_vrb.formations.assignment import morton_order
from drake_vrb.formations.generators import min_pairwise_distance
from drake_vrb.math import compiled
from drake_vrb.math.checks import RTOL

DEGREE = 10  # coefficient arrays (N, 3, 11): u^0 .. u^10


@dataclasses.dataclass
class Separation:
    distance: float          # minimum pairwise distance found (an achieved value)
    lower_bound: float       # proven lower bound on the true minimum
    pair: tuple              # (i, j), i < j
    u: float                 # normalised time of the minimum
    conflicts: np.ndarray    # (C, 2) pairs closer than the required separation


def smoothstep_inverse(s):
    """u in [0, 1] with s(u) = s (bisection; s is increasing). Scalar, pure-Python Horner."""
    lo, hi = 0.0, 1.0
    for _ in range(55):
        mid = 0.5 * (lo + hi)
        value = mid ** 5 * (126.0 + mid * (-420.0 + mid * (540.0 + mid * (-315.0 + mid * 70.0))))
        if value < s:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


def _closest_on_segments(d0, e):
    """Closed-form min over s in [0, 1] of |d0 + s e| per row: (distance, s)."""
    ee = np.einsum("...k,...k->...", e, e)
    s = np.where(ee > 0, -np.einsum("...k,...k->...", d0, e) / np.where(ee > 0, ee, 1.0), 0.0)
    s = np.clip(s, 0.0, 1.0)
    closest = d0 + s[..., None] * e
    return np.sqrt(np.einsum("...k,...k->...", closest, closest)), s


def straight_all_pairs(start, goal, required, block=256):
    """Exact minimum of straight synchronised paths over ALL pairs (module doc)."""
    n = len(start)
    best = (np.inf, -1, -1, 0.0)
    conflicts = [np.zeros((0, 2), dtype=int)]
    for lo in range(0, n - 1, block):
        rows = np.arange(lo, min(lo + block, n - 1))
        d0 = start[rows, None, :] - start[None, :, :]              # (B, N, 3)
        dist, s = _closest_on_segments(d0, (goal[rows, None, :] - goal[None, :, :]) - d0)
        dist[np.arange(n)[None, :] <= rows[:, None]] = np.inf      # only j > i
        b, j = np.unravel_index(int(np.argmin(dist)), dist.shape)
        if dist[b, j] < best[0]:
            best = (float(dist[b, j]), int(rows[b]), int(j), float(s[b, j]))
        bb, jj = np.nonzero(dist < required * (1 - RTOL))
        conflicts.append(np.stack([rows[bb], jj], axis=1))
    distance, i, j, s = best
    return Separation(distance, distance, (i, j), smoothstep_inverse(s), np.concatenate(conflicts))


def _ends_upper_bound(start, goal):
    """Closest pair at the start or at the end: an upper bound on the minimum over the move."""
    return min(min_pairwise_distance(start)[0], min_pairwise_distance(goal)[0])


def _pairs_within(start, goal, radius):
    """Unique pairs (i < j) closer than ``radius`` at the start or at the end ``(P, 2)``."""
    n = len(start)
    codes = [np.zeros(0, dtype=np.int64)]
    for points in (start, goal):
        pairs = cKDTree(points).query_pairs(radius, output_type="ndarray").astype(np.int64)
        codes.append(np.minimum(pairs[:, 0], pairs[:, 1]) * n + np.maximum(pairs[:, 0], pairs[:, 1]))
    codes = np.unique(np.concatenate(codes))
    return np.stack([codes // n, codes % n], axis=1)


def straight_pruned(start, goal, required, tau):
    """``straight_all_pairs``' result from the pairs close at either end (module doc)."""
    thr = max(float(required), _ends_upper_bound(start, goal))
    pairs = _pairs_within(start, goal, np.sqrt(2.0 * thr * thr + tau) * (1 + 1e-12) + 1e-12)
    d0 = start[pairs[:, 0]] - start[pairs[:, 1]]
    dist, s = _closest_on_segments(d0, (goal[pairs[:, 0]] - goal[pairs[:, 1]]) - d0)
    k = int(np.argmin(dist))
    return Separation(float(dist[k]), float(dist[k]), (int(pairs[k, 0]), int(pairs[k, 1])),
                      smoothstep_inverse(float(s[k])), pairs[dist < required * (1 - RTOL)])


# ----------------------------------------------------------------------------------- Bernstein

def _to_bernstein_matrix(degree):
    """B with bernstein = B @ monomial on [0, 1]."""
    return np.array([[comb(j, i) / comb(degree, i) if i <= j else 0.0 for i in range(degree + 1)]
                     for j in range(degree + 1)])


def _window_matrix(lo, hi, degree=DEGREE):
    """M with the Bernstein control points on [lo, hi] = coefficients @ M.T."""
    shift = np.zeros((degree + 1, degree + 1))  # shift[l, m] = C(m, l) lo^(m - l) (hi - lo)^l
    for m in range(degree + 1):
        for ll in range(m + 1):
            shift[ll, m] = comb(m, ll) * lo ** (m - ll) * (hi - lo) ** ll
    return _to_bernstein_matrix(degree) @ shift


# |d|^2 from the control points b of d (degree 10): f_k = sum_{i+j=k} C(10,i) C(10,j) / C(20,k) b_i . b_j
_PRODUCT = np.zeros(((DEGREE + 1) ** 2, 2 * DEGREE + 1))
for _i in range(DEGREE + 1):
    for _j in range(DEGREE + 1):
        _PRODUCT[_i * (DEGREE + 1) + _j, _i + _j] = comb(DEGREE, _i) * comb(DEGREE, _j) / comb(2 * DEGREE, _i + _j)


def speed_bounds(coeffs):
    """Per-quad bound ``(N,)`` on |dr/du| over u in [0, 1] (Bernstein control-point hull)."""
    n = coeffs.shape[-1] - 1
    control = (coeffs[..., 1:] * np.arange(1, n + 1)) @ _to_bernstein_matrix(n - 1).T
    return np.linalg.norm(control, axis=1).max(axis=1)


def _split(control):
    """de Casteljau halves of control points ``(P, 3, D + 1)``: (left, right)."""
    work = control.copy()
    degree = control.shape[-1] - 1
    left, right = np.empty_like(control), np.empty_like(control)
    left[..., 0], right[..., degree] = work[..., 0], work[..., degree]
    for r in range(1, degree + 1):
        work[..., : degree - r + 1] = 0.5 * (work[..., : degree - r + 1] + work[..., 1: degree - r + 2])
        left[..., r], right[..., degree - r] = work[..., 0], work[..., degree - r]
    return left, right


_WEIGHTS = _PRODUCT.sum(axis=1).reshape(DEGREE + 1, DEGREE + 1)  # C(10,i) C(10,j) / C(20,i+j)


def pair_minimum(coeff_diff, thr, required, tol=1e-10, windows=8):
    """Branch and bound of ``|d(u)|^2`` over [0, 1] for pair differences ``(P, 3, 11)``.

    Returns ``(pair_min (P,), pair_u (P,), lower_bound)``: each pair's least achieved distance
    (an upper bound on its minimum) with its u, and a proven lower bound on the minimum over all
    pairs: ``lower_bound^2 >= min(min(pair_min)^2, thr^2) - tol thr^2``. A pair's conflict status
    (below ``required``) is always decided: a pair not reported below it stays above
    ``sqrt(required'^2 - tol thr^2)`` (required' = required (1 - RTOL)). A pair is refined only
    while it may hold the global minimum or its status is open, so the ``pair_min`` of the other
    pairs depend on the order of refinement. ``thr``: a finite threshold (m), e.g. an achieved
    distance. Compiled: ``check_kernels.pair_minimum`` (depth first per pair); else level by level
    over all pairs.
    """
    if not np.isfinite(thr):  # the tolerance is relative to thr^2: nothing would be refined
        raise ValueError(f"pair_minimum: expected a finite threshold thr (m), got {thr!r}")
    coeff_diff = np.ascontiguousarray(coeff_diff, dtype=float)
    num_pairs = len(coeff_diff)
    edges = np.linspace(0.0, 1.0, windows + 1)
    if compiled.ENABLED:
        pair_sq, pair_u = np.empty(num_pairs), np.empty(num_pairs)
        matrices = np.stack([_window_matrix(edges[w], edges[w + 1]) for w in range(windows)])
        lower = check_kernels.pair_minimum(coeff_diff, matrices, edges, _WEIGHTS, float(thr), float(required),
                                           tol, pair_sq, pair_u)
        return np.sqrt(pair_sq), pair_u, np.sqrt(lower) if np.isfinite(lower) else np.inf
    max_levels = 60
    control = np.concatenate([coeff_diff @ _window_matrix(edges[w], edges[w + 1]).T for w in range(windows)])
    lo, hi = np.repeat(edges[:-1], num_pairs), np.repeat(edges[1:], num_pairs)
    pid = np.tile(np.arange(num_pairs), windows)
    pair_sq = np.full(num_pairs, np.inf)
    pair_u = np.zeros(num_pairs)
    thr2, req2 = thr * thr, (required * (1 - RTOL)) ** 2
    lower_bound = np.inf
    atol = tol * max(thr2, 1e-300)
    for _ in range(max_levels):
        if len(control) == 0:
            break
        f = np.matmul(control.transpose(0, 2, 1), control).reshape(len(control), -1) @ _PRODUCT  # (E, 21)
        low = f.min(axis=1)
        for column, u in ((0, lo), (2 * DEGREE, hi)):  # achieved values at both window ends
            value = f[:, column]
            before = pair_sq[pid]
            np.minimum.at(pair_sq, pid, value)
            hit = (value < before) & (value == pair_sq[pid])
            pair_u[pid[hit]] = u[hit]
        best = float(pair_sq.min()) if num_pairs else np.inf
        converged = np.minimum(f[:, 0], f[:, 2 * DEGREE]) - low <= atol
        # An entry matters if it may hold the global minimum or decide its pair's conflict status.
        keep = ~converged & ((low < min(best, thr2) - atol) | ((pair_sq[pid] >= req2) & (low < req2)))
        if (~keep).any():
            lower_bound = min(lower_bound, float(np.maximum(low[~keep], 0.0).min()))
        if not keep.any():
            control = control[:0]
            break
        control, lo, hi, pid = control[keep], lo[keep], hi[keep], pid[keep]
        left, right = _split(control)
        mid = 0.5 * (lo + hi)
        control, lo, hi = np.concatenate([left, right]), np.concatenate([lo, mid]), np.concatenate([mid, hi])
        pid = np.concatenate([pid, pid])
    if len(control):  # not converged within max_levels: the remaining boxes' bound still holds
        f = np.matmul(control.transpose(0, 2, 1), control).reshape(len(control), -1) @ _PRODUCT
        lower_bound = min(lower_bound, float(np.maximum(f.min(), 0.0)))
    return np.sqrt(pair_sq), pair_u, np.sqrt(lower_bound) if np.isfinite(lower_bound) else np.inf


def _separation_of_pairs(coeffs, pairs, thr, required):
    if len(pairs) == 0:
        return Separation(thr, thr, (-1, -1), 0.0, np.zeros((0, 2), dtype=int))
    pair_min, pair_u, lower_bound = pair_minimum(coeffs[pairs[:, 0]] - coeffs[pairs[:, 1]], thr, required)
    k = int(np.argmin(pair_min))
    distance = float(pair_min[k])
    if not np.isfinite(distance):  # no pair comes within thr: thr (an achieved distance) stands
        return Separation(thr, min(lower_bound, thr), (-1, -1), 0.0, np.zeros((0, 2), dtype=int))
    return Separation(distance, min(lower_bound, distance), (int(pairs[k, 0]), int(pairs[k, 1])),
                      float(pair_u[k]), pairs[pair_min < required * (1 - RTOL)])


# ----------------------------------------------------------------------------------- curved paths

def window_edges(coeffs, thr, samples=65):
    """Window edges in u over [0, 1]: about thr / 2 of travel per window for 3 quads in 4, from
    their sampled speeds (the windows need not be exact: each quad's reach in a window is
    bounded rigorously afterwards); at least 4 windows."""
    u = np.linspace(0.0, 1.0, samples)
    velocity = np.einsum("nkm,sm->snk", coeffs[..., 1:] * np.arange(1, coeffs.shape[-1]),
                         u[:, None] ** np.arange(coeffs.shape[-1] - 1))
    speed = np.quantile(np.linalg.norm(velocity, axis=2), 0.75, axis=1)
    length = np.concatenate([[0.0], np.cumsum(0.5 * (speed[1:] + speed[:-1]) * np.diff(u))])
    windows = int(max(4, np.ceil(length[-1] / (0.5 * thr))))
    # Equal travel per window (plus a uniform part, so that still stretches are not one window).
    share = 0.5 * length / max(length[-1], 1e-300) + 0.5 * u
    return np.interp(np.linspace(0.0, 1.0, windows + 1), share, u)


def acceleration_bounds(coeffs):
    """Per-quad bound ``(N,)`` on |d^2 r / du^2| over u in [0, 1] (Bernstein control-point hull)."""
    return speed_bounds(coeffs[..., 1:] * np.arange(1, coeffs.shape[-1]))


def window_reach_numpy(coeffs, accel, u, half_width):
    """``check_kernels.window_reach``: how far every quad can get from its position at ``u``
    within ``half_width`` of it, ``h |r'(u)| + h^2 / 2 accel_i``."""
    velocity = np.einsum("nkm,m->nk", coeffs[..., 1:] * np.arange(1, coeffs.shape[-1]),
                         u ** np.arange(coeffs.shape[-1] - 1))
    return half_width * np.linalg.norm(velocity, axis=1) + 0.5 * half_width ** 2 * accel


def window_candidates_numpy(coeffs, accel, edges, lift, thr, query):
    """The kernel's pairs (``check_kernels.window_candidates``) from a KD-tree per window."""
    n = len(coeffs)
    mids = 0.5 * (edges[1:] + edges[:-1])
    positions = np.einsum("nkm,sm->snk", coeffs, mids[:, None] ** np.arange(coeffs.shape[-1]))
    codes = [np.zeros(0, dtype=np.int64)]
    for w, p in enumerate(positions):
        reach = window_reach_numpy(coeffs, accel, mids[w], 0.5 * (edges[w + 1] - edges[w]))
        radius = thr + 2 * float(reach.max()) + 2 * float(lift.max())
        pairs = cKDTree(p).query_pairs(radius, output_type="ndarray").astype(np.int64).reshape(-1, 2)
        i, j = pairs[:, 0], pairs[:, 1]
        delta = np.abs(p[i] - p[j])
        near = np.linalg.norm(delta, axis=1) <= thr + reach[i] + reach[j]
        gap = np.maximum(delta - (reach[i] + reach[j])[:, None], 0.0)
        gap[:, 2] = np.maximum(delta[:, 2] - reach[i] - reach[j] - lift[i] - lift[j], 0.0)
        near |= ((lift[i] > 0) | (lift[j] > 0)) & (np.linalg.norm(gap, axis=1) <= thr)
        pairs = pairs[near & (query[i] | query[j])]
        codes.append(np.minimum(pairs[:, 0], pairs[:, 1]) * n + np.maximum(pairs[:, 0], pairs[:, 1]))
    codes = np.unique(np.concatenate(codes))
    return np.stack([codes // n, codes % n], axis=1)


def candidate_pairs(coeffs, thr, lift=None, query=None):
    """Every pair (i < j, ``query`` set on one side) that can come within ``thr`` of each other
    on paths ``(N, 3, 11)`` that may differ from ``coeffs`` by up to ``lift`` ``(N,)`` in z only
    (module doc)."""
    n = len(coeffs)
    edges = window_edges(coeffs, thr)
    accel = acceleration_bounds(coeffs)
    lift = np.zeros(n) if lift is None else np.asarray(lift, dtype=float)
    query = np.ones(n, dtype=bool) if query is None else np.ascontiguousarray(query, dtype=bool)
    if not compiled.ENABLED:
        return window_candidates_numpy(coeffs, accel, edges, lift, thr, query)
    # Quads in space-filling order at mid-move: neighbours are near in memory too.
    order = morton_order(np.einsum("nkm,m->nk", coeffs, 0.5 ** np.arange(coeffs.shape[-1])))
    coeffs, accel, lift, query = (np.ascontiguousarray(x[order]) for x in (coeffs, accel, lift, query))
    pairs = order[check_kernels.window_candidates(coeffs, accel, edges, lift, thr, query)]
    return np.sort(pairs, axis=1)


def _closest_sampled(coeffs):
    """The closest pair at 9 times ``(distance, (i, j), u)``: an upper bound on the minimum."""
    u = np.linspace(0.0, 1.0, 9)
    positions = np.einsum("nkm,sm->snk", coeffs, u[:, None] ** np.arange(coeffs.shape[-1]))
    distance, i, j, k = min(min_pairwise_distance(p) + (k,) for k, p in enumerate(positions))
    return distance, (i, j), float(u[k])


def polynomial_separation(coeffs, required, base=None):
    """Exact minimum pairwise distance of quads on polynomials ``(N, 3, 11)`` in u (module doc).

    ``base``: ``(base_coeffs, base_pairs, thr)`` of an earlier check (layering: the same paths
    but for some quads): then only the changed quads are swept (with a bound on the change as
    margin) and the pairs of unchanged quads are ``base_pairs``'. Every pair that comes within
    that ``thr`` is still found and refined exactly; if none does, the distance reported is
    the closest sampled pair's (achieved) and the lower bound is ``thr``.
    Returns ``(Separation, (coeffs, pairs, thr))``.
    """
    if base is None:
        thr = max(float(required), _closest_sampled(coeffs)[0])
        pairs = candidate_pairs(coeffs, thr)
        return _separation_of_pairs(coeffs, pairs, thr, required), (coeffs, pairs, thr)
    base_coeffs, base_pairs, thr = base
    change = coeffs - base_coeffs
    if np.abs(change[:, :2]).max() > 0:
        raise ValueError("polynomial_separation: a base check covers paths that differ in z only")
    # Bound on the change over u in [0, 1]: its Bernstein control points (convex hull).
    lift = np.abs(change[:, 2] @ _to_bernstein_matrix(coeffs.shape[-1] - 1).T).max(axis=1)
    moved = lift > 0
    pairs = base_pairs
    if moved.any():
        extra = candidate_pairs(base_coeffs, thr, lift=lift, query=moved)
        n = len(coeffs)
        codes = np.unique(np.concatenate([base_pairs[:, 0] * n + base_pairs[:, 1], extra[:, 0] * n + extra[:, 1]]))
        pairs = np.stack([codes // n, codes % n], axis=1)
    separation = _separation_of_pairs(coeffs, pairs, thr, required)
    if separation.pair == (-1, -1):  # no pair within thr: report an achieved distance
        separation.distance, separation.pair, separation.u = _closest_sampled(coeffs)
    return separation, base


def layered_straight_separation(coeffs, start, goal, offsets, required, tau):
    """Straight paths plus vertical bumps ``offsets_i (4u(1-u))^5`` (module doc)."""
    thr = max(float(required), _ends_upper_bound(start, goal))
    planar = np.ptp(start[:, 2]) <= 1e-12 and np.ptp(goal[:, 2]) <= 1e-12
    grow = 0.0 if planar else float(np.ptp(offsets))
    pairs = _pairs_within(start, goal, np.sqrt(2.0 * (thr + grow) ** 2 + tau) * (1 + 1e-12) + 1e-12)
    return _separation_of_pairs(coeffs, pairs, thr, required)
