"""CAPT's assignment at any size: minimum total squared distance, with a dual certificate.

``assign_min_sum(start, target)`` -> ``Assignment``: quad i goes to ``target[slot[i]]``.

* Compiled path (``compiled.ENABLED``): Bertsekas' forward auction with epsilon scaling,
  coarse to fine. The problem is subsampled (every ``RATIO``-th point of each set along a
  Z-order curve) down to ``BASE_SIZE`` points; each level's prices start from the coarser
  level's by a c-transform, ``p(y) = max_i (u_i - |x_i - y|^2)``, and its epsilon phases run in
  ``kernels.auction_phase`` (costs from the positions, no N x N matrix; memory O(N k), k =
  ``CANDIDATES``). The
  result is epsilon-optimal: every quad satisfies epsilon-complementary slackness
  ``c_i,slot(i) + p_slot(i) <= min_j (c_ij + p_j) + epsilon`` with the final epsilon
  ``FINAL_EPSILON`` x (median nearest-neighbour distance of the targets)^2, so the total cost is
  within ``N epsilon`` of the optimum.
* Pure path: scipy's ``linear_sum_assignment`` on the dense cost (the exact optimum; cubic time,
  N x N memory). No prices: ``tau`` is infinite.

The certificate. Prices ``p`` with ``tau = max_i (c_i,slot(i) + p_slot(i) - min_j (c_ij + p_j))``
are checked independently of the auction by a full scan (``kernels.least_values``). Adding
that inequality for i over slot(j) and for j over slot(i) gives CAPT's no-swap condition for
EVERY pair: ``(a_i - a_j) . (b_i - b_j) >= -tau`` (b = assigned targets), which is what lets the
collision check of straight paths look only at pairs close at the start or at the end.
"""

import dataclasses

import numpy as np
from scipy.optimize import linear_sum_assignment
from scipy.spatial import cKDTree

from drake_vrb.formations import kernels
from drake_vrb.math import compiled

BASE_SIZE = 500          # the coarsest level of the compiled path
RATIO = 4                # points per level: N, N / 4, N / 16, ... (2, 3, 4, 8 measured: about even)
CANDIDATES = 32          # targets kept per quad between full rebuilds
BLOCK = 64               # targets per spatial block of the rebuild search
EPSILON_FACTOR = 4.0     # epsilon divided by this per phase
FINAL_EPSILON = 1e-4     # x (median target spacing)^2: the final epsilon


@dataclasses.dataclass(frozen=True)
class Assignment:
    """``slot (N,)``: target of each quad; ``cost``: total squared distance (m^2);
    ``prices (N,)`` (m^2) or None; ``tau`` (m^2): the certificate (inf without prices);
    ``epsilon`` (m^2): the auction's final epsilon (0 for the exact solver), ``bids``."""

    slot: np.ndarray
    cost: float
    prices: object
    tau: float
    epsilon: float
    bids: int = 0


def squared_costs(start, target):
    """Dense ``(N, M)`` squared distances (the pure path and the tests only)."""
    delta = start[:, None, :] - target[None, :, :]
    return np.einsum("ijk,ijk->ij", delta, delta)


def morton_order(points, bits=10):
    """Indices sorting ``points`` ``(N, 3)`` along a Z-order curve (space-filling order)."""
    lo, hi = points.min(axis=0), points.max(axis=0)
    q = ((points - lo) / np.maximum(hi - lo, 1e-12) * (2 ** bits - 1)).astype(np.int64)
    key = np.zeros(len(points), dtype=np.int64)
    for b in range(bits):
        for d in range(3):
            key |= ((q[:, d] >> b) & 1) << (3 * b + d)
    return np.argsort(key, kind="stable")


def least_values_numpy(start, target, prices, block=512):
    """``min_j (|x_i - y_j|^2 + p_j)`` per row of ``start``, in blocks of rows (numpy twin)."""
    out = np.empty(len(start))
    for lo in range(0, len(start), block):
        out[lo:lo + block] = (squared_costs(start[lo:lo + block], target) + prices[None]).min(axis=1)
    return out


def certificate(start, target, slot, prices):
    """``tau`` (see module doc) of ``slot`` under ``prices``: a full scan, not the auction's claim."""
    own = np.einsum("ij,ij->i", start - target[slot], start - target[slot]) + prices[slot]
    if compiled.ENABLED:
        best = np.empty(len(start))
        kernels.least_values(start, target, prices, best)
    else:
        best = least_values_numpy(start, target, prices)
    return max(float((own - best).max()), 0.0)


def median_spacing_squared(points):
    """Median nearest-neighbour distance squared of ``points`` (1 for fewer than 2 or all equal)."""
    if len(points) < 2:
        return 1.0
    spacing = float(np.median(cKDTree(points).query(points, k=2)[0][:, 1]) ** 2)
    return spacing if spacing > 0 else 1.0


