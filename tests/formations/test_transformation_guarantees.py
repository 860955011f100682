"""Transformations against what their docstrings promise: a seeded battery of plans checked by
dense sampling, CAPT's spacing rule, the vertical layering's colouring and orientation, what
counts as a start at rest, the positions, the planning record and the refusal of bad input."""

import time

import numpy as np
import pytest
from scipy.spatial.distance import pdist

from drake_vrb import formations as F
from drake_vrb.formations.transformation import BUMP, greedy_levels, oriented_levels

D = 0.6


def dense_min_separation(transformation, samples=2001):
    """The least pair distance over ``samples`` evenly spaced times (an upper bound)."""
    positions = transformation.positions(np.linspace(0.0, transformation.duration, samples))
    return min(pdist(p).min() for p in positions)


def jittered_lattice(n, spacing, seed):
    """A centred formation of n quads: a jittered planar lattice at ``spacing`` (m), each quad
    at most 10 % of it off its lattice point (so no two closer than 0.8 spacing)."""
    rng = np.random.default_rng(seed)
    side = int(np.ceil(np.sqrt(n)))
    points = np.array([[i, j, 0.0] for i in range(side) for j in range(side)])[rng.permutation(side * side)[:n]]
    points = points * spacing + rng.uniform(-0.1, 0.1, (n, 3)) * spacing * [1, 1, 0]
    return F.Formation(f"lattice {seed}", points - points.mean(axis=0), D)


@pytest.mark.parametrize("seed", range(4))
def test_capt_spacing_gives_straight_collision_free_plans_from_rest(seed):
    """CAPT: formations spaced more than sqrt(2) D apart give straight synchronised plans, no
    layering, that keep D for the whole move (checked densely); the plan's minimum is the
    achieved one and its proof holds."""
    start, target = jittered_lattice(30, 1.8 * D / 0.8, seed), jittered_lattice(30, 1.8 * D / 0.8, seed + 10)
    plan = F.plan_transformation(start, target, 5.0)
    dense = dense_min_separation(plan)
    assert plan.straight and not plan.layer_offsets.any() and plan.planning_info["rounds"] == 0
    assert plan.collision_free and plan.required_separation == D
    assert D <= plan.min_separation_lower_bound <= plan.min_separation <= dense + 1e-12
    assert dense - plan.min_separation < 1e-3


@pytest.mark.parametrize("seed", range(2, 6))
def test_a_plan_from_moving_jets_keeps_the_diameter_or_is_refused(seed):
    """Switching to a new formation mid-transformation (Hermite paths from the moving jets,
    lattices at 0.8 m: most of these need layering): a plan is never returned closer than D
    (checked densely), is C4 at the switch, and ends at rest on the target's slots."""
    a, b, c = (jittered_lattice(24, 0.8, seed + k) for k in (0, 20, 40))
    jets = F.plan_transformation(a, b, 4.0).jet(1.3)
    try:
        plan = F.plan_transformation(jets, c, 3.0)
    except F.TransformationError as error:
        assert "no collision-free plan" in str(error)
        return
    assert dense_min_separation(plan, 4001) >= D - 1e-9 and plan.min_separation_lower_bound >= D * (1 - 1e-9)
    np.testing.assert_allclose(plan.jet(0.0), jets, atol=1e-9)
    np.testing.assert_allclose(plan.jet(3.0)[:, 1:], 0.0, atol=1e-8)
    np.testing.assert_allclose(plan.jet(3.0)[:, 0], c.positions[plan.assignment], atol=1e-9)


def test_positions_are_the_jets_positions_at_any_time():
    """``positions(times)`` is ``jet(t)[:, 0]`` for every t, clamped to [0, duration]."""
    plan = F.plan_transformation(jittered_lattice(12, 1.5, 1), jittered_lattice(12, 1.5, 2), 2.5)
    times = np.array([-1.0, 0.0, 0.4, 1.3, 2.5, 7.0])
    expected = np.array([plan.jet(t)[:, 0] for t in times])
    np.testing.assert_allclose(plan.positions(times), expected, atol=1e-12)
    assert not np.allclose(expected[2], expected[3])


# ------------------------------------------------------------------------- layering

