"""The flight volume as the autopilots' own geofence: mission items of MAV_MISSION_TYPE_FENCE and
the fence parameters, and those items read back as zones.

Items (MAVLink common.xml, ``MAV_CMD_NAV_FENCE_*``), each a MISSION_ITEM_INT in
MAV_FRAME_GLOBAL_INT with latitude / longitude in 1e-7 degrees:

* a polygon is one ``POLYGON_VERTEX_INCLUSION`` (5001) or ``_EXCLUSION`` (5002) item per vertex, in
  order, each with ``param1`` = the vertex count (``param2``, the inclusion group, is 0);
* a circle is one ``CIRCLE_INCLUSION`` (5003) or ``_EXCLUSION`` (5004) item at its centre with
  ``param1`` = the radius (m); a ``RETURN_POINT`` (5000) is read and skipped (copters do not use it).

Latitude and longitude come from the world frame (ENU, origin at ``reference`` = (lat, lon, alt))
by PX4's azimuthal equidistant projection (``frames``); 1e-7 degrees is 1.1 cm, so a zone read
back lies within 0.56 cm of the one uploaded.

The vertical limits and the action are parameters (:func:`fence_parameters`): PX4
(``navigator/geofence_params.yaml``) has ``GF_MAX_VER_DIST`` (m above home, 0 = off) and
``GF_ACTION`` (0 none, 1 warning, 2 hold, 3 return, 4 terminate, 5 land) and no floor or margin;
ArduPilot (``libraries/AC_Fence/AC_Fence.cpp``) has ``FENCE_ENABLE``, ``FENCE_TYPE`` bits (1 max
altitude, 2 circle about home, 4 inclusion / exclusion polygons and circles, 8 min altitude),
``FENCE_ALT_MAX`` / ``FENCE_ALT_MIN`` (m above home), ``FENCE_MARGIN`` and ``FENCE_ACTION`` (0
report only, 1 RTL or land, 2 land, 3 SmartRTL or RTL or land, 4 brake or land, 5 SmartRTL or
land). Both autopilots take the intersection of the inclusion zones and keep out of every
exclusion zone (PX4 ``Geofence::isInsidePolygonOrCircle``; ArduPilot
``AC_PolyFence_loader::breached`` unless FENCE_OPTIONS asks for the union).
"""

import dataclasses

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from drake_vrb.geometry.flight_volume import FenceZone, zone_shape
from drake_vrb.mavlink import frames, modes

FENCE = mavlink.MAV_MISSION_TYPE_FENCE
RETURN_POINT = mavlink.MAV_CMD_NAV_FENCE_RETURN_POINT
POLYGON_INCLUSION = mavlink.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION
POLYGON_EXCLUSION = mavlink.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION
CIRCLE_INCLUSION = mavlink.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION
CIRCLE_EXCLUSION = mavlink.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION
POLYGONS = (POLYGON_INCLUSION, POLYGON_EXCLUSION)
CIRCLES = (CIRCLE_INCLUSION, CIRCLE_EXCLUSION)
FENCE_COMMANDS = (RETURN_POINT, *POLYGONS, *CIRCLES)
INCLUSIONS = (POLYGON_INCLUSION, CIRCLE_INCLUSION)
FRAME = mavlink.MAV_FRAME_GLOBAL_INT
E7 = 1e7

# ArduPilot FENCE_TYPE bits (AC_FENCE_TYPE_*), also the breach bits of the simulated vehicles.
ALT_MAX, CIRCLE, POLYGON, ALT_MIN = 1, 2, 4, 8

# What a breach makes the vehicle do, by the name drake-vrb fly takes, as each autopilot codes it.
ACTIONS = {
    "hold": {modes.AUTOPILOT_PX4: 2, modes.AUTOPILOT_ARDUPILOTMEGA: 4},  # Hold / Brake or Land
    "return": {modes.AUTOPILOT_PX4: 3, modes.AUTOPILOT_ARDUPILOTMEGA: 1},  # Return / RTL or Land
    "land": {modes.AUTOPILOT_PX4: 5, modes.AUTOPILOT_ARDUPILOTMEGA: 2},
    "warn": {modes.AUTOPILOT_PX4: 1, modes.AUTOPILOT_ARDUPILOTMEGA: 0},  # Warning / Report only
}