def _epsilon_phases(start, target, prices, candidates, bound, epsilon, final_epsilon):
    """Run the auction's phases from ``epsilon`` down to ``final_epsilon`` (prices in place).

    The targets are sorted along a Z-order curve (so blocks of ``BLOCK`` consecutive targets
    are compact boxes for the rebuild search), the quads too (locality). ``candidates`` holds
    target indices into ``target`` (-1: none yet, with ``bound`` -inf). Returns (slot, bids).
    """
    n = len(start)
    by_target = morton_order(target)
    by_quad = morton_order(start)
    rank = np.empty(n, dtype=np.int64)
    rank[by_target] = np.arange(n)
    target_sorted = np.ascontiguousarray(target[by_target])
    start_sorted = np.ascontiguousarray(start[by_quad])
    candidates = candidates[by_quad]
    candidates = np.ascontiguousarray(np.where(candidates >= 0, rank[np.maximum(candidates, 0)], -1))
    bound = np.ascontiguousarray(bound[by_quad])
    sorted_prices = np.ascontiguousarray(prices[by_target])
    blocks = np.append(np.arange(0, n, BLOCK), n).astype(np.int64)
    low = np.minimum.reduceat(target_sorted, blocks[:-1], axis=0)
    high = np.maximum.reduceat(target_sorted, blocks[:-1], axis=0)
    box = np.ascontiguousarray(np.concatenate([low, high], axis=1))
    quad_to_target = np.empty(n, dtype=np.int64)
    target_to_quad = np.empty(n, dtype=np.int64)
    bids = 0
    while True:
        slope = _block_slopes(target_sorted, sorted_prices, blocks)
        bids += kernels.auction_phase(start_sorted, target_sorted, sorted_prices, candidates, bound,
                                      float(epsilon), quad_to_target, target_to_quad, blocks, box, slope)
        if epsilon <= final_epsilon:
            break
        epsilon = max(epsilon / EPSILON_FACTOR, final_epsilon)
    prices[by_target] = sorted_prices
    slot = np.empty(n, dtype=np.int64)
    slot[by_quad] = by_target[quad_to_target]
    return slot, bids


def _block_slopes(points, prices, blocks):
    """Least-squares slope ``(B, 3)`` of the prices over each block's points: the plane under
    which the rebuild search bounds the block's prices (any slope is valid; a good one is tight)."""
    sizes = np.diff(blocks)
    owner = np.repeat(np.arange(len(sizes)), sizes)
    centred = points - (np.add.reduceat(points, blocks[:-1], axis=0) / sizes[:, None])[owner]
    centred_prices = prices - (np.add.reduceat(prices, blocks[:-1]) / sizes)[owner]
    normal = np.zeros((len(sizes), 3, 3))
    np.add.at(normal, owner, centred[:, :, None] * centred[:, None, :])
    rhs = np.zeros((len(sizes), 3))
    np.add.at(rhs, owner, centred * centred_prices[:, None])
    # Regularised: degenerate blocks (all points in a plane or on a line) get a zero slope there.
    scale = np.trace(normal, axis1=1, axis2=2)[:, None, None] + 1e-12
    return np.ascontiguousarray(np.linalg.solve(normal + 1e-9 * scale * np.eye(3), rhs[..., None])[..., 0])


def _auction(start, target, final_epsilon):
    """Coarse-to-fine auction (module doc): ``(slot, prices, bids)``."""
    n = len(start)
    k = min(CANDIDATES, n - 1)
    if n <= BASE_SIZE:
        distance, index = cKDTree(target).query(start, k=k + 1)
        candidates = np.ascontiguousarray(index[:, :k], dtype=np.int64)
        bound = distance[:, k] ** 2 * (1 - 1e-12)  # prices 0: the (k+1)-th squared distance
        span = float(np.ptp(np.concatenate([start, target]), axis=0).max())
        prices = np.zeros(n)
        slot, bids = _epsilon_phases(start, target, prices, candidates, bound,
                                     max(span ** 2 / 4, final_epsilon), final_epsilon)
        return slot, prices, bids
    pick = np.linspace(0, n - 1, n // RATIO).round().astype(int)
    coarse_start = np.ascontiguousarray(start[morton_order(start)[pick]])
    coarse_target = np.ascontiguousarray(target[morton_order(target)[pick]])
    coarse_slot, coarse_prices, bids = _auction(coarse_start, coarse_target, final_epsilon)
    delta = coarse_start - coarse_target[coarse_slot]
    values = np.einsum("ij,ij->i", delta, delta) + coarse_prices[coarse_slot]
    prices = np.empty(n)
    kernels.c_transform(coarse_start, values, target, prices)
    prices -= prices.min()
    # The coarse level's spacing squared: the size of the price errors the fine level corrects.
    first = median_spacing_squared(coarse_target)
    slot, more = _epsilon_phases(start, target, prices, np.full((n, k), -1, dtype=np.int64),
                                 np.full(n, -np.inf), max(first, final_epsilon), final_epsilon)
    return slot, prices, bids + more


def assign_min_sum(start, target):
    """Minimum total squared distance assignment of the rows of ``start`` ``(N, 3)`` to those
    of ``target`` ``(N, 3)`` (module doc). Returns an ``Assignment``."""
    start = np.ascontiguousarray(start, dtype=float)
    target = np.ascontiguousarray(target, dtype=float)
    n = len(start)
    if n == 1:
        return Assignment(np.zeros(1, dtype=np.int64), float(np.sum((start - target) ** 2)),
                          np.zeros(1), 0.0, 0.0)
    if not compiled.ENABLED:
        rows, cols = linear_sum_assignment(squared_costs(start, target))
        slot = np.empty(n, dtype=np.int64)
        slot[rows] = cols
        return Assignment(slot, _total(start, target, slot), None, np.inf, 0.0)
    final_epsilon = FINAL_EPSILON * median_spacing_squared(target)
    slot, prices, bids = _auction(start, target, final_epsilon)
    return Assignment(slot, _total(start, target, slot), prices,
                      certificate(start, target, slot, prices), final_epsilon, bids)


def _total(start, target, slot):
    delta = start - target[slot]
    return float(np.einsum("ij,ij->", delta, delta))