def test_layer_levels_colour_the_conflict_graph_with_the_least_levels():
    """greedy_levels: conflicting quads never share a level, the levels run 0, +1, -1, +2, -2
    as few as the graph needs (a triangle: three, five quads all in conflict: five), quads
    without a conflict stay at 0, and duplicated or reversed pairs change nothing."""
    rng = np.random.default_rng(4)
    for _ in range(20):
        pairs = rng.integers(0, 40, (60, 2))
        pairs = pairs[pairs[:, 0] != pairs[:, 1]]
        levels = greedy_levels(50, pairs)
        assert np.all(levels[pairs[:, 0]] != levels[pairs[:, 1]])
        assert not levels[40:].any()
        again = pairs[rng.random(len(pairs)) < 0.3, ::-1]              # some pairs twice, reversed
        shuffled = np.concatenate([again, pairs])[rng.permutation(len(again) + len(pairs))]
        np.testing.assert_array_equal(greedy_levels(50, shuffled), levels)
    assert sorted(greedy_levels(3, [(0, 1), (1, 2), (0, 2)])) == [-1, 0, 1]
    every = [(i, j) for i in range(5) for j in range(i + 1, 5)]
    assert sorted(greedy_levels(5, every)) == [-2, -1, 0, 1, 2]
    star = greedy_levels(6, [(5, k) for k in range(5)])   # the most-conflicting quad first: level 0
    assert star[5] == 0 and set(star[:5]) == {1}


def test_a_group_is_layered_to_the_side_that_keeps_it_apart():
    """oriented_levels: a quad that passes 0.2 m below another, given a positive level, is
    turned down (raising it would bring them closer), and one passing above is raised."""
    n = 4
    coeffs = np.zeros((n, 3, 11))
    coeffs[:, :, 0] = [[-1.0, 0.0, 0.0], [0.0, -1.0, 0.2], [8.0, 0.0, 0.2], [8.0, -1.0, 0.0]]
    coeffs[:, :, 1] = [[2.0, 0.0, 0.0], [0.0, 2.0, 0.0], [2.0, 0.0, 0.0], [0.0, 2.0, 0.0]]   # crossing at u = 0.5
    pairs = np.array([[0, 1], [2, 3]])
    heights = np.array([0.9, 0.0, 0.9, 0.0])
    oriented = oriented_levels(coeffs, heights, pairs, D)
    assert oriented[0] == -0.9 and oriented[2] == 0.9 and not oriented[[1, 3]].any()
    lowered = coeffs.copy()
    lowered[:, 2] += oriented[:, None] * BUMP
    mid = np.einsum("nkm,m->nk", lowered, 0.5 ** np.arange(11))
    assert np.linalg.norm(mid[0] - mid[1]) > 1.0 and np.linalg.norm(mid[2] - mid[3]) > 1.0


@pytest.mark.parametrize("below", [0.05, -0.05])
def test_a_quad_passing_just_below_or_above_is_turned_to_the_farther_side(below):
    """oriented_levels on a pair whose paths cross with one 5 cm below (or above) the other:
    both sides nearly tie, and the side chosen -- down for the one below, up for the one above
    -- is the one whose least distance (sampled densely: 20001 points of a polynomial path,
    which miss its minimum by far less than the 6 cm between the sides) is the larger."""
    coeffs = np.zeros((2, 3, 11))
    coeffs[:, :, 0] = [[-1.0, 0.0, 0.0], [0.0, -1.0, below]]
    coeffs[:, :, 1] = [[2.0, 0.0, 0.0], [0.0, 2.0, 0.0]]
    u = np.linspace(0.0, 1.0, 20001) ** np.arange(11)[:, None]
    least = {}
    for side in (1.0, -1.0):
        layered = coeffs.copy()
        layered[0, 2] += side * 0.9 * BUMP
        least[side] = np.linalg.norm(np.einsum("km,mt->kt", layered[0] - layered[1], u), axis=0).min()
    farther = -np.sign(below)
    assert least[farther] > least[-farther] + 0.05
    assert oriented_levels(coeffs, np.array([0.9, 0.0]), np.array([[0, 1]]), D)[0] == farther * 0.9


