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
  Candidate pairs come from a sweep over time windows short enough that each quad moves at
  most ``thr / 2`` in one (per-quad speed bounds V_i from the Bernstein control points): a pair
  can only come within ``thr`` on a window if its mid-window distance is at most
  ``thr + (V_i + V_j) h / 2``. The sweep is complete (no sampling error): a hashed grid per
  window in ``kernels.window_candidates``, or a KD-tree per window (pure path). Each candidate
  pair then gets a branch and bound on the Bernstein form of ``|d(u)|^2`` (degree 20, de
  Casteljau halving, ``pair_minimum``) which returns an achieved value and a PROVEN lower bound
  within a relative ``1e-10``; every pair's conflict status is decided against ``required``.
* ``layered_straight_separation``: straight paths plus vertical bumps: the certificate pruning
  (a vertical offset only adds distance to a planar move; otherwise the radius grows by the
  largest level difference), then the branch and bound on the candidates.
"""

import dataclasses
from math import comb

import numpy as np
from scipy.spatial import cKDTree

from drake_vrb.formations import kernels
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


def pair_minimum(coeff_diff, thr, required, tol=1e-10, max_levels=60, windows=8):
    """Branch and bound of ``|d(u)|^2`` over [0, 1] for pair differences ``(P, 3, 11)``.

    Returns ``(pair_min (P,), pair_u (P,), lower_bound)``: each pair's least achieved distance
    (inf if it never comes within ``thr``, an upper bound on the global minimum) with its u, and
    a proven lower bound on the minimum over all pairs (within ``tol`` relative of the least
    ``pair_min``). A pair's conflict status (below ``required``) is always decided.
    """
    num_pairs = len(coeff_diff)
    edges = np.linspace(0.0, 1.0, windows + 1)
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
        f = np.einsum("pai,paj->pij", control, control).reshape(len(control), -1) @ _PRODUCT  # (E, 21)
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
        f = np.einsum("pai,paj->pij", control, control).reshape(len(control), -1) @ _PRODUCT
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

def window_count(speed, thr):
    """Windows so that the fastest quad moves at most thr / 2 within one (at least 4)."""
    return int(max(4, np.ceil(2.0 * float(speed.max()) / thr)))


def window_candidates_numpy(coeffs, speed, thr, windows):
    """Pairs ``(P, 2)`` (i < j) whose mid-window distance is within ``thr + (V_i + V_j) h / 2``
    on some window (a KD-tree per window; the kernel's twin)."""
    n = len(coeffs)
    h = 1.0 / windows
    mids = (np.arange(windows) + 0.5) * h
    positions = np.einsum("nkm,sm->snk", coeffs, mids[:, None] ** np.arange(coeffs.shape[-1]))
    reach = 0.5 * h * speed
    codes = [np.zeros(0, dtype=np.int64)]
    for p in positions:
        pairs = cKDTree(p).query_pairs(thr + 2 * float(reach.max()), output_type="ndarray").astype(np.int64)
        gap = np.linalg.norm(p[pairs[:, 0]] - p[pairs[:, 1]], axis=1)
        pairs = pairs[gap <= thr + reach[pairs[:, 0]] + reach[pairs[:, 1]]]
        codes.append(np.minimum(pairs[:, 0], pairs[:, 1]) * n + np.maximum(pairs[:, 0], pairs[:, 1]))
    codes = np.unique(np.concatenate(codes))
    return np.stack([codes // n, codes % n], axis=1)


def polynomial_separation(coeffs, required):
    """Exact minimum pairwise distance of quads on polynomials ``(N, 3, 11)`` in u (module doc)."""
    u = np.linspace(0.0, 1.0, 9)
    positions = np.einsum("nkm,sm->snk", coeffs, u[:, None] ** np.arange(coeffs.shape[-1]))
    thr = max(float(required), min(min_pairwise_distance(p)[0] for p in positions))
    speed = speed_bounds(coeffs)
    windows = window_count(speed, thr)
    if compiled.ENABLED:
        pairs = kernels.window_candidates(np.ascontiguousarray(coeffs), speed, thr, windows)
    else:
        pairs = window_candidates_numpy(coeffs, speed, thr, windows)
    return _separation_of_pairs(coeffs, pairs, thr, required)


def layered_straight_separation(coeffs, start, goal, offsets, required, tau):
    """Straight paths plus vertical bumps ``offsets_i (4u(1-u))^5`` (module doc)."""
    thr = max(float(required), _ends_upper_bound(start, goal))
    planar = np.ptp(start[:, 2]) <= 1e-12 and np.ptp(goal[:, 2]) <= 1e-12
    grow = 0.0 if planar else float(np.ptp(offsets))
    pairs = _pairs_within(start, goal, np.sqrt(2.0 * (thr + grow) ** 2 + tau) * (1 + 1e-12) + 1e-12)
    return _separation_of_pairs(coeffs, pairs, thr, required)
