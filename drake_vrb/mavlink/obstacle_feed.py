"""A moving obstacle fed live over MAVLink: another aircraft's position as it reports it.

``MavlinkObstacleFeed`` listens on one UDP port (loopback unless the scenario names another
host; :func:`drake_vrb.mavlink.link.open_udp_link` warns otherwise) for the messages of one
system id and turns the newest into the world frame (ENU, the scenario's origin):

* ``GLOBAL_POSITION_INT``: lat, lon (1e-7 deg), alt (mm above MSL), vx, vy, vz (cm/s NED), hdg;
* ``ADSB_VEHICLE``: lat, lon, altitude (mm), heading (cdeg), hor_velocity and ver_velocity
  (cm/s, up positive), as a transponder broadcasts it;
* ``LOCAL_POSITION_NED``: x, y, z and vx, vy, vz (m, m/s, NED about the world origin).

Geodetic positions use PX4's azimuthal equidistant projection about ``origin``
(:func:`drake_vrb.mavlink.frames.geodetic_to_ned`), the one the simulated vehicles use.
"""

import math

import numpy as np

from drake_vrb.mavlink.frames import geodetic_to_ned, ned_to_enu, yaw_ned_to_enu
from drake_vrb.mavlink.link import open_udp_link, parse_udp_endpoints

OBSERVER_SYSTEM_ID, OBSERVER_COMPONENT_ID = 255, 190   # a ground station's ids (MAV_COMP_ID_MISSIONPLANNER)


class MavlinkObstacleFeed:
    """The newest report of one system (``geometry.movers.LiveFeed`` settings); ``poll(now)``
    returns ``(position (3,), rpy (3,), velocity (3,))`` in the world frame, or None when nothing
    new arrived. ``reports`` and ``ignored`` count what was used and what came from others."""

    def __init__(self, live, where="obstacle feed"):
        endpoints = parse_udp_endpoints(live.endpoint)
        if len(endpoints) != 1 or endpoints[0].mode != "udpin" or len(endpoints[0].ports) != 1:
            raise ValueError(f"{where}.live.endpoint: expected one udpin:HOST:PORT, got {live.endpoint!r}")
        endpoint = endpoints[0]
        self.system_id, self.message = int(live.system_id), live.message
        self.origin = np.asarray(live.origin, float) if live.origin else None
        self.link = open_udp_link((endpoint.host, endpoint.ports[0]), system_id=OBSERVER_SYSTEM_ID,
                                  component_id=OBSERVER_COMPONENT_ID, reply_to_peers=False,
                                  purpose=f"{where} (system {self.system_id})")
        self.reports = self.ignored = 0

    def poll(self, now=None):
        newest = None
        for message, _ in self.link.receive():
            if message.get_srcSystem() == self.system_id and message.get_type() == self.message:
                newest = message
                self.reports += 1
            else:
                self.ignored += 1
        return None if newest is None else self.world_pose(newest)

    def world_pose(self, m):
        """``(position, rpy, velocity)`` (ENU world) of one report."""
        kind = m.get_type()
        if kind == "LOCAL_POSITION_NED":
            ned, velocity_ned = np.array([m.x, m.y, m.z]), np.array([m.vx, m.vy, m.vz])
            yaw = math.atan2(m.vy, m.vx) if math.hypot(m.vx, m.vy) > 0.1 else 0.0
        else:
            if kind == "GLOBAL_POSITION_INT":
                altitude = m.alt * 1e-3
                velocity_ned = np.array([m.vx, m.vy, m.vz]) * 1e-2
                heading = m.hdg * 1e-2 if m.hdg != 65535 else math.degrees(math.atan2(m.vy, m.vx))
            else:   # ADSB_VEHICLE
                altitude, heading = m.altitude * 1e-3, m.heading * 1e-2
                speed = m.hor_velocity * 1e-2
                velocity_ned = np.array([speed * math.cos(math.radians(heading)),
                                         speed * math.sin(math.radians(heading)), -m.ver_velocity * 1e-2])
            ned = geodetic_to_ned(m.lat * 1e-7, m.lon * 1e-7, altitude, self.origin)
            yaw = math.radians(heading)
        return ned_to_enu(ned), np.array([0.0, 0.0, yaw_ned_to_enu(yaw)]), ned_to_enu(velocity_ned)

    def close(self):
        self.link.close()