def test_a_layered_plan_is_its_straight_paths_plus_the_reported_bumps():
    """The crossing pair (paths 0.85 D apart at mid-move) is layered: its paths are CAPT's
    straight lines plus ``layer_offsets (4u(1-u))^5`` in z, the record names one conflicting
    pair and at least one round, and the timings are real."""
    a = 0.6 * D
    start = F.Formation("Row", [[-a, 0, 0], [a, 0, 0]], D)
    target = F.Formation("Column", [[0, a, 0], [0, -a, 0]], D)
    clock = time.perf_counter()
    plan = F.plan_transformation(start, target, 3.0)
    wall = time.perf_counter() - clock
    info = plan.planning_info
    assert info["conflicts"] == 1 and info["rounds"] >= 1 and plan.layer_offsets.any()
    assert all(0.0 <= info[key] <= wall for key in ("assign_s", "check_s", "layering_s"))
    u = np.linspace(0.0, 1.0, 101)
    straight = F.plan_transformation(start, target, 3.0, resolve=False, safety_diameter=0.5 * D)
    bump = np.einsum("m,km->k", BUMP, u[:, None] ** np.arange(11))
    expected = straight.positions(u * 3.0)
    expected[:, :, 2] += bump[:, None] * plan.layer_offsets
    # (the bump's monomial coefficients reach 1e4 and cancel near the ends: round-off up to
    # eps sum |BUMP_m| |offset|, 64 times that allowed)
    atol = 64 * np.finfo(float).eps * np.abs(BUMP).sum() * np.abs(plan.layer_offsets).max()
    np.testing.assert_allclose(plan.positions(u * 3.0), expected, rtol=0, atol=atol)
    assert dense_min_separation(plan, 4001) >= D


def test_layers_grow_for_the_quads_still_in_conflict():
    """A switch mid-transformation that takes two rounds of layering (lattices at 0.8 m): the
    levels are 1.5 D high at first, then 1.6 times higher for the quads still in conflict; the
    paths are the Hermite paths plus exactly the reported bumps, and keep D."""
    a, b, c = (jittered_lattice(24, 0.8, 22 + k) for k in (0, 20, 40))
    jets = F.plan_transformation(a, b, 4.0).jet(1.3)
    plan = F.plan_transformation(jets, c, 3.0)
    assert plan.planning_info["rounds"] == 2
    base = F.hermite_coefficients(jets, c.positions[plan.assignment], 3.0)
    expected = base.copy()
    expected[:, 2] += plan.layer_offsets[:, None] * BUMP
    np.testing.assert_allclose(plan.coefficients, expected, rtol=0, atol=1e-12 * np.abs(base).max())
    ratios = np.abs(plan.layer_offsets[plan.layer_offsets != 0]) / (1.5 * D)     # level x growth
    grown = np.abs(ratios / 1.6 - np.round(ratios / 1.6)) < 1e-9
    assert np.all(grown | (np.abs(ratios - np.round(ratios)) < 1e-9)) and grown.any() and not grown.all()
    assert dense_min_separation(plan, 4001) >= D - 1e-9


# ------------------------------------------------------------------------- at rest, bad input

def test_a_start_moving_by_less_than_a_nanometre_counts_as_at_rest():
    """Derivatives that move the path by at most 1e-9 m times the larger formation's extent
    (here the target's, 25 m: the ~1e-12 residuals after a transformation) count as at rest: a
    straight plan; more is a moving start: Hermite paths."""
    start, target = jittered_lattice(9, 4.0, 3), jittered_lattice(9, 25.0, 4)
    extent = max(1.0, np.abs(start.positions).max(), np.abs(target.positions).max())
    jets = start.rest_jets()
    for factor, at_rest in ((0.5, True), (2.0, False)):
        jets[:, 1] = 0.0
        jets[0, 1, 0] = factor * 1e-9 * extent / 4.0            # moves the path by factor nm x extent
        assert F.plan_transformation(jets, target, 4.0).straight == at_rest


@pytest.mark.parametrize("duration", [0.0, -1.0, np.inf, np.nan])
def test_a_duration_that_is_not_positive_and_finite_is_refused(duration):
    formation = jittered_lattice(4, 1.5, 0)
    with pytest.raises(F.TransformationError, match="duration: expected a positive finite number"):
        F.plan_transformation(formation, formation, duration)


def test_start_jets_of_the_wrong_shape_are_refused():
    formation = jittered_lattice(4, 1.5, 0)
    for shape in ((4, 4, 3), (4, 5, 2), (4, 5)):
        with pytest.raises(F.TransformationError, match=r"start jets must have shape \(N, 5, 3\)"):
            F.plan_transformation(np.zeros(shape), formation, 2.0)
