"""Clearances against brute force on random swarms."""

import numpy as np

from drake_vrb.geometry.flight_volume import FenceZone, FlightVolume
from drake_vrb.geometry.shapes import ShapeSpec
from drake_vrb.geometry.world import World
from drake_vrb.monitoring.clearance import (
    ClearanceMonitor,
    SeparationCache,
    clearance_metrics,
    min_pairwise_separation,
    rigid_fit_residual,
)


def brute_force(positions, obstacles, quad_radius):
    T, N, _ = positions.shape
    clearance = np.array([[np.hypot(*(positions[k, i, :2] - o[:2])) - o[2] - quad_radius
                           for i in range(N) for o in obstacles] for k in range(T)])
    separation = np.array([min(np.linalg.norm(positions[k, i] - positions[k, j])
                               for i in range(N) for j in range(i + 1, N)) for k in range(T)])
    pairs = sum(np.linalg.norm(positions[k, i] - positions[k, j]) < 2 * quad_radius
                for k in range(T) for i in range(N) for j in range(i + 1, N))
    return clearance, separation, int((clearance < 0).sum()) + int(pairs)


def test_clearance_metrics_equal_brute_force():
    rng = np.random.default_rng(3)
    positions = rng.uniform(-4, 4, size=(7, 30, 3))
    obstacles = np.array([[0.5, -1.0, 0.7], [2.0, 2.5, 0.3]])
    metrics = clearance_metrics(np.arange(7.0), positions, obstacles, 0.2)
    clearance, separation, collisions = brute_force(positions, obstacles, 0.2)
    assert np.isclose(metrics["min_obstacle_clearance"], clearance.min())
    np.testing.assert_allclose(metrics["clearance_series"], clearance.min(axis=1))
    np.testing.assert_allclose(metrics["separation_series"], separation)
    assert metrics["collisions"] == collisions > 0


def test_min_pairwise_separation_names_the_pair():
    positions = np.array([[0, 0, 0], [5, 0, 0], [5.3, 0.4, 0], [-3, 2, 1.0]])
    distance, pair = min_pairwise_separation(positions)
    assert np.isclose(distance, 0.5) and sorted(pair) == [1, 2]


def test_clearance_monitor_matches_the_pure_function():
    rng = np.random.default_rng(4)
    positions = rng.uniform(-3, 3, size=(12, 3))
    state = np.zeros((12, 12))
    state[:, :3] = positions
    obstacles = np.array([[0.0, 0.0, 0.5]])
    monitor = ClearanceMonitor(12, obstacles, 0.25)
    context = monitor.CreateDefaultContext()
    monitor.GetInputPort("state").FixValue(context, state.reshape(-1))
    value = monitor.GetOutputPort("clearance").Eval(context)
    metrics = clearance_metrics([0.0], positions[None], obstacles, 0.25)
    np.testing.assert_allclose(value, [metrics["min_obstacle_clearance"], metrics["min_separation"]])
    distances = monitor.GetOutputPort("obstacle_distances").Eval(context)
    np.testing.assert_allclose(distances, np.hypot(positions[:, 0], positions[:, 1]) - 0.5)