@dataclasses.dataclass(frozen=True)
class FenceItem:
    """One fence mission item as it goes over the link (module docstring)."""

    command: int
    param1: float  # vertex count (polygons) or radius, m (circles)
    x: int  # latitude, 1e-7 deg
    y: int  # longitude, 1e-7 deg
    frame: int = FRAME
    param2: float = 0.0  # polygon inclusion group

    def message(self, target_system, target_component, seq):
        return mavlink.MAVLink_mission_item_int_message(target_system, target_component, seq, self.frame,
                                                        self.command, 0, 0, self.param1, self.param2, 0.0, 0.0,
                                                        self.x, self.y, 0.0, FENCE)

    @classmethod
    def from_message(cls, message):
        """From a MISSION_ITEM_INT, or a MISSION_ITEM (latitude / longitude in degrees)."""
        if message.get_type() == "MISSION_ITEM":
            x, y = int(round(message.x * E7)), int(round(message.y * E7))
        else:
            x, y = int(message.x), int(message.y)
        return cls(int(message.command), float(message.param1), x, y, int(message.frame), float(message.param2))


def has_fence(volume):
    """True if the volume has something the autopilots can enforce besides the ground: a ceiling
    or a fence zone."""
    kind, _ = zone_shape(volume.inclusion, "flight_volume.inclusion", optional=True)
    return bool(volume.ceiling) or kind is not None or bool(volume.exclusions)


def _to_ints(xy, reference):
    """World xy ``(K, 2)`` -> ``(K, 2)`` latitude, longitude in 1e-7 degrees."""
    xy = np.atleast_2d(np.asarray(xy, dtype=float))
    lat, lon, _ = frames.ned_to_geodetic(frames.enu_to_ned(np.c_[xy, np.zeros(len(xy))]), reference)
    return np.round(np.c_[lat, lon] * E7).astype(np.int64)


def _to_world(x, y, reference):
    """Latitudes ``x``, longitudes ``y`` (1e-7 degrees) -> world xy ``(..., 2)``."""
    return frames.ned_to_enu(frames.geodetic_to_ned(np.asarray(x) / E7, np.asarray(y) / E7, reference[2],
                                                    reference))[..., :2]


def fence_items(volume, reference):
    """The mission items (a tuple of FenceItem) of a FlightVolume's inclusion and exclusion
    zones, the world frame's origin at ``reference`` = (lat deg, lon deg, alt m); polygons'
    vertices in the order the scenario gives them."""
    zones = [(volume.inclusion, True, "flight_volume.inclusion")] + [
        (zone, False, f"flight_volume.exclusions[{k}]") for k, zone in enumerate(volume.exclusions)]
    items = []
    for zone, inclusion, where in zones:
        kind, value = zone_shape(zone, where, optional=inclusion)
        if kind == "circle":
            (x, y), = _to_ints(value[0], reference)
            items.append(FenceItem(CIRCLE_INCLUSION if inclusion else CIRCLE_EXCLUSION, value[1], int(x), int(y)))
        elif kind == "polygon":
            command = POLYGON_INCLUSION if inclusion else POLYGON_EXCLUSION
            vertices = np.asarray(zone.polygon, dtype=float)
            items += [FenceItem(command, float(len(vertices)), int(x), int(y))
                      for x, y in _to_ints(vertices, reference)]
    return tuple(items)


def fence_zones(items, reference):
    """``[(inclusion: bool, FenceZone), ...]`` (world frame about ``reference``) read from fence
    items as PX4's loader walks them (``Geofence::_updateFence``): a polygon is the
    ``param1`` items from its first vertex on, a circle one item; return points, unknown commands
    and polygons of no vertices are skipped, and a polygon running past the last item ends the
    walk."""
    zones, seq = [], 0
    while seq < len(items):
        item = items[seq]
        if item.command in CIRCLES:
            center = _to_world(item.x, item.y, reference)
            zones.append((item.command in INCLUSIONS, FenceZone(center=center.tolist(), radius=float(item.param1))))
            seq += 1
        elif item.command in POLYGONS and int(item.param1 + 0.5) > 0:
            count = int(item.param1 + 0.5)
            if seq + count > len(items):
                break
            vertices = items[seq:seq + count]
            xy = _to_world([v.x for v in vertices], [v.y for v in vertices], reference)
            zones.append((item.command in INCLUSIONS, FenceZone(polygon=xy.tolist())))
            seq += count
        else:
            seq += 1
    return zones


