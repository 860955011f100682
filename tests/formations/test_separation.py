"""Collision checks: the certificate-pruned straight check equals the all-pairs check, the
curved check's candidate sweep is complete (kernel = numpy twin) and its minimum exact."""

import numpy as np
import pytest
from scipy.spatial.distance import pdist, squareform

from drake_vrb import formations as F
from drake_vrb.formations import check_kernels
from drake_vrb.formations import separation as S
from drake_vrb.formations.assignment import assign_min_sum
from drake_vrb.math import compiled
from drake_vrb.math.checks import RTOL


def conflict_set(separation):
    return {tuple(p) for p in np.sort(separation.conflicts, axis=1).tolist()}


@pytest.mark.parametrize("seed", range(3))
def test_pruned_straight_check_equals_the_all_pairs_check(seed):
    rng = np.random.default_rng(seed)
    start = rng.uniform(-6, 6, (160, 3)) * [1, 1, 0.2]
    target = rng.uniform(-6, 6, (160, 3)) * [1, 1, 0.2]
    assigned = assign_min_sum(start, target)
    goal = target[assigned.slot]
    for required in (0.3, 0.6, 1.0):
        want = S.straight_all_pairs(start, goal, required)
        got = S.straight_pruned(start, goal, required, assigned.tau)
        assert got.distance == pytest.approx(want.distance, rel=1e-12, abs=1e-12)
        assert got.pair == want.pair and got.u == pytest.approx(want.u, abs=1e-9)
        assert conflict_set(got) == conflict_set(want)


def dense_pair_minima(coeffs, samples=4001):
    """Per pair, the least distance over ``samples`` times ``(N, N)`` (independent check)."""
    u = np.linspace(0.0, 1.0, samples)
    positions = np.einsum("nkm,sm->snk", coeffs, u[:, None] ** np.arange(coeffs.shape[-1]))
    best = np.full((len(coeffs), len(coeffs)), np.inf)
    for p in positions:
        np.minimum(best, squareform(pdist(p)), out=best)
    np.fill_diagonal(best, np.inf)
    return best


def interrupted(n=90, at=0.35, seed=0):
    """Hermite paths from the moving jets of a letter transformation to a third letter."""
    a, b, c = (F.from_text(t, n, 1.0, safety_diameter=0.6, method="lattice") for t in "MSL")
    first = F.plan_transformation(a, b, 10.0)
    jets = first.jet(at * 10.0)
    return F.hermite_coefficients(jets, c.positions[assign_min_sum(jets[:, 0], c.positions).slot], 8.0)


@pytest.mark.parametrize("kernels_on", [True, False], ids=["kernel", "numpy"])
def test_curved_check_is_exact_and_reports_every_conflict(kernels_on):
    coeffs = interrupted()
    dense = dense_pair_minima(coeffs)
    with compiled.use_kernels(kernels_on):
        for required in (0.6, 0.9):
            separation, _ = S.polynomial_separation(coeffs, required)
            # The proof, the achieved minimum (at most any sampled distance), within 1e-10 apart.
            assert separation.lower_bound <= separation.distance <= dense.min() + 1e-12
            assert separation.distance - separation.lower_bound <= 1e-9
            assert dense.min() - separation.distance < 1e-4
            i, j = separation.pair
            assert dense[i, j] == pytest.approx(dense.min(), abs=1e-4)
            # Every pair the dense sampling sees below the required separation is a conflict
            # (and a pair reported is not clearly above it).
            seen = {(i, j) for i, j in zip(*np.nonzero(np.triu(dense < required - 1e-4)))}
            assert seen <= conflict_set(separation)
            assert all(dense[i, j] < required + 1e-4 for i, j in conflict_set(separation))


def horner_roundoff(coeffs):
    """Per quad ``(N,)``: a bound on the round-off of evaluating its position or (times the
    window's half width) its velocity at any u in [0, 1] (m): Horner's error <= 2 D eps
    sum_m m |c_m| (D = 10), over three axes; 64 eps times that sum is returned."""
    return 64 * np.finfo(float).eps * np.abs(coeffs * np.arange(1, coeffs.shape[-1] + 1)).sum(axis=(1, 2))


