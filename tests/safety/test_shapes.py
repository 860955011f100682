"""The safety layer among Drake's shapes and the flight volume: nominal references flown
straight through boxes, spheres, capsules, finite cylinders, ellipsoids, convex hulls, prisms,
the ground, a ceiling and fence walls are kept at least the margin off every one of them (in
metres, measured with the exact signed distance) at every tick, for seeded random scenes, and
the output stays one C4 trajectory."""

import numpy as np
import pytest
from scipy.spatial.distance import pdist
from support.safety import MARGIN, D, constants, cruise, run, taylor_residual

from drake_vrb.geometry.flight_volume import FenceZone, FlightVolume
from drake_vrb.geometry.queries import distance_matrix
from drake_vrb.geometry.shapes import ShapeSpec, rotation_to
from drake_vrb.geometry.world import World
from drake_vrb.math.rotations import rotation_from_rpy

PERIOD = 1.0 / 64.0


KINDS = ("box", "sphere", "capsule", "cylinder", "ellipsoid", "convex", "prism")


def random_shape(rng, kind, centre):
    R = rotation_from_rpy(rng.uniform(-np.pi, np.pi, (1, 3)))[0]
    size = rng.uniform(0.3, 1.2, 3)
    if kind == "sphere":
        return ShapeSpec(kind, centre, np.eye(3), np.array([size[0], 0, 0]))
    if kind in ("capsule", "cylinder"):
        return ShapeSpec(kind, centre, R, np.array([0.5 * size[0], 2 * size[1], 0]))
    if kind == "convex":
        return ShapeSpec(kind, centre, R, np.zeros(3), rng.normal(size=(12, 3)) * size)
    if kind == "prism":
        angle = np.sort(rng.uniform(0, 2 * np.pi, 5))
        return ShapeSpec(kind, np.r_[centre[:2], 0.0], np.eye(3), np.zeros(3),
                         np.c_[np.cos(angle), np.sin(angle)] * size[0])
    return ShapeSpec(kind, centre, R, size)


def scene(seed):
    """A 3 x 3 block of quads at 1 m cruising at 1.2-2.5 m/s through three random shapes on
    its path, inside a fenced hall whose far wall and floor the nominal also goes through."""
    rng = np.random.default_rng(seed)
    speed = rng.uniform(1.2, 2.5)
    heading = rng.uniform(-0.3, 0.3)
    direction = np.array([np.cos(heading), np.sin(heading), rng.uniform(-0.12, 0.0)])
    shapes = [random_shape(rng, KINDS[(3 * seed + k) % len(KINDS)],   # every kind in seeds 0-4, twice
                           np.array([3.0 + 3.0 * k, rng.uniform(-1, 1), rng.uniform(1.5, 2.5)]) +
                           (3.0 + 3.0 * k) * np.r_[0.0, np.sin(heading), 0.0]) for k in range(3)]
    volume = FlightVolume(ceiling=rng.uniform(3.2, 4.0),
                          inclusion=FenceZone(polygon=[[-4, -6], [14, -6], [14, 6], [-4, 6]]))
    world = World.make(np.zeros((0, 3)), shapes, volume)
    xs, ys = np.meshgrid([-1.0, 0.0, 1.0], [-1.0, 0.0, 1.0])
    points = np.c_[xs.ravel(), ys.ravel(), np.full(9, 2.0)]
    t = np.arange(0.0, 12.0, PERIOD)
    return world, cruise(points, t, speed * direction)


@pytest.mark.parametrize("seed", range(5))
def test_references_keep_the_margin_off_every_shape_and_boundary(seed):
    world, nominal = scene(seed)
    table = world.table
    outputs, modes, stats = run(nominal, table, constants(PERIOD))
    distance = distance_matrix(table, outputs[:, :, 0].reshape(-1, 3))
    assert distance.min() >= MARGIN - 1e-9, f"a reference came {MARGIN - distance.min():.4f} m inside the margin"
    assert distance_matrix(table, nominal[:, :, 0].reshape(-1, 3)).min() < 0, "the nominal should fly through"
    assert min(pdist(x[:, 0]).min() for x in outputs) >= D - 1e-9
    assert sum(s["entry_violations"] + s["unresolved"] for s in stats) == 0
    assert (modes != 0).any()
    assert taylor_residual(outputs, PERIOD) < 1e6      # one C4 trajectory (a 1 mm jump reads 1e8)


def test_a_half_space_is_certified_only_along_its_normal():
    """A tilted wall: the layer stops a reference flown into it at the margin, sliding along it."""
    wall = ShapeSpec("half_space", np.array([5.0, 0.0, 0.0]), rotation_to([-1.0, 0.3, 0.0]), np.zeros(3))
    world = World.make(np.zeros((0, 3)), [wall], FlightVolume(ground=False))
    t = np.arange(0.0, 8.0, PERIOD)
    nominal = cruise(np.array([[0.0, 0.0, 2.0]]), t, [2.0, 0.0, 0.0])
    outputs, _, _ = run(nominal, world.table, constants(PERIOD))
    gap = distance_matrix(world.table, outputs[:, :, 0].reshape(-1, 3))[:, 0]
    assert gap.min() >= MARGIN - 1e-9 and gap[-1] < MARGIN + 0.05
    assert outputs[-1, 0, 1, 1] > 0.1          # sliding along the wall (its normal has a +y part)
