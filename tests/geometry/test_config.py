"""Obstacles as a scenario names them: every shape resolved, every mistake named."""

import numpy as np
import pytest

from drake_vrb.geometry.config import Obstacle, obstacle_spec
from drake_vrb.geometry.queries import signed_distances
from drake_vrb.geometry.shapes import pack


def test_the_paper_cylinder_is_the_default_shape():
    spec = obstacle_spec(Obstacle(center=[2.5, 0.1], radius=0.45), "obstacles[0]")
    assert spec.kind == "vertical_cylinder" and np.allclose(spec.p_WO, [2.5, 0.1, 0.0]) and spec.size[0] == 0.45


@pytest.mark.parametrize("obstacle, point, distance", [
    (Obstacle(shape="sphere", position=[1, 2, 3], radius=0.5), [1, 2, 4], 0.5),
    (Obstacle(shape="box", position=[0, 0, 1], size=[2, 4, 2]), [0, 0, 3], 1.0),
    (Obstacle(shape="box", position=[0, 0, 0], size=[2, 2, 2], rpy=[0, 0, np.pi / 4]), [2, 0, 0], 2 - np.sqrt(2)),
    (Obstacle(shape="capsule", position=[0, 0, 0], radius=0.2, length=2.0, axis=[1, 0, 0]), [2, 0, 0], 0.8),
    (Obstacle(shape="cylinder", position=[0, 0, 0], radius=0.5, length=2.0), [0, 0, 2], 1.0),
    (Obstacle(shape="ellipsoid", position=[0, 0, 0], size=[3, 2, 1]), [0, 0, 2], 1.0),
    (Obstacle(shape="half_space", position=[0, 0, 1], normal=[0, 0, -1]), [5, 5, 0], 1.0),
    (Obstacle(shape="convex", position=[0, 0, 0], points=[[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]]),
     [0, 0, -2], 2.0),
    (Obstacle(shape="prism", position=[1, 1], points=[[0, 0], [0, 1], [1, 0]]), [1, 0, 50], 1.0),
])
def test_each_shape_is_where_the_scenario_puts_it(obstacle, point, distance):
    spec = obstacle_spec(obstacle, "obstacles[0]")
    d, _ = signed_distances(pack([spec]), [point], 0)
    assert d[0] == pytest.approx(distance, abs=1e-9)


def test_a_mesh_is_its_convex_hull(tmp_path):
    # a cube with a dent: its hull is the unit cube
    vertices = [[x, y, z] for x in (0, 1) for y in (0, 1) for z in (0, 1)] + [[0.5, 0.5, 0.9]]
    (tmp_path / "rock.obj").write_text("".join(f"v {x} {y} {z}\n" for x, y, z in vertices) + "f 1 2 3\n")
    spec = obstacle_spec(Obstacle(shape="convex", position=[0, 0, 0], mesh="rock.obj", scale=2.0), "obstacles[1]",
                         tmp_path)
    assert np.allclose(spec.points.min(axis=0), 0.0) and np.allclose(spec.points.max(axis=0), 2.0)
    d, _ = signed_distances(pack([spec]), [[1.0, 1.0, 3.0]], 0)
    assert d[0] == pytest.approx(1.0)


@pytest.mark.parametrize("obstacle, message", [
    (Obstacle(shape="cone", position=[0, 0, 0]), r"obstacles\[3\]\.shape: expected one of"),
    (Obstacle(shape="box", position=[0, 0, 0], size=[1, 1, 1], radius=1.0), r"a box takes .* not \['radius'\]"),
    (Obstacle(shape="box", position=[0, 0, 0]), r"a box needs \['size'\]"),
    (Obstacle(shape="box", position=[0, 0, 0], size=[1, -1, 1]), r"obstacles\[3\]\.size: expected positive"),
    (Obstacle(shape="sphere", position=[0, 0], radius=1.0), r"obstacles\[3\]\.position: expected 3 numbers"),
    (Obstacle(shape="capsule", position=[0, 0, 0], radius=0.1, length=1.0, axis=[0, 0, 0]),
     r"axis: expected a nonzero"),
    (Obstacle(shape="cylinder", position=[0, 0, 0], radius=0.1, length=1.0, axis=[0, 0, 1], rpy=[0, 0, 0]),
     r"give axis or rpy, not both"),
    (Obstacle(shape="half_space", position=[0, 0, 0], normal=[0, 0, 0]), r"normal: expected a nonzero"),
    (Obstacle(shape="convex", position=[0, 0, 0]), r"needs \['points or mesh'\]"),
    (Obstacle(shape="convex", position=[0, 0, 0], points=[[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]]),
     r"span a volume"),
    (Obstacle(shape="convex", position=[0, 0, 0], mesh="missing.obj"), r"mesh: no such file"),
    (Obstacle(shape="prism", points=[[0, 0], [2, 0], [1, 0.2], [1, 2]]), r"a prism must be convex"),
    (Obstacle(shape="prism", position=[0, 0, 1], points=[[0, 0], [1, 0], [0, 1]]), r"a prism takes \[x, y\]"),
    (Obstacle(center=[0, 0]), r"a vertical_cylinder needs \['radius'\]"),
])
def test_mistakes_are_named(obstacle, message, tmp_path):
    with pytest.raises(ValueError, match=message):
        obstacle_spec(obstacle, "obstacles[3]", tmp_path)
