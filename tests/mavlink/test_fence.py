"""Fence items of a flight volume: polygons and circles to MAV_MISSION_TYPE_FENCE items and back
to the same zones (a seeded battery of volumes about references all over the globe), the items
on the wire, ArduPilot's validation, PX4's loader walk, and the fence parameters of both
autopilots."""

import math

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from drake_vrb.geometry.flight_volume import FenceZone, FlightVolume, zone_shape
from drake_vrb.mavlink import frames, modes
from drake_vrb.mavlink.fence import (
    CIRCLE_EXCLUSION,
    CIRCLE_INCLUSION,
    POLYGON_EXCLUSION,
    POLYGON_INCLUSION,
    RETURN_POINT,
    FenceItem,
    describe,
    fence_items,
    fence_parameters,
    fence_zones,
    has_fence,
    validation_error,
)

PX4, ARDUPILOT = modes.AUTOPILOT_PX4, modes.AUTOPILOT_ARDUPILOTMEGA
REFERENCE = (47.397742, 8.545594, 488.0)


def star_polygon(rng, centre, size, sides):
    """A simple (star-shaped about ``centre``: one vertex in each of ``sides`` equal sectors, so
    that no gap reaches pi), possibly non-convex, counter-clockwise polygon."""
    angles = 2.0 * np.pi * (np.arange(sides) + rng.uniform(0.3, 0.7, sides)) / sides
    radii = size * rng.uniform(0.4, 1.0, sides)
    return (centre + radii[:, None] * np.c_[np.cos(angles), np.sin(angles)]).tolist()


def random_volume(rng):
    centre = rng.uniform(-200.0, 200.0, 2)
    if rng.uniform() < 0.5:
        inclusion = FenceZone(polygon=star_polygon(rng, centre, rng.uniform(20.0, 300.0), int(rng.integers(3, 12))))
    else:
        inclusion = FenceZone(center=centre.tolist(), radius=float(rng.uniform(5.0, 500.0)))
    exclusions = []
    for _ in range(int(rng.integers(0, 4))):
        spot = centre + rng.uniform(-50.0, 50.0, 2)
        if rng.uniform() < 0.5:
            exclusions.append(FenceZone(polygon=star_polygon(rng, spot, 5.0, int(rng.integers(3, 8)))))
        else:
            exclusions.append(FenceZone(center=spot.tolist(), radius=float(rng.uniform(0.5, 10.0))))
    return FlightVolume(ceiling=float(rng.uniform(3.0, 120.0)), inclusion=inclusion, exclusions=exclusions)


def rounding(reference):
    """m, the most a point moves when its latitude and longitude are rounded to 1e-7 degrees: half
    a unit of latitude, half a unit of longitude scaled by cos(latitude), at the Earth radius the
    projection uses (a point 500 m away sits at most 0.005 degree further from the pole)."""
    half = 0.5e-7 * math.pi / 180.0 * frames.EARTH_RADIUS
    return math.hypot(half, half * math.cos(math.radians(abs(reference[0]) - 0.005)))


def test_zones_read_back_are_the_zones_uploaded_within_the_rounding_of_the_items():
    """Round trip over 200 random volumes (polygons of 3-11 vertices, circles, up to three
    exclusions, references with |latitude| < 70 deg): the same zones in the same order, the same
    senses, every vertex and centre within the 1e-7 degree rounding (at most 0.79 cm at the
    equator), radii to float32."""
    rng = np.random.default_rng(20261222)
    worst = 0.0
    for _ in range(200):
        volume = random_volume(rng)
        reference = (float(rng.uniform(-70.0, 70.0)), float(rng.uniform(-180.0, 180.0)), float(rng.uniform(0, 3000)))
        items = fence_items(volume, reference)
        zones = fence_zones(items, reference)
        sent = [(True, volume.inclusion)] + [(False, zone) for zone in volume.exclusions]
        assert [inclusion for inclusion, _ in zones] == [inclusion for inclusion, _ in sent]
        tolerance = rounding(reference) * (1.0 + 1e-6)
        for (_, back), (_, zone) in zip(zones, sent):
            kind, value = zone_shape(zone, "sent")
            back_kind, back_value = zone_shape(back, "read back")
            assert back_kind == kind
            if kind == "polygon":
                error = np.linalg.norm(np.asarray(back.polygon) - np.asarray(zone.polygon), axis=1).max()
            else:
                error = np.linalg.norm(back_value[0] - value[0])
                assert back_value[1] == pytest.approx(value[1], rel=6e-8)  # float32 param1
            assert error <= tolerance
            worst = max(worst, error / tolerance)
    assert worst > 0.2  # the rounding is there to be seen: the bound is not loose by orders


