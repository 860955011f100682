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


def test_sweep_kernel_matches_its_numpy_twin_and_is_complete():
    coeffs = interrupted(n=120, seed=1)
    thr = 1.2
    with compiled.use_kernels(True):
        kernel = S.candidate_pairs(coeffs, thr)
    with compiled.use_kernels(False):
        twin = S.candidate_pairs(coeffs, thr)
    assert {tuple(p) for p in kernel.tolist()} == {tuple(p) for p in twin.tolist()}
    dense = dense_pair_minima(coeffs, 2001)
    close = {(i, j) for i, j in zip(*np.nonzero(np.triu(dense <= thr)))}
    assert close <= {tuple(p) for p in kernel.tolist()}


def test_window_reach_kernel_matches_numpy_and_bounds_the_motion():
    coeffs = interrupted(n=40)
    edges = S.window_edges(coeffs, 0.6)
    accel = S.acceleration_bounds(coeffs)
    for w in (0, len(edges) // 2, len(edges) - 2):
        half, mid = 0.5 * (edges[w + 1] - edges[w]), 0.5 * (edges[w + 1] + edges[w])
        reach = np.empty(len(coeffs))
        check_kernels.window_reach(coeffs, accel, mid, half, reach)
        np.testing.assert_allclose(reach, S.window_reach_numpy(coeffs, accel, mid, half), rtol=1e-12)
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


def test_branch_and_bound_kernel_matches_its_numpy_twin():
    coeffs = interrupted(n=60)
    pairs = np.array([(i, j) for i in range(60) for j in range(i + 1, 60)])
    difference = coeffs[pairs[:, 0]] - coeffs[pairs[:, 1]]
    for thr, required in ((0.6, 0.6), (1.5, 0.6), (np.inf, 0.9)):
        with compiled.use_kernels(True):
            kernel = S.pair_minimum(difference, thr, required)
        with compiled.use_kernels(False):
            twin = S.pair_minimum(difference, thr, required)
        for got, want in ((kernel[0], twin[0]), (kernel[2], twin[2])):
            low = np.minimum(want, required)
            np.testing.assert_allclose(np.minimum(got, required), low, rtol=1e-8)  # same minima below required
        np.testing.assert_array_equal(kernel[0] < required * (1 - 1e-9), twin[0] < required * (1 - 1e-9))
        assert kernel[2] <= kernel[0].min() and abs(kernel[2] - twin[2]) <= 1e-8 * max(twin[2], 1.0)
