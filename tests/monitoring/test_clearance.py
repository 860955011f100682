"""Clearances against brute force on random swarms."""

import numpy as np

from drake_vrb.monitoring.clearance import ClearanceMonitor, clearance_metrics, min_pairwise_separation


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
    from pydrake.systems.analysis import Simulator
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.primitives import ConstantVectorSource

    rng = np.random.default_rng(5)
    state = np.zeros((20, 12))
    state[:, :3] = rng.uniform(-2, 2, size=(20, 3))
    obstacles = np.array([[0.0, 0.0, 0.6]])
    builder = DiagramBuilder()
    source = builder.AddSystem(ConstantVectorSource(state.reshape(-1)))
    monitor = builder.AddSystem(ClearanceMonitor(20, obstacles, 0.2, period=0.25))
    builder.Connect(source.get_output_port(), monitor.GetInputPort("state"))
    simulator = Simulator(builder.Build())
    simulator.AdvanceTo(1.0)  # updates at 0, 0.25, 0.5, 0.75 (the one at 1.0 comes with the next step)
    counts = monitor.GetOutputPort("collision_counts").Eval(monitor.GetMyContextFromRoot(simulator.get_context()))
    metrics = clearance_metrics([0.0], state[None, :, :3], obstacles, 0.2)
    np.testing.assert_allclose(counts, [metrics["min_obstacle_clearance"], metrics["min_separation"],
                                        4 * metrics["obstacle_collisions"], 4 * metrics["quad_collisions"]])
    assert metrics["collisions"] > 0
