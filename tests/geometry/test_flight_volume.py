"""The flight volume's pieces against the zones they stand for, and bad volumes refused."""

import matplotlib.path
import numpy as np
import pytest

from drake_vrb.geometry.flight_volume import (
    CIRCLE_SAGITTA,
    FenceZone,
    FlightVolume,
    check_inside,
    circle_polygon,
    convex_pieces,
    is_convex,
    volume_shapes,
)
from drake_vrb.geometry.queries import distance_matrix
from drake_vrb.geometry.shapes import cylinder_specs, pack

RNG = np.random.default_rng(11)
# a non-convex hall (an L with a notch) and a non-convex exclusion inside it
HALL = [[0, 0], [20, 0], [20, 8], [12, 8], [12, 14], [6, 10], [0, 14]]
PILLAR = [[3, 3], [7, 3], [7, 4], [4, 4], [4, 6], [3, 6]]


def free_distance(volume, points):
    shapes, circles = volume_shapes(volume)
    table = pack(shapes + cylinder_specs(circles))
    return distance_matrix(table, points).min(axis=1)


def test_pieces_cover_exactly_the_outside_of_the_zones():
    """A point is clear of every piece exactly when it is inside the inclusion polygon and
    outside every exclusion (matplotlib's point-in-polygon as the reference)."""
    volume = FlightVolume(ground=False, inclusion=FenceZone(polygon=HALL),
                          exclusions=[FenceZone(polygon=PILLAR), FenceZone(center=[15.0, 4.0], radius=1.5)])
    points = np.c_[RNG.uniform(-2, 22, (20000, 2)), RNG.uniform(0, 3, 20000)]
    inside = (matplotlib.path.Path(HALL).contains_points(points[:, :2])
              & ~matplotlib.path.Path(PILLAR).contains_points(points[:, :2])
              & (np.hypot(points[:, 0] - 15.0, points[:, 1] - 4.0) > 1.5))
    clear = free_distance(volume, points) > 0
    # disagreements only within round-off of a boundary
    assert np.mean(clear == inside) > 0.9999
    assert inside.sum() > 5000 and (~inside).sum() > 5000


def test_decomposition_pieces_are_convex_and_tile_the_polygon():
    pieces = convex_pieces(np.array(PILLAR, float)[::-1][::-1])
    assert len(pieces) >= 2 and all(is_convex(p) for p in pieces)
    area = sum(0.5 * abs(np.sum(p[:, 0] * np.roll(p[:, 1], -1) - np.roll(p[:, 0], -1) * p[:, 1])) for p in pieces)
    assert area == pytest.approx(6.0)       # the L-shaped pillar: 4 x 1 + 1 x 2


@pytest.mark.parametrize("radius", [0.5, 5.0, 50.0])
def test_a_circle_fence_is_certified_inside_the_circle_within_the_sagitta(radius):
    polygon = circle_polygon(np.zeros(2), radius)
    angle = np.linspace(0, 2 * np.pi, 5000)
    # every edge's midpoint (the polygon's nearest point to the centre) within the sagitta
    middle = 0.5 * (polygon + np.roll(polygon, -1, axis=0))
    inset = radius - np.linalg.norm(middle, axis=1)
    assert np.all(inset >= 0) and inset.max() <= max(CIRCLE_SAGITTA, radius * (1 - np.cos(np.pi / 64))) + 1e-12
    volume = FlightVolume(ground=False, inclusion=FenceZone(center=[0.0, 0.0], radius=radius))
    on_circle = np.c_[radius * np.cos(angle), radius * np.sin(angle), np.zeros_like(angle)]
    assert np.all(free_distance(volume, on_circle) <= 1e-12)       # the circle itself is never inside


def test_ground_and_ceiling_are_planes_with_the_margin():
    volume = FlightVolume(ground_height=-0.5, ceiling=3.0, margin=0.2)
    check_inside(volume, [[0.0, 0.0, 1.0]], 0.3)
    with pytest.raises(ValueError, match=r"flight_volume\.ground_height: quad 0 .* within the margin 0\.500 m"):
        check_inside(volume, [[0.0, 0.0, -0.1]], 0.3)
    with pytest.raises(ValueError, match=r"flight_volume\.ceiling: quad 1 "):
        check_inside(volume, [[0.0, 0.0, 1.0], [0.0, 0.0, 2.6]], 0.3)
    check_inside(volume, [[0.0, 0.0, -0.5]], 0.3, vertical=False)     # standing on the ground


def test_inside_checks_name_the_zone():
    volume = FlightVolume(inclusion=FenceZone(polygon=HALL), exclusions=[FenceZone(polygon=PILLAR)])
    with pytest.raises(ValueError, match=r"flight_volume\.inclusion: quad 0 .* fence"):
        check_inside(volume, [[8.0, 13.0, 2.0]], 0.3)       # in the notch, outside the hall
    with pytest.raises(ValueError, match=r"flight_volume\.exclusions: quad 0 .* inside the exclusion 0"):
        check_inside(volume, [[3.5, 5.0, 2.0]], 0.3)


@pytest.mark.parametrize("zone, message", [
    (FenceZone(polygon=[[0, 0], [1, 0]]), r"at least 3 vertices"),
    (FenceZone(polygon=[[0, 0], [3, 0], [0, 2], [2, 3]]), r"edges cross"),
    (FenceZone(polygon=[[0, 0], [1, 1], [2, 2]]), r"enclose no area"),
    (FenceZone(polygon=[[0, 0], [1, 0], [0, 1]], center=[0, 0], radius=1.0), r"not both"),
    (FenceZone(center=[0, 0], radius=-1.0), r"positive radius"),
    (FenceZone(center=[0, 0, 0], radius=1.0), r"center \[x, y\]"),
])
def test_bad_zones_are_refused_with_the_key(zone, message):
    with pytest.raises(ValueError, match=r"flight_volume\.exclusions\[0\][.:].*" + message):
        FlightVolume(exclusions=[zone])


def test_ceiling_below_the_ground_is_refused():
    with pytest.raises(ValueError, match=r"flight_volume\.ceiling: expected above ground_height"):
        FlightVolume(ground_height=2.0, ceiling=1.0)
