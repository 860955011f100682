"""The teleoperated VRB before the flight volume's planes: it stops with its formation a
standoff short of each plane whatever the stick does, slides along them, and is left alone
elsewhere."""

import numpy as np
import pytest

from drake_vrb.math.layouts import FILTERED_COMMAND_SIZE, FILTERED_PITCH, FILTERED_ROLL, FILTERED_THROTTLE
from drake_vrb.vrb.boundary_limit import formation_extent
from drake_vrb.vrb.sources import VrbDynamicsParams, VrbTeleopSource

PERIOD = 1.0 / 64.0
SLOTS = np.array([[0.6, 0.6, -0.17], [-0.6, 0.6, -0.17], [0.6, -0.6, -0.17], [-0.6, -0.6, -0.17], [0.0, 0.0, 0.68]])
WALL = np.array([-np.cos(0.3), -np.sin(0.3), 0.0])   # free where WALL . p >= -10: a tilted fence wall
PLANES = [(np.array([0.0, 0.0, 1.0]), 0.0), (np.array([0.0, 0.0, -1.0]), -4.0), (WALL, -10.0)]
STANDOFF = 0.8


def source(planes=PLANES, params=None):
    return VrbTeleopSource(PERIOD, params or VrbDynamicsParams(e1=4.0, e2=3.0), initial_position=[0.0, 0.0, 1.5],
                           half_spaces=planes, slots=SLOTS, standoff=STANDOFF)


def fly(vrb, sticks):
    """The VRB jets of a stick sequence ``(T, 8)``, from rest at the source's start."""
    jet = np.zeros((2, 5, 3))
    jet[0, 0] = [0.0, 0.0, 1.5]
    jets = []
    for stick in sticks:
        jet, _, _ = vrb.step(jet, stick)
        jets.append(jet)
    return np.array(jets)


def test_extent_is_the_reach_of_any_slot_at_any_yaw():
    yaws = np.linspace(0, 2 * np.pi, 3601)
    for normal in (np.array([0.0, 0.0, 1.0]), WALL, np.array([0.6, 0.0, 0.8])):
        rotated = np.stack([np.cos(yaws)[:, None] * SLOTS[:, 0] - np.sin(yaws)[:, None] * SLOTS[:, 1],
                            np.sin(yaws)[:, None] * SLOTS[:, 0] + np.cos(yaws)[:, None] * SLOTS[:, 1],
                            np.broadcast_to(SLOTS[:, 2], (len(yaws), len(SLOTS)))], -1)
        reach = (-rotated @ normal).max()
        assert formation_extent(normal, SLOTS) == pytest.approx(reach, abs=1e-6)


@pytest.mark.parametrize("seed", range(4))
def test_no_stick_takes_a_slot_within_the_standoff_of_a_plane(seed):
    """Random sticks held for random times, full down and full into the wall among them, for
    40 s: at every tick every slot (at the VRB's yaw) keeps the standoff from every plane."""
    rng = np.random.default_rng(seed)
    vrb = source()
    sticks, t = [], 0
    while t < int(40 / PERIOD):
        hold = int(rng.uniform(0.3, 4.0) / PERIOD)
        stick = np.zeros(FILTERED_COMMAND_SIZE)
        stick[[FILTERED_ROLL, FILTERED_PITCH, FILTERED_THROTTLE]] = rng.choice([-1.0, 1.0, rng.uniform(-1, 1)], 3)
        stick[5] = rng.uniform(-1, 1)       # the yaw rate turns the formation
        sticks += [stick] * hold
        t += hold
    jets = fly(vrb, sticks)
    yaw = jets[:, 1, 0, 2]
    c, s = np.cos(yaw)[:, None], np.sin(yaw)[:, None]
    slots = np.stack([c * SLOTS[:, 0] - s * SLOTS[:, 1], s * SLOTS[:, 0] + c * SLOTS[:, 1],
                      np.broadcast_to(SLOTS[:, 2], (len(yaw), len(SLOTS)))], -1) + jets[:, 0, 0][:, None]
    for normal, offset in PLANES:
        assert (slots @ normal - offset).min() >= STANDOFF - 1e-3    # 1 mm: the grid of the future
    assert min((slots @ n - b).min() for n, b in PLANES) < STANDOFF + 0.2, "the sticks should press on a plane"


def test_full_stick_down_stops_the_formation_at_the_standoff():
    stick = np.zeros(FILTERED_COMMAND_SIZE)
    stick[FILTERED_THROTTLE] = -1.0
    jets = fly(source(), [stick] * int(20 / PERIOD))
    lowest = jets[:, 0, 0, 2] + SLOTS[:, 2].min()
    assert lowest[-1] == pytest.approx(STANDOFF, abs=1e-3) and lowest.min() >= STANDOFF - 1e-3
    assert abs(jets[-1, 0, 1, 2]) < 1e-3          # at rest


def test_sticks_away_from_the_planes_pass_untouched_and_the_wall_is_slid_along():
    stick = np.zeros(FILTERED_COMMAND_SIZE)
    stick[FILTERED_ROLL] = 0.7                     # sideways, at 1.5 m: nowhere near a plane
    free = fly(source(planes=()), [stick] * 200)
    limited = fly(source(), [stick] * 200)
    assert np.array_equal(free, limited)
    # into the tilted wall and along it: the VRB stops at the wall and keeps sliding
    stick = np.zeros(FILTERED_COMMAND_SIZE)
    stick[FILTERED_PITCH] = 1.0
    jets = fly(source(), [stick] * int(30 / PERIOD))
    limit = -10.0 + formation_extent(WALL, SLOTS) + STANDOFF
    assert (jets[:, 0, 0] @ WALL).min() >= limit - 1e-3
    along = np.array([-WALL[1], WALL[0], 0.0])
    # the stick's component along the wall keeps moving the VRB at full speed: top speed sin(0.3)
    assert abs(jets[-1, 0, 1] @ along) == pytest.approx(np.sin(0.3) * 4.0 / 3.0, rel=1e-3)
    assert abs(jets[-1, 0, 1] @ WALL) < 1e-3
