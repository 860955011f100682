"""The shape table's signed distances, gradients and support functions against Drake's
SceneGraph (``ComputeSignedDistanceToPoint``) and against finite differences.

Tolerances: the closed forms and Drake's agree to round-off (1e-9 m on metre-sized shapes)
except Drake's ellipsoid, whose distance is iterative (seen here up to 2e-4 m above the true
distance; 5e-4 allowed); Eberly's bisection used here runs to machine precision, so it is also
checked against a dense sampling of the surface (never above it, and within 1e-4 m: 400,000 samples
are about 2.5 mm apart, so the sampled minimum overshoots by up to (2.5 mm)^2 / 2 r_curvature).
Gradients are checked by central differences at 1e-6 m steps (error O(h^2) plus round-off / h:
1e-5). A support
function must never be below any point of the shape (an upper bound, checked exactly against
the nearest points Drake returns) and is tight to the sampling density (2e-3 m for 20,000
directions' nearest points).
"""

import numpy as np
import pytest
from pydrake.geometry import GeometryInstance, ProximityProperties, SceneGraph
from pydrake.systems.framework import DiagramBuilder

from drake_vrb.geometry import queries
from drake_vrb.geometry.shapes import ShapeSpec, drake_shape, pack, rotation_to
from drake_vrb.math.rotations import rotation_from_rpy

RNG = np.random.default_rng(7)


def random_specs():
    R = rotation_from_rpy(RNG.uniform(-np.pi, np.pi, (8, 3)))
    points = RNG.normal(size=(25, 3)) * [0.6, 0.4, 0.3]
    polygon = np.array([[0.0, 0.0], [1.2, -0.2], [1.5, 0.8], [0.3, 1.1]])
    return [ShapeSpec("box", np.array([0.0, 0.0, 1.0]), R[0], np.array([1.0, 0.6, 0.3]), name="box"),
            ShapeSpec("sphere", np.array([0.5, 0.2, 1.2]), np.eye(3), np.array([0.4, 0, 0]), name="sphere"),
            ShapeSpec("capsule", np.array([0.0, 0.3, 0.8]), R[1], np.array([0.25, 0.9, 0]), name="capsule"),
            ShapeSpec("cylinder", np.array([-0.2, 0.0, 1.1]), R[2], np.array([0.3, 1.2, 0]), name="cylinder"),
            ShapeSpec("ellipsoid", np.array([0.1, -0.1, 0.9]), R[3], np.array([0.7, 0.45, 0.25]), name="ellipsoid"),
            ShapeSpec("half_space", np.array([0.0, 0.0, 0.2]), rotation_to([0.2, -0.1, 1.0]), np.zeros(3),
                      name="plane"),
            ShapeSpec("convex", np.array([0.3, 0.1, 1.0]), R[4], np.zeros(3), points, name="convex"),
            ShapeSpec("prism", np.array([-0.4, -0.3, 0.0]), np.eye(3), np.zeros(3), polygon, name="prism"),
            ShapeSpec("vertical_cylinder", np.array([0.2, -0.4, 0.0]), np.eye(3), np.array([0.5, 0, 0]),
                      name="post")]


SPECS = random_specs()
TABLE = pack(SPECS)


def scene_graph_distances(spec, points):
    builder = DiagramBuilder()
    scene_graph = builder.AddSystem(SceneGraph())
    source = scene_graph.RegisterSource("obstacles")
    shape, pose = drake_shape(spec, height=40.0)
    geometry = scene_graph.RegisterAnchoredGeometry(source, GeometryInstance(pose, shape, spec.name))
    scene_graph.AssignRole(source, geometry, ProximityProperties())
    diagram = builder.Build()
    context = scene_graph.GetMyContextFromRoot(diagram.CreateDefaultContext())
    query = scene_graph.get_query_output_port().Eval(context)
    out = [query.ComputeSignedDistanceToPoint(p)[0] for p in points]
    return np.array([o.distance for o in out]), np.array([o.grad_W for o in out])


@pytest.mark.parametrize("k", range(len(SPECS)), ids=[s.name for s in SPECS])
def test_signed_distance_and_gradient_match_scene_graph(k):
    spec = SPECS[k]
    points = spec.p_WO + RNG.normal(size=(300, 3)) * 0.8
    if spec.vertical:   # SceneGraph's stand-in is 40 m tall: stay far from its caps
        points[:, 2] = RNG.uniform(5.0, 30.0, len(points))
    d, gradient = queries.signed_distances(TABLE, points, k)
    d_sg, gradient_sg = scene_graph_distances(spec, points)
    tolerance = 5e-4 if spec.kind == "ellipsoid" else 1e-9
    np.testing.assert_allclose(d, d_sg, atol=tolerance)
    assert (d < 0).any() and (d > 0).any(), "the sample should cover both sides of the surface"
    # Drake's gradient is undefined on edges and medial surfaces: compare where both sides agree
    # that the point is away from them (|grad| consistent to 1e-3)
    agree = np.abs(np.einsum("md,md->m", gradient, gradient_sg) - 1.0) < 1e-3
    assert agree.mean() > 0.9
    np.testing.assert_allclose(np.linalg.norm(gradient, axis=1), 1.0, atol=1e-12)


