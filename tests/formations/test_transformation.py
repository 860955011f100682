"""Transformations (Def. 4): optimal assignment, C4 jets, exact collision checks, layering."""

import itertools

import numpy as np
import pytest
from scipy.optimize import linear_sum_assignment
from scipy.spatial.distance import pdist

from drake_vrb import formations as F


def dense_min_separation(transformation, samples=20001):
    """Independent check: min pairwise distance over `samples` evenly spaced times."""
    times = np.linspace(0.0, transformation.duration, samples)
    best = np.inf
    for chunk in np.array_split(times, max(1, samples // 500)):
        p = transformation.positions(chunk)
        for frame in p:
            best = min(best, pdist(frame).min())
    return best


def assert_jets_match_finite_differences(transformation, times):
    h = 1e-4 * transformation.duration
    for t in times:
        jet = transformation.jet(t)
        plus, minus = transformation.jet(t + h), transformation.jet(t - h)
        for k in range(4):
            numeric = (plus[:, k] - minus[:, k]) / (2 * h)
            scale = max(1.0, np.abs(jet[:, k + 1]).max())
            np.testing.assert_allclose(numeric, jet[:, k + 1], atol=1e-5 * scale,
                                       err_msg=f"derivative {k + 1} at t={t}")


# ----------------------------------------------------------------------------------- transformations

def test_assignment_is_optimal(five):
    for (a, b), t in five.transformations().items():
        start, goal = five[a].positions, five[b].positions
        cost = ((start[:, None] - goal[None]) ** 2).sum(-1)
        r, c = linear_sum_assignment(cost)
        assert np.isclose(cost[np.arange(5), t.assignment].sum(), cost[r, c].sum())
        brute = min(cost[np.arange(5), list(p)].sum() for p in itertools.permutations(range(5)))
        assert np.isclose(cost[np.arange(5), t.assignment].sum(), brute)
        assert sorted(t.assignment) == list(range(5))
        np.testing.assert_allclose(t.target_positions, goal[t.assignment], atol=1e-12)


def test_rest_to_rest_endpoints(five):
    t = five.transformation("Pentagon", "Pyramid")
    for time, positions in ((0.0, five["Pentagon"].positions), (t.duration, t.target_positions)):
        jet = t.jet(time)
        np.testing.assert_allclose(jet[:, 0], positions, atol=1e-12)
        np.testing.assert_allclose(jet[:, 1:], 0.0, atol=1e-9)
    np.testing.assert_array_equal(t.jet(-3.0), t.jet(0.0))
    np.testing.assert_array_equal(t.jet(t.duration + 3.0), t.jet(t.duration))
    # straight synchronised lines: every quad is on its segment, same fraction of the way
    mid = t.jet(0.37 * t.duration)[:, 0]
    travel = t.target_positions - t.start_positions
    fraction = (mid - t.start_positions) / np.where(np.abs(travel) > 1e-6, travel, np.nan)
    assert np.nanstd(fraction) < 1e-12 and t.straight


def test_jets_match_finite_differences(five):
    t = five.transformation("Line", "Pyramid")
    assert_jets_match_finite_differences(t, np.linspace(0.05, 0.95, 7) * t.duration)


def test_smoothstep_has_zero_end_derivatives():
    poly = np.polynomial.Polynomial(F.SMOOTHSTEP)
    assert poly(0) == 0 and poly(1) == 1
    for k in range(1, 5):
        assert abs(poly.deriv(k)(0)) < 1e-12 and abs(poly.deriv(k)(1)) < 1e-9
    bump = np.polynomial.Polynomial(F.BUMP)
    for k in range(0, 5):
        assert abs(bump.deriv(k)(0)) < 1e-9 and abs(bump.deriv(k)(1)) < 1e-9
    assert np.isclose(bump(0.5), 1.0)


def test_reported_min_separation_matches_dense_sampling(five, msl):
    for t in five.transformations().values():
        dense = dense_min_separation(t, 4001)
        assert t.min_separation <= dense + 1e-12
        assert dense - t.min_separation < 1e-4
        assert t.min_separation >= five.safety_diameter
    t = msl.transformation("S", "L")
    dense = dense_min_separation(t, 2001)
    assert t.min_separation <= dense + 1e-12 and dense - t.min_separation < 1e-3
    # the reported pair and time are where that distance happens
    i, j = t.min_separation_pair
    p = t.jet(t.min_separation_time)[:, 0]
    assert np.isclose(np.linalg.norm(p[i] - p[j]), t.min_separation, atol=1e-6)


def crossing_pair(d):
    """Two quads 1.2 d apart whose optimal straight paths cross at 1.2 d / sqrt(2) = 0.85 d.

    Safety diameter d; the swap is CAPT-optimal (both assignments cost the same, the solver's
    choice crosses or not; either way the paths pass 0.85 d apart at mid-move).
    """
    a = 0.6 * d
    start = F.Formation("Row", [[-a, 0, 0], [a, 0, 0]], d)
    target = F.Formation("Column", [[0, a, 0], [0, -a, 0]], d)
    return start, target


def test_crossing_case_is_resolved_by_layering():
    start, target = crossing_pair(1.0)
    t = F.plan_transformation(start, target, 3.0)
    assert np.count_nonzero(t.layer_offsets) >= 1 and not t.straight
    dense = dense_min_separation(t, 20001)
    assert dense >= 1.0 and abs(dense - t.min_separation) < 1e-6
    assert t.min_separation_lower_bound <= t.min_separation
    for time in (0.0, t.duration):  # layering keeps the endpoints at rest
        np.testing.assert_allclose(t.jet(time)[:, 1:], 0.0, atol=1e-9)
    np.testing.assert_allclose(t.jet(t.duration)[:, 0], t.target_positions, atol=1e-12)
    assert_jets_match_finite_differences(t, [0.4, 1.5, 2.2])


def test_crossing_case_without_resolution_is_rejected():
    start, target = crossing_pair(1.0)
    with pytest.raises(F.TransformationError,
                       match=r"Row -> Column: no collision-free plan with straight synchronised paths: "
                             r"quads 0 and 1 come 0.8485 m apart at t = 1.5 s of 3 s \(required 1 m\)"):
        F.plan_transformation(start, target, 3.0, resolve=False)


def test_unresolvable_case_is_rejected():
    # Spacing equal to the safety diameter: quads must arrive touching while approaching each
    # other, which no vertical layering (zero at the ends) can fix.
    pentagon, line = F.polygon(5, 1.2), F.line(5, 1.2)
    with pytest.raises(F.TransformationError, match=r"after 6 round\(s\) of vertical layering: quads \d+ and \d+ come"):
        F.plan_transformation(pentagon, line, 4.0)
    jets = np.zeros((2, 5, 3))
    jets[1, 0, 0] = 0.5
    with pytest.raises(F.TransformationError, match="quads 0 and 1 are already 0.5 m apart"):
        F.plan_transformation(jets, crossing_pair(1.0)[1], 2.0)


def test_hermite_from_rest_is_the_smoothstep():
    rng = np.random.default_rng(1)
    a, b = rng.normal(size=(4, 3)), rng.normal(size=(4, 3))
    jets = np.zeros((4, 5, 3))
    jets[:, 0] = a
    coeffs = F.hermite_coefficients(jets, b, 2.5)
    expected = a[..., None] * (np.arange(11) == 0) + (b - a)[..., None] * np.pad(F.SMOOTHSTEP, (0, 1))
    np.testing.assert_allclose(coeffs, expected, atol=1e-9)


def test_interrupted_transformation_is_c4_at_the_switch(five):
    first = five.transformation("Line", "Pentagon")
    switch = 1.7
    jets = first.jet(switch)
    assert np.abs(jets[:, 1]).max() > 0.1  # really moving at the switch
    second = F.plan_transformation(jets, five["Pyramid"], 3.0)
    np.testing.assert_allclose(second.jet(0.0), jets, atol=1e-9)  # derivatives 0..4 continuous
    np.testing.assert_allclose(second.jet(3.0)[:, 1:], 0.0, atol=1e-8)
    np.testing.assert_allclose(second.jet(3.0)[:, 0], five["Pyramid"].positions[second.assignment], atol=1e-9)
    assert_jets_match_finite_differences(second, [0.2, 1.1, 2.6])
    dense = dense_min_separation(second, 20001)
    assert second.min_separation <= dense + 1e-12 and dense - second.min_separation < 1e-6
    assert second.min_separation_lower_bound <= second.min_separation


def test_interrupted_large_swarm_check_matches_dense_sampling():
    start, target = F.grid(60, 1.0, safety_diameter=0.6), F.circle(60, spacing=1.0, safety_diameter=0.6)
    first = F.plan_transformation(start, target, 6.0)
    jets = first.jet(2.0)
    second = F.plan_transformation(jets, F.sphere(60, 1.0, safety_diameter=0.6), 5.0)
    dense = dense_min_separation(second, 8001)
    assert second.min_separation_lower_bound >= 0.6
    # The proof holds and the reported distance is achieved; both are the exact minimum unless
    # the layered re-check found every pair beyond its threshold (then the closest sampled pair).
    assert second.min_separation_lower_bound <= dense + 1e-12 <= second.min_separation + 2e-12
    if second.min_separation_lower_bound < second.min_separation - 1e-9:
        assert second.planning_info["rounds"] > 0
    else:
        assert dense - second.min_separation < 1e-4