def validation_error(items):
    """What ArduPilot's ``AC_PolyFence_loader::validate_fence`` says of these items, or None if
    they form a valid fence: every polygon at least 3 vertices of one command and one count,
    circles of positive radius, valid latitudes and longitudes, at most one return point."""
    expected, remaining, command, returns = 0, 0, None, 0
    for item in items:
        if item.command in POLYGONS:
            count = int(item.param1)
            if count < 3:
                return f"Invalid vertex count ({count})"
            if remaining == 0:
                expected, remaining, command = count, count, item.command
            elif item.command != command:
                return f"Received incorrect vertex type (want={command} got={item.command})"
            elif count != expected:
                return f"Unexpected vertex count want={expected} got={count}"
            remaining -= 1
        else:
            if remaining:
                return f"Received incorrect type (want={command} got={item.command})"
            if item.command in CIRCLES and not item.param1 > 0:
                return "Non-positive circle radius"
            if item.command == RETURN_POINT:
                returns += 1
                if returns > 1:
                    return "Multiple return points"
        if abs(item.x) > 90 * E7 or abs(item.y) > 180 * E7:
            return "Bad lat or lon"
    return "Incorrect item count" if remaining else None


def fence_parameters(volume, autopilot, home_height, action, fence_type=0):
    """``{name: value}`` of the parameters that make the autopilot enforce the volume's vertical
    limits with ``action`` (a key of :data:`ACTIONS`), for a vehicle whose home is at world
    height ``home_height`` (m). Only what the volume defines is set: PX4 GF_ACTION and, with a
    ceiling, GF_MAX_VER_DIST; ArduPilot FENCE_ENABLE, FENCE_ACTION, FENCE_MARGIN and FENCE_TYPE
    (``fence_type``, the vehicle's present bits, with the volume's added), FENCE_ALT_MAX with a
    ceiling and FENCE_ALT_MIN with the ground."""
    if action not in ACTIONS:
        raise ValueError(f"fence action: expected one of {sorted(ACTIONS)}, got {action!r}")
    if volume.ceiling and not volume.ceiling - home_height > 0:
        raise ValueError(f"flight_volume.ceiling: {volume.ceiling:g} m is not above the vehicle's home "
                         f"({home_height:.2f} m)")
    code = ACTIONS[action][autopilot]
    if autopilot == modes.AUTOPILOT_PX4:
        out = {"GF_ACTION": code}
        if volume.ceiling:
            out["GF_MAX_VER_DIST"] = volume.ceiling - home_height
        return out
    kind, _ = zone_shape(volume.inclusion, "flight_volume.inclusion", optional=True)
    bits = ((POLYGON if kind is not None or volume.exclusions else 0) | (ALT_MAX if volume.ceiling else 0)
            | (ALT_MIN if volume.ground else 0))
    out = {"FENCE_ENABLE": 1, "FENCE_ACTION": code, "FENCE_TYPE": int(fence_type) | bits,
           "FENCE_MARGIN": volume.margin}
    if volume.ceiling:
        out["FENCE_ALT_MAX"] = volume.ceiling - home_height
    if volume.ground:
        out["FENCE_ALT_MIN"] = volume.ground_height - home_height
    return out


def describe(items):
    """A short description of fence items: ``"inclusion polygon (4 vertices), exclusion circle
    (r 2.0 m)"``."""
    parts, seq = [], 0
    while seq < len(items):
        item = items[seq]
        sense = "inclusion" if item.command in INCLUSIONS else "exclusion"
        if item.command in POLYGONS:
            count = max(int(item.param1 + 0.5), 1)
            parts.append(f"{sense} polygon ({count} vertices)")
            seq += count
            continue
        if item.command in CIRCLES:
            parts.append(f"{sense} circle (r {item.param1:g} m)")
        seq += 1
    return ", ".join(parts) or "no zones"