def window_gaps(coeffs, thr, pairs):
    """Per pair ``(P,)``: how far its mid-window distance is from the sweep's test ``thr +
    reach_i + reach_j`` in the window where it is closest to it (m)."""
    edges, accel = S.window_edges(coeffs, thr), S.acceleration_bounds(coeffs)
    gaps = np.full(len(pairs), np.inf)
    for lo, hi in zip(edges[:-1], edges[1:]):
        mid = 0.5 * (lo + hi)
        p = np.einsum("nkm,m->nk", coeffs, mid ** np.arange(coeffs.shape[-1]))
        reach = S.window_reach_numpy(coeffs, accel, mid, 0.5 * (hi - lo))
        distance = np.linalg.norm(p[pairs[:, 0]] - p[pairs[:, 1]], axis=1)
        gaps = np.minimum(gaps, np.abs(distance - thr - reach[pairs[:, 0]] - reach[pairs[:, 1]]))
    return gaps


def test_sweep_kernel_matches_its_numpy_twin_and_is_complete():
    """The kernel (hashed grid, Horner) and the twin (KD-tree, power sums) test the same
    inequality on positions and reaches that differ by round-off (``horner_roundoff``): they may
    disagree only on a pair within that round-off of the test's boundary in some window."""
    coeffs = interrupted(n=120, seed=1)
    thr = 1.2
    with compiled.use_kernels(True):
        kernel = S.candidate_pairs(coeffs, thr)
    with compiled.use_kernels(False):
        twin = S.candidate_pairs(coeffs, thr)
    disputed = np.array(sorted({tuple(p) for p in kernel.tolist()} ^ {tuple(p) for p in twin.tolist()}),
                        dtype=int).reshape(-1, 2)
    roundoff = horner_roundoff(coeffs)
    assert np.all(window_gaps(coeffs, thr, disputed) <= 4 * (roundoff[disputed[:, 0]] + roundoff[disputed[:, 1]]))
    assert len(kernel) > 200
    dense = dense_pair_minima(coeffs, 2001)
    close = {(i, j) for i, j in zip(*np.nonzero(np.triu(dense <= thr)))}
    assert close <= {tuple(p) for p in kernel.tolist()}