def test_items_are_in_order_with_the_vertex_count_and_go_over_the_wire():
    volume = FlightVolume(ceiling=4.0, inclusion=FenceZone(polygon=[[-10, -5], [12, -5], [12, 5], [-10, 5]]),
                          exclusions=[FenceZone(center=[3.0, 2.0], radius=1.5),
                                      FenceZone(polygon=[[0, 0], [1, 0], [0, 1]])])
    items = fence_items(volume, REFERENCE)
    assert [item.command for item in items] == [POLYGON_INCLUSION] * 4 + [CIRCLE_EXCLUSION] + [POLYGON_EXCLUSION] * 3
    assert [item.param1 for item in items] == [4.0] * 4 + [1.5] + [3.0] * 3
    assert all(item.frame == mavlink.MAV_FRAME_GLOBAL_INT for item in items)
    # The first vertex (-10, -5): 5 m south, 10 m west of the reference.
    north, east, _ = frames.geodetic_to_ned(items[0].x * 1e-7, items[0].y * 1e-7, REFERENCE[2], REFERENCE)
    assert (north, east) == (pytest.approx(-5.0, abs=0.006), pytest.approx(-10.0, abs=0.006))
    assert describe(items) == ("inclusion polygon (4 vertices), exclusion circle (r 1.5 m), "
                               "exclusion polygon (3 vertices)")
    sender, receiver = mavlink.MAVLink(None, 255, 190), mavlink.MAVLink(None, 1, 1)
    for seq, item in enumerate(items):
        message = receiver.parse_buffer(item.message(1, 1, seq).pack(sender))[0]
        assert (message.get_type(), message.seq, message.mission_type) == ("MISSION_ITEM_INT", seq, 1)
        assert FenceItem.from_message(message) == item
        as_float = mavlink.MAVLink_mission_item_message(1, 1, seq, mavlink.MAV_FRAME_GLOBAL, item.command, 0, 0,
                                                        item.param1, 0, 0, 0, item.x * 1e-7, item.y * 1e-7, 0, 1)
        back = FenceItem.from_message(receiver.parse_buffer(as_float.pack(sender))[0])
        # MISSION_ITEM carries degrees as float32 (0.4 m here), which is why the INT variant exists.
        assert (back.x, back.y) == tuple(int(round(float(np.float32(v * 1e-7)) * 1e7)) for v in (item.x, item.y))


def test_ardupilot_validation_and_px4s_loader():
    """ArduPilot's validate_fence names the first problem; PX4's loader walks by the first
    vertex's count, skipping return points and zero-vertex polygons."""
    square = [FenceItem(POLYGON_INCLUSION, 4.0, 473977000 + dx, 85456000 + dy) for dx, dy in
              ((0, 0), (900, 0), (900, 900), (0, 900))]
    circle = FenceItem(CIRCLE_EXCLUSION, 2.0, 473977400, 85456400)
    assert validation_error(square + [circle]) is None
    assert validation_error([FenceItem(POLYGON_INCLUSION, 2.0, 1, 1)] * 2) == "Invalid vertex count (2)"
    assert validation_error(square[:3]) == "Incorrect item count"
    assert validation_error(square[:2] + [circle] + square[2:]) == (
        f"Received incorrect type (want={POLYGON_INCLUSION} got={CIRCLE_EXCLUSION})")
    mixed = square[:3] + [FenceItem(POLYGON_EXCLUSION, 4.0, 1, 1)]
    assert validation_error(mixed) == (
        f"Received incorrect vertex type (want={POLYGON_INCLUSION} got={POLYGON_EXCLUSION})")
    assert validation_error(square[:3] + [FenceItem(POLYGON_INCLUSION, 5.0, 1, 1)]) == \
        "Unexpected vertex count want=4 got=5"
    assert validation_error([FenceItem(CIRCLE_INCLUSION, 0.0, 1, 1)]) == "Non-positive circle radius"
    assert validation_error([FenceItem(RETURN_POINT, 0.0, 1, 1)] * 2) == "Multiple return points"
    assert validation_error([FenceItem(CIRCLE_INCLUSION, 1.0, 91 * 10 ** 7, 1)]) == "Bad lat or lon"
    # PX4 takes what ArduPilot refuses, as its loader reads it.
    walk = [FenceItem(RETURN_POINT, 0.0, 1, 1)] + mixed + [FenceItem(POLYGON_INCLUSION, 0.0, 1, 1), circle]
    zones = fence_zones(walk, REFERENCE)
    assert [(inclusion, len(zone.polygon), zone.radius) for inclusion, zone in zones] == [(True, 4, 0.0),
                                                                                          (False, 0, 2.0)]
    assert fence_zones(square[:3], REFERENCE) == []  # a polygon past the last item ends the walk


def test_fence_parameters_set_what_the_volume_defines():
    volume = FlightVolume(ceiling=6.0, ground_height=-0.5, margin=0.4,
                          inclusion=FenceZone(center=[0.0, 0.0], radius=30.0))
    assert fence_parameters(volume, PX4, 0.5, "hold") == {"GF_ACTION": 2, "GF_MAX_VER_DIST": 5.5}
    assert fence_parameters(volume, PX4, 0.0, "return")["GF_ACTION"] == 3
    assert fence_parameters(volume, ARDUPILOT, 0.5, "land", fence_type=2) == {
        "FENCE_ENABLE": 1, "FENCE_ACTION": 2, "FENCE_TYPE": 2 | 1 | 4 | 8, "FENCE_MARGIN": 0.4, "FENCE_ALT_MAX": 5.5,
        "FENCE_ALT_MIN": -1.0}
    walls_only = FlightVolume(ground=False, inclusion=FenceZone(center=[0.0, 0.0], radius=30.0))
    assert fence_parameters(walls_only, PX4, 0.0, "warn") == {"GF_ACTION": 1}  # no ceiling: GF_MAX_VER_DIST kept
    assert fence_parameters(walls_only, ARDUPILOT, 0.0, "hold")["FENCE_TYPE"] == 4
    assert has_fence(walls_only) and has_fence(FlightVolume(ceiling=3.0)) and not has_fence(FlightVolume())
    with pytest.raises(ValueError, match=r"flight_volume.ceiling: 6 m is not above the vehicle's home \(7.00 m\)"):
        fence_parameters(volume, PX4, 7.0, "hold")
    with pytest.raises(ValueError, match="fence action: expected one of"):
        fence_parameters(volume, PX4, 0.0, "terminate")
