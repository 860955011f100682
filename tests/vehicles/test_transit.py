"""Transit planning: the assignment is the minimum, paths keep clear of the cylinders, layers
keep crossing paths apart, and a plan that would bring two vehicles too close is refused."""

import itertools

import numpy as np
import pytest
from scipy.spatial.distance import pdist

from drake_vrb.vehicles.transit import (
    TransitError,
    assign_slots,
    horizontal_path,
    plan_transit,
    segment_distance,
    segment_distances,
)


def test_assignment_is_the_minimum_total_squared_distance():
    rng = np.random.default_rng(1)
    starts, slots = rng.uniform(-5, 5, (6, 3)), rng.uniform(-5, 5, (6, 3))
    assignment = assign_slots(starts, slots)
    best = min(itertools.permutations(range(6)),
               key=lambda perm: sum(np.sum((starts[i] - slots[perm[i]]) ** 2) for i in range(6)))
    np.testing.assert_array_equal(assignment, best)


def test_paths_go_round_inflated_cylinders_and_are_short():
    obstacles = np.array([[0.0, 0.0, 1.0], [4.0, 0.3, 0.5]])
    path = horizontal_path([-5.0, 0.0], [8.0, 0.0], obstacles, margin=0.4)
    dense = np.concatenate([np.linspace(a, b, 200) for a, b in zip(path[:-1], path[1:])])
    clearance = np.linalg.norm(dense[:, None] - obstacles[None, :, :2], axis=2) - obstacles[:, 2]
    assert clearance.min() >= 0.4 - 1e-6
    length = np.linalg.norm(np.diff(path, axis=0), axis=1).sum()
    assert length < 13.0 * 1.08  # close to the straight 13 m
    np.testing.assert_array_equal(horizontal_path([0, 5], [1, 6], obstacles, 0.4), [[0, 5], [1, 6]])
    with pytest.raises(TransitError, match="within 0.40 m of obstacle 0"):
        horizontal_path([0.0, 1.2], [8.0, 0.0], obstacles, 0.4)
    np.testing.assert_allclose(segment_distances(np.array([[0.0, 1.0], [3.0, 0.0]]), np.zeros(2), np.array([2.0, 0])),
                               [1.0, 1.0])
    a, b, c, d = (np.array(v, dtype=float) for v in ([0, 0], [2, 2], [0, 2], [2, 0]))
    assert segment_distance(a, b, c, d) == 0.0  # crossing in their interiors
    assert segment_distance(a, c, d, b) == 2.0  # parallel, 2 m apart


def test_crossing_vehicles_fly_at_different_layers_and_the_plan_holds_its_guarantees():
    # Four vehicles in a row swap ends (all paths cross) and two end in one column, stacked.
    starts = np.array([[0.0, 0, 0], [0, 2, 0], [0, 4, 0], [0, 6, 0]])
    goals = np.array([[5.0, 6, 1.5], [5, 4, 1.5], [5, 2, 1.5], [5, 2, 2.5]])
    plan = plan_transit(starts, goals, np.zeros((0, 3)), separation=0.6, clearance=0.5, layer_base=3.0,
                        layer_spacing=0.75)
    assert len(set(np.round(plan.layers, 6))) >= 3
    # Within the shared goal column the lower slot gets the lower layer.
    assert plan.layers[2] < plan.layers[3]
    p0, v0, _ = plan.sample(0.0)
    p1, v1, _ = plan.sample(plan.duration)
    np.testing.assert_allclose(p0, starts, atol=1e-12)
    np.testing.assert_allclose(p1, goals, atol=1e-12)
    assert np.abs(v0).max() == 0 and np.abs(v1).max() == 0
    separations = [pdist(plan.sample(t)[0]).min() for t in np.linspace(0, plan.duration, 2000)]
    assert min(separations) >= 0.6
    # Velocities are the derivative of positions (the feed-forward is exact).
    t, dt = 0.37 * plan.duration, 1e-5
    numeric = (plan.sample(t + dt)[0] - plan.sample(t - dt)[0]) / (2 * dt)
    np.testing.assert_allclose(plan.sample(t)[1], numeric, atol=1e-6)


def test_a_plan_that_cannot_keep_the_separation_is_refused():
    starts = np.array([[0.0, 0, 0], [0.3, 0, 0]])  # already too close
    with pytest.raises(TransitError, match=r"vehicles 0 and 1 would come 0\.300 m apart"):
        plan_transit(starts, starts + [5, 0, 2], np.zeros((0, 3)), separation=0.6, clearance=0.5, layer_base=3.0,
                     layer_spacing=0.75)
    with pytest.raises(TransitError, match="layer spacing"):
        plan_transit(starts, starts, np.zeros((0, 3)), separation=0.6, clearance=0.5, layer_base=3.0,
                     layer_spacing=0.5)