def test_window_reach_kernel_matches_numpy_and_bounds_the_motion():
    """Kernel and twin agree to the round-off of the velocity's evaluation (near u = 1 the
    Hermite coefficients, thousands of metres, cancel: a relative tolerance would not hold)."""
    coeffs = interrupted(n=40)
    edges = S.window_edges(coeffs, 0.6)
    accel = S.acceleration_bounds(coeffs)
    for w in (0, len(edges) // 2, len(edges) - 2):
        half, mid = 0.5 * (edges[w + 1] - edges[w]), 0.5 * (edges[w + 1] + edges[w])
        reach = np.empty(len(coeffs))
        check_kernels.window_reach(coeffs, accel, mid, half, reach)
        # Horner against power sums: equal up to the round-off of the velocity (times h)
        assert np.all(np.abs(reach - S.window_reach_numpy(coeffs, accel, mid, half)) <= half * horner_roundoff(coeffs))
        u = np.linspace(edges[w], edges[w + 1], 201)
        path = np.einsum("nkm,sm->snk", coeffs, u[:, None] ** np.arange(11))
        middle = np.einsum("nkm,m->nk", coeffs, mid ** np.arange(11))
        assert np.all(np.linalg.norm(path - middle, axis=2).max(axis=0) <= reach + 1e-12)


def test_layered_recheck_from_a_base_finds_what_a_full_check_finds():
    coeffs = interrupted(n=90)
    required = 0.6
    base, swept = S.polynomial_separation(coeffs, required)
    assert len(base.conflicts)
    levels = F.transformation.greedy_levels(len(coeffs), base.conflicts)
    layered = coeffs.copy()
    layered[:, 2] += (levels * 0.9)[:, None] * F.BUMP
    again, _ = S.polynomial_separation(layered, required, base=swept)
    full, _ = S.polynomial_separation(layered, required)
    assert conflict_set(again) == conflict_set(full)
    if full.distance < swept[2]:  # below the base threshold both are exact
        assert again.distance == pytest.approx(full.distance, abs=1e-9)
    dense = dense_pair_minima(layered, 2001).min()
    assert again.lower_bound <= dense + 1e-12 and again.lower_bound <= again.distance
    with pytest.raises(ValueError, match="differ in z only"):
        S.polynomial_separation(layered + 1.0, required, base=swept)


def test_speed_bound_is_a_bound():
    rng = np.random.default_rng(3)
    coeffs = rng.normal(size=(8, 3, 11))
    bound = S.speed_bounds(coeffs)
    u = np.linspace(0, 1, 5001)
    velocity = np.einsum("nkm,sm->snk", coeffs[..., 1:] * np.arange(1, 11), u[:, None] ** np.arange(10))
    sampled = np.linalg.norm(velocity, axis=2).max(axis=0)
    assert np.all(bound >= sampled - 1e-12) and np.all(bound < 20 * sampled)


def squared_distance_roundoff(difference, windows=8):
    """Per pair ``(P,)``: how far round-off can move the branch and bound's values of |d|^2
    (m^2). Each control point is a sum of 11 products of monomial coefficients with window
    matrix entries in [0, 1] (error <= 11 eps S, S the largest sum of |coefficients| of an
    axis), de Casteljau halving only averages, and each Bernstein value of |d|^2 sums 21
    weighted products of control points (each <= B, the largest on the first windows): the
    error is below ~eps (22 S B + 21 B^2); 64 eps (S B + B^2) is returned."""
    edges = np.linspace(0.0, 1.0, windows + 1)
    control = np.concatenate([difference @ S._window_matrix(lo, hi).T for lo, hi in zip(edges[:-1], edges[1:])],
                             axis=-1)
    largest, total = np.abs(control).max(axis=(1, 2)), np.abs(difference).sum(axis=2).max(axis=1)
    return 64 * np.finfo(float).eps * (total * largest + largest ** 2)


def squared_distance_at(difference, u):
    """``|d_p(u_p)|^2`` of pair differences ``(P, 3, 11)`` at ``u`` ``(P,)`` (Horner)."""
    value = difference[..., -1]
    for m in range(difference.shape[-1] - 2, -1, -1):
        value = value * u[:, None] + difference[..., m]
    return (value * value).sum(axis=1)


@pytest.mark.parametrize("kernels_on", [True, False], ids=["kernel", "numpy"])
def test_branch_and_bound_keeps_its_guarantees(kernels_on):
    """What ``pair_minimum`` promises, on both paths: each pair's value is achieved, the lower
    bound is proven and within ``tol thr^2`` of the least value, and a pair not reported below
    ``required`` does not come below it.

    Tolerances: ``atol = tol thr^2`` is the algorithm's own stopping rule (tol = 1e-10), plus
    round-off (``squared_distance_roundoff``; for the global bounds that of the pairs within
    thr + 0.1 m: a farther pair's boxes stay above thr^2 by far more than their round-off).
    The dense sampling is an upper bound of each pair's true minimum."""
    coeffs = interrupted(n=60)
    pairs = np.array([(i, j) for i in range(60) for j in range(i + 1, 60)])
    difference = coeffs[pairs[:, 0]] - coeffs[pairs[:, 1]]
    dense = dense_pair_minima(coeffs, 2001)[pairs[:, 0], pairs[:, 1]]
    roundoff = squared_distance_roundoff(difference)
    with compiled.use_kernels(kernels_on):
        for thr, required in ((0.6, 0.6), (1.5, 0.6), (1.2, 0.9)):
            pair_min, pair_u, lower = S.pair_minimum(difference, thr, required)
            atol = 1e-10 * thr ** 2
            assert np.all(np.abs(pair_min ** 2 - squared_distance_at(difference, pair_u)) <= roundoff)  # achieved
            best = pair_min.min()
            near = dense < thr + 0.1
            assert roundoff.max() < 0.01 * ((thr + 0.1) ** 2 - thr ** 2)
            slack = roundoff[near].max()
            assert lower ** 2 <= dense.min() ** 2 + slack and lower <= best                      # proven
            assert lower ** 2 >= min(best, thr) ** 2 - atol - slack                              # tight
            req2 = (required * (1 - RTOL)) ** 2
            clear = pair_min >= required * (1 - RTOL)                                            # status decided
            assert np.all(dense[clear] ** 2 >= req2 - atol - roundoff[clear])
            assert (~clear).sum() >= 5 and clear.sum() > 1000
    with pytest.raises(ValueError, match="finite threshold"):
        S.pair_minimum(difference, np.inf, 0.9)


def test_branch_and_bound_kernel_agrees_with_its_numpy_twin_where_both_are_exact():
    """The compiled branch and bound (depth first, pair by pair) and its numpy twin (level by
    level) refine different boxes, so a pair that neither holds the minimum nor sits near
    ``required`` keeps whatever achieved value its path stopped at (here three tied pairs at
    0.5303 m: refined by the kernel before the 0.5063 m minimum was found, not by the twin).
    What both prove agrees: the least distance (each within ``tol thr^2`` of the true minimum,
    so within that of each other) and every pair's conflict status, except a pair whose
    achieved value lies within ``tol thr^2`` of ``required``, which either may call a conflict.
    """
    coeffs = interrupted(n=60)
    pairs = np.array([(i, j) for i in range(60) for j in range(i + 1, 60)])
    difference = coeffs[pairs[:, 0]] - coeffs[pairs[:, 1]]
    each = squared_distance_roundoff(difference)
    dense = dense_pair_minima(coeffs, 2001)[pairs[:, 0], pairs[:, 1]]
    for thr, required in ((0.6, 0.6), (1.5, 0.6), (1.2, 0.9)):
        roundoff = each[dense < thr + 0.1].max()   # (as in the test above)
        with compiled.use_kernels(True):
            kernel = S.pair_minimum(difference, thr, required)
        with compiled.use_kernels(False):
            twin = S.pair_minimum(difference, thr, required)
        atol = 1e-10 * thr ** 2
        assert abs(kernel[0].min() ** 2 - twin[0].min() ** 2) <= atol + roundoff
        assert abs(kernel[2] ** 2 - twin[2] ** 2) <= atol + roundoff
        req2 = (required * (1 - RTOL)) ** 2
        conflict_k, conflict_t = kernel[0] < required * (1 - RTOL), twin[0] < required * (1 - RTOL)
        disputed = conflict_k != conflict_t
        assert np.all(np.minimum(kernel[0], twin[0])[disputed] ** 2 >= req2 - atol - roundoff)
        assert conflict_k.sum() >= 5


@pytest.mark.parametrize("kernels_on", [True, False], ids=["kernel", "numpy"])
def test_branch_and_bound_reads_any_array_and_no_pairs(kernels_on):
    """``pair_minimum`` takes any float array (a strided view: the same values, so the same
    result exactly) and no pairs at all (nothing achieved, nothing to bound)."""
    coeffs = interrupted(n=20)
    pairs = np.array([(i, j) for i in range(20) for j in range(i + 1, 20)])
    difference = np.zeros((len(pairs), 3, 22))[..., ::2]             # a strided view ...
    difference[...] = coeffs[pairs[:, 0]] - coeffs[pairs[:, 1]]
    with compiled.use_kernels(kernels_on):
        got = S.pair_minimum(difference, 1.0, 0.6)
        want = S.pair_minimum(np.ascontiguousarray(difference), 1.0, 0.6)
        for a, b in zip(got, want):
            np.testing.assert_array_equal(a, b)
        pair_min, pair_u, lower = S.pair_minimum(np.zeros((0, 3, 11)), 1.0, 0.6)
    assert pair_min.shape == pair_u.shape == (0,) and lower == np.inf


def test_a_lone_quad_has_no_closest_pair():
    coeffs = np.zeros((1, 3, 11))
    coeffs[0, :, 0], coeffs[0, 0, 1] = [1.0, 2.0, 3.0], 2.0
    separation, _ = S.polynomial_separation(coeffs, 0.5)
    assert separation.distance == np.inf and separation.pair == (-1, -1) and len(separation.conflicts) == 0


def test_windows_hold_about_half_the_threshold_of_travel():
    """``window_edges``: the 75th-percentile quad's path length (trapezoid rule on 65 speed
    samples, exact for a speed linear in u) over thr / 2 windows, spread half by travel and half
    uniformly in u. One quad at r(u) = 9.75 u^2 m: 9.75 m, so ceil(19.5) = 20 windows for thr =
    1 m (half a window from the rounding up, whatever the round-off); its travel in a window,
    9.75 (u_k+1^2 - u_k^2), is half the even share plus half u's -- up to the
    linear interpolation between the 65 samples (h = 1/64) of that share, 0.5 u^2 + 0.5 u:
    at most h^2 / 8 at each edge."""
    coeffs = np.zeros((1, 3, 11))
    coeffs[0, 0, 2] = 9.75
    edges = S.window_edges(coeffs, 1.0)
    assert len(edges) == 21 and edges[0] == 0.0 and edges[-1] == pytest.approx(1.0, abs=1e-15)
    share = 0.5 * edges ** 2 + 0.5 * edges
    np.testing.assert_allclose(np.diff(share), 1.0 / 20, rtol=0, atol=2 * (1 / 64) ** 2 / 8)


def test_sweep_finds_pairs_a_large_lift_brings_together():
    """Two quads at rest 4 m apart vertically, each of whose paths may rise or sink by 3 m
    (``lift``): they can meet, so both paths list the pair; without the lift neither does."""
    coeffs = np.zeros((2, 3, 11))
    coeffs[1, 2, 0] = 4.0
    for kernels_on in (True, False):
        with compiled.use_kernels(kernels_on):
            assert S.candidate_pairs(coeffs, 1.0, lift=np.array([3.0, 3.0])).tolist() == [[0, 1]]
            assert S.candidate_pairs(coeffs, 1.0).tolist() == []