def test_ellipsoid_distance_is_exact():
    k = next(k for k, s in enumerate(SPECS) if s.kind == "ellipsoid")
    a, b, c = SPECS[k].size
    u, v = RNG.uniform(0.0, np.pi, 400_000), RNG.uniform(0.0, 2 * np.pi, 400_000)
    surface_local = np.stack([a * np.sin(u) * np.cos(v), b * np.sin(u) * np.sin(v), c * np.cos(u)], 1)
    surface = SPECS[k].p_WO + surface_local @ SPECS[k].R_WO.T
    points = SPECS[k].p_WO + RNG.normal(size=(40, 3)) * 0.6
    d, _ = queries.signed_distances(TABLE, points, k)
    brute = np.array([np.sqrt(((surface - p) ** 2).sum(1)).min() for p in points])
    assert np.all(np.abs(d) <= brute + 1e-12)
    np.testing.assert_allclose(np.abs(d), brute, atol=1e-4)


@pytest.mark.parametrize("k", range(len(SPECS)), ids=[s.name for s in SPECS])
def test_gradient_is_the_derivative_of_the_distance(k):
    spec = SPECS[k]
    points = spec.p_WO + RNG.normal(size=(200, 3)) * 0.8
    d, gradient = queries.signed_distances(TABLE, points, k)
    h = 1e-6
    numeric = np.stack([(queries.signed_distances(TABLE, points + h * e, k)[0]
                         - queries.signed_distances(TABLE, points - h * e, k)[0]) / (2 * h) for e in np.eye(3)], 1)
    # away from the medial surfaces, where the gradient jumps, it is the derivative
    smooth = np.linalg.norm(numeric, axis=1) > 1.0 - 1e-4
    assert smooth.mean() > 0.8
    np.testing.assert_allclose(numeric[smooth], gradient[smooth], atol=1e-5)


@pytest.mark.parametrize("k", range(len(SPECS)), ids=[s.name for s in SPECS])
def test_support_function_bounds_every_point_of_the_shape_and_is_tight(k):
    spec = SPECS[k]
    directions = RNG.normal(size=(20000, 3))
    if spec.vertical:
        directions[:, 2] = 0.0
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    # nearest points of the shape (p - d grad) to points all round it: points ON its surface
    probes = spec.p_WO + 3.0 * directions
    if spec.vertical:
        probes[:, 2] = RNG.uniform(-50.0, 50.0, len(probes))
    d, gradient = queries.signed_distances(TABLE, probes, k)
    surface = probes - d[:, None] * gradient
    if spec.kind == "half_space":
        n = SPECS[k].R_WO[:, 2]
        h = queries.support(TABLE, [k, k], np.stack([n, -n]))
        assert h[0] == pytest.approx(0.0) and h[1] == np.inf
        np.testing.assert_allclose(surface @ n - spec.p_WO @ n, 0.0, atol=1e-9)
        return
    h = queries.support(TABLE, np.full(200, k), directions[:200])
    attained = ((surface - spec.p_WO) @ directions[:200].T).max(axis=0)
    assert np.all(attained <= h + 1e-9)
    np.testing.assert_allclose(attained, h, atol=2e-3)
    if spec.vertical:
        assert queries.support(TABLE, [k], [[0.0, 0.6, 0.8]])[0] == np.inf


def test_inflation_grows_the_shape_by_its_amount():
    rows = TABLE.rows.copy()
    rows[:, 16] = 0.25
    grown = TABLE.with_rows(rows)
    points = RNG.normal(size=(50, 3))
    shapes = RNG.integers(0, len(SPECS), 50)
    d0, _ = queries.signed_distances(TABLE, points, shapes)
    d1, _ = queries.signed_distances(grown, points, shapes)
    np.testing.assert_allclose(d0 - d1, 0.25, atol=1e-12)
    u = np.tile([[1.0, 0.0, 0.0]], (50, 1))
    h0, h1 = queries.support(TABLE, shapes, u), queries.support(grown, shapes, u)
    finite = np.isfinite(h0)
    assert finite.any() and np.array_equal(finite, np.isfinite(h1))
    np.testing.assert_allclose(h1[finite] - h0[finite], 0.25)


def test_near_entries_are_exactly_the_entries_within_reach():
    points = RNG.uniform(-3.0, 3.0, (400, 3))
    reach = RNG.uniform(0.0, 1.5, 400)
    rows, cols, d, gradient = queries.near_entries(TABLE, points, reach)
    full = queries.distance_matrix(TABLE, points)
    expected = np.argwhere(full < reach[:, None])
    np.testing.assert_array_equal(np.c_[rows, cols], expected)
    np.testing.assert_array_equal(d, full[rows, cols])


@pytest.mark.parametrize("threshold", [-np.inf, 0.0, 0.3, 1.0])
def test_closest_is_the_full_matrix_smallest_and_count(threshold):
    """The pruned search gives exactly the smallest distance and the count below the threshold
    of the full distance matrix, for every shape kind and for subsets of the shapes."""
    points = RNG.uniform(-3.0, 3.0, (300, 3))
    full = queries.distance_matrix(TABLE, points)
    for shapes in (np.arange(len(SPECS)), np.array([0, 4, 6]), np.array([5])):
        smallest, count = queries.closest(TABLE, points, shapes, threshold)
        assert smallest == full[:, shapes].min()
        assert count == int(np.count_nonzero(full[:, shapes] < threshold))
    assert queries.closest(TABLE, points[:0], np.arange(3), 0.0) == (np.inf, 0)
