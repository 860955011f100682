"""CAPT's assignment at scale: the compiled auction is epsilon-optimal against scipy's exact
linear_sum_assignment, and its certificate (checked by a full scan) bounds every swap."""

import numpy as np
import pytest
from scipy.optimize import linear_sum_assignment

from drake_vrb.formations import assignment as A
from drake_vrb.formations import generators as gen
from drake_vrb.formations import kernels
from drake_vrb.math import compiled


def letter(text, n):
    return gen.text_points(text, n, 1.0, method="lattice")


def optimum(start, target):
    cost = A.squared_costs(start, target)
    rows, cols = linear_sum_assignment(cost)
    return float(cost[rows, cols].sum())


CASES = [  # (label, start, target): lattice letters (many exact ties), 3-D, random, coarse-to-fine
    ("letters", letter("M", 300), letter("S", 300)),
    ("letters coarse to fine", letter("V", 1400), letter("B", 1400)),
    ("grid to sphere", gen.grid_points(400, 1.0), gen.sphere_points(400, 1.0)),
    ("random", np.random.default_rng(0).normal(size=(250, 3)) * 5, np.random.default_rng(1).normal(size=(250, 3)) * 5),
]


@pytest.mark.parametrize("label, start, target", CASES, ids=[c[0] for c in CASES])
def test_auction_is_epsilon_optimal_and_certified(label, start, target):
    result = A.assign_min_sum(start, target)
    n = len(start)
    assert sorted(result.slot.tolist()) == list(range(n))
    best = optimum(start, target)
    assert best - 1e-9 * best <= result.cost <= best + n * result.epsilon
    assert result.epsilon == pytest.approx(A.FINAL_EPSILON * A.median_spacing_squared(target))
    # The certificate: c_i,slot(i) + p_slot(i) <= min_j (c_ij + p_j) + tau for every quad, and so
    # CAPT's no-swap condition (a_i - a_j) . (b_i - b_j) >= -tau for every pair.
    cost = A.squared_costs(start, target)
    own = cost[np.arange(n), result.slot] + result.prices[result.slot]
    assert (own - (cost + result.prices[None]).min(axis=1)).max() <= result.tau + 1e-9
    assert result.tau <= result.epsilon * (1 + 1e-6) + 1e-9
    goal = target[result.slot]
    swap = np.einsum("ijk,ijk->ij", start[:, None] - start[None], goal[:, None] - goal[None])
    assert swap.min() >= -result.tau - 1e-9


def test_certificate_of_a_bad_assignment_is_large():
    rng = np.random.default_rng(4)
    start, target = rng.normal(size=(60, 3)) * 4, rng.normal(size=(60, 3)) * 4
    good = A.assign_min_sum(start, target)
    shuffled = rng.permutation(good.slot)
    assert A.certificate(start, target, shuffled, good.prices) > 100 * good.tau


def test_pure_path_is_scipy_exact_without_certificate():
    start, target = letter("L", 120), letter("S", 120)
    with compiled.use_kernels(False):
        result = A.assign_min_sum(start, target)
    assert result.cost == pytest.approx(optimum(start, target), rel=1e-12)
    assert result.prices is None and result.tau == np.inf and result.epsilon == 0


def test_kernels_match_their_numpy_twins():
    """Each value is one squared distance plus a price (four roundings, values below ~40), then
    an exact min or max: the paths differ by at most a few ulp of 40 (~1e-14); 1e-12 is used."""
    rng = np.random.default_rng(2)
    start, target, prices = rng.normal(size=(70, 3)), rng.normal(size=(90, 3)), rng.uniform(0, 3, 90)
    out = np.empty(70)
    kernels.least_values(start, target, prices, out)
    np.testing.assert_allclose(out, A.least_values_numpy(start, target, prices), rtol=0, atol=1e-12)
    values = rng.uniform(0, 2, 70)
    kernels.c_transform(start, values, target, out := np.empty(90))
    np.testing.assert_allclose(out, (values[:, None] - A.squared_costs(start, target)).max(axis=0), atol=1e-12)


def test_degenerate_sizes_and_coincident_targets():
    one = A.assign_min_sum([[1.0, 2.0, 3.0]], [[0.0, 0.0, 0.0]])
    assert one.slot.tolist() == [0] and one.cost == pytest.approx(14.0)
    two = A.assign_min_sum([[0.0, 0, 0], [1.0, 0, 0]], [[1.1, 0, 0], [0.1, 0, 0]])
    assert two.slot.tolist() == [1, 0]
    start = np.random.default_rng(3).normal(size=(40, 3))
    same = A.assign_min_sum(start, np.zeros((40, 3)))  # every target at one point: all ties
    assert sorted(same.slot.tolist()) == list(range(40))