def test_running_counts_match_the_samples():
    """The monitor's running totals are its samples' figures summed (4 samples of one state),
    with a cylinder, a box, the ground and a fence whose edge some quads are beyond."""
    from pydrake.systems.analysis import Simulator
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.primitives import ConstantVectorSource

    rng = np.random.default_rng(5)
    state = np.zeros((20, 12))
    state[:, :3] = rng.uniform(-2, 2, size=(20, 3))
    obstacles = np.array([[0.0, 0.0, 0.6]])
    volume = FlightVolume(inclusion=FenceZone(polygon=[[-1.5, -5.0], [5.0, -5.0], [5.0, 5.0], [-1.5, 5.0]]))
    box = ShapeSpec("box", np.array([1.0, 1.0, 1.0]), np.eye(3), np.array([0.8, 0.8, 0.8]))
    world = World.make(obstacles, [box], volume)
    builder = DiagramBuilder()
    source = builder.AddSystem(ConstantVectorSource(state.reshape(-1)))
    monitor = builder.AddSystem(ClearanceMonitor(20, world, 0.2, period=0.25))
    builder.Connect(source.get_output_port(), monitor.GetInputPort("state"))
    simulator = Simulator(builder.Build())
    simulator.AdvanceTo(1.0)  # updates at 0, 0.25, 0.5, 0.75 (the one at 1.0 comes with the next step)
    counts = monitor.GetOutputPort("collision_counts").Eval(monitor.GetMyContextFromRoot(simulator.get_context()))
    metrics = clearance_metrics([0.0], state[None, :, :3], obstacles, 0.2,
                                (world.general_table, world.groups[len(obstacles):]))
    np.testing.assert_allclose(counts, [metrics["min_obstacle_clearance"], metrics["min_separation"],
                                        4 * metrics["obstacle_collisions"], 4 * metrics["quad_collisions"],
                                        metrics["min_volume_clearance"], 4 * metrics["ground_contacts"],
                                        4 * metrics["fence_breaches"]])
    z, x = state[:, 2], state[:, 0]
    assert metrics["ground_contacts"] == np.count_nonzero(z < 0.2) > 0       # body below z = 0
    assert metrics["fence_breaches"] == np.count_nonzero(x < -1.5) > 0       # centre beyond the fence
    inside_box = np.all(np.abs(state[:, :3] - 1.0) < 0.4 + 0.2, axis=1)
    assert metrics["obstacle_collisions"] >= np.count_nonzero(inside_box)
    assert metrics["collisions"] > 0


def rotation_z(angle):
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def test_rigid_fit_residual_ignores_rigid_motion(kernels):
    rng = np.random.default_rng(6)
    anchor = rng.uniform(-20, 20, size=(300, 3))
    moved = anchor @ rotation_z(0.7).T + [40.0, -3.0, 2.0]
    assert rigid_fit_residual(anchor, moved) < 1e-9
    moved[17] += [0.0, 0.3, 0.4]
    assert 0.3 < rigid_fit_residual(anchor, moved) <= 0.5 + 1e-12


def test_separation_cache_equals_a_fresh_search_every_sample(kernels):
    """A lattice formation flying, turning, breathing and with two quads meeting: the cached
    minimum, pair and contact count equal a KD-tree search per sample, and the tree is
    rebuilt only a few times. Both take the norm of the same difference (a few ulp apart:
    rtol 1e-14 is ~45 ulp); with 5 cm of noise on the lattice, distinct pairs' distances lie
    ~1e-4 m apart, so the closest pair and the contacts are decided far from round-off."""
    rng = np.random.default_rng(7)
    grid = np.stack(np.meshgrid(np.arange(20.0), np.arange(15.0), [0.0], indexing="ij"), -1).reshape(-1, 3)
    grid += rng.normal(scale=0.05, size=grid.shape)
    cache = SeparationCache(contact=0.45)
    rebuilt = 0
    for k in range(200):
        t = k / 32
        points = grid * (1.0 + 0.02 * np.sin(t)) @ rotation_z(0.4 * t).T + [2.0 * t, 0.0, 3.0]
        points[5] += (points[6] - points[5]) * min(0.8, t / 5.0)  # quad 5 flies into quad 6
        builds = cache.builds
        separation, pair, contacts = cache.update(points)
        rebuilt += cache.builds - builds
        expected, expected_pair = min_pairwise_separation(points)
        assert np.isclose(separation, expected, rtol=1e-14, atol=1e-14)
        assert sorted(pair) == sorted(expected_pair)
        metrics = clearance_metrics([t], points[None], np.zeros((0, 3)), 0.225)
        assert contacts == metrics["quad_collisions"]
    assert metrics["quad_collisions"] >= 1 and rebuilt < 40
