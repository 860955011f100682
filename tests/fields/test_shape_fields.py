"""V2 of any shape: the paper's field on a vertical cylinder, exactly zero beyond its reach, and
the flight volume's short-range push."""

import numpy as np
import pytest

from drake_vrb.fields.fields import VectorFieldParams, obstacle_profile, v2_obstacles
from drake_vrb.fields.shape_fields import boundary_profile, v2_shapes
from drake_vrb.geometry.shapes import ShapeSpec, cylinder_specs, pack

RNG = np.random.default_rng(21)
PARAMS = VectorFieldParams()


def field(points, specs, boundary=None, velocity=None, reference=None):
    table = pack(specs)
    is_boundary = np.zeros(len(specs), bool) if boundary is None else np.asarray(boundary)
    out = np.zeros((len(points), 3))
    near = v2_shapes(points, table, is_boundary, PARAMS, obstacle_profile(PARAMS), boundary_profile(PARAMS),
                     velocity, reference)
    if near is not None:
        out[near[0]] = near[1]
    return out


def test_on_a_vertical_cylinder_it_is_the_paper_field():
    """Same push, swirl and parting as eq. (4) with the cylinder path, to round-off (the
    direction is the gradient instead of offset / |offset|)."""
    cylinders = np.array([[0.0, 0.0, 0.5], [3.0, 1.0, 0.8]])
    points = np.c_[RNG.uniform(-3, 6, (4000, 2)), RNG.uniform(0, 3, 4000)]
    velocity = RNG.normal(size=(4000, 3))
    reference = points + RNG.normal(scale=0.2, size=(4000, 3))
    expected = v2_obstacles(points, cylinders, PARAMS, velocity, reference)
    got = field(points, cylinder_specs(cylinders), velocity=velocity, reference=reference)
    np.testing.assert_allclose(got, expected, atol=1e-12)
    assert np.count_nonzero(np.abs(expected).sum(1)) > 1000


def test_a_box_pushes_along_its_normal_and_nothing_beyond_the_cutoff():
    box = ShapeSpec("box", np.array([0.0, 0.0, 2.0]), np.eye(3), np.array([2.0, 2.0, 0.4]))
    below = np.array([[0.3, -0.2, 2.0 - 0.2 - d] for d in (0.1, 0.5, 1.0, 2.5, PARAMS.obstacle_cutoff + 0.01)])
    push = field(below, [box])
    assert np.all(push[:4, 2] < 0) and np.allclose(push[:4, :2], 0.0)   # straight down, no swirl
    np.testing.assert_allclose(-push[:4, 2], obstacle_profile(PARAMS)(np.array([0.1, 0.5, 1.0, 2.5])))
    assert np.all(push[4] == 0.0)


def test_the_ground_pushes_only_within_the_boundary_cutoff_and_without_swirl():
    ground = ShapeSpec("half_space", np.zeros(3), np.eye(3), np.zeros(3), name="ground")
    heights = np.array([0.2, 0.5, PARAMS.boundary_cutoff - 1e-3, PARAMS.boundary_cutoff + 1e-6, 1.5])
    points = np.c_[RNG.uniform(-5, 5, (5, 2)), heights]
    push = field(points, [ground], boundary=[True], velocity=np.tile([1.0, 0.0, 0.0], (5, 1)))
    assert np.all(push[:3, 2] > 0) and np.all(push[3:] == 0.0) and np.allclose(push[:, :2], 0.0)
    assert push[0, 2] == pytest.approx(boundary_profile(PARAMS)(0.2))
