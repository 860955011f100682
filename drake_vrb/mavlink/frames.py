"""Frame conventions between drake-vrb and MAVLink, in one place.

drake-vrb works in a world frame W that is ENU (x east, y north, z up) and body frames that are
FLU (x forward, y left, z up), as Drake's QuadrotorPlant. MAVLink (PX4, ArduPilot) works in a
local NED frame L (x north, y east, z down) whose origin is the vehicle's own EKF origin, and in
FRD body frames (x forward, y right, z down). The conversions:

* positions, velocities, accelerations: ``v_L = [v_W.y, v_W.x, -v_W.z]`` (the map is its own
  inverse), after subtracting the W position of the vehicle's local origin for positions;
* body vectors and body rates: ``w_FRD = [w_FLU.x, -w_FLU.y, -w_FLU.z]``;
* yaw (heading): ``yaw_NED = pi/2 - yaw_ENU`` (0 = north, clockwise positive), yaw rates
  change sign;
* ZYX Euler angles: ``[roll, -pitch, pi/2 - yaw]``; rotations ``R_NED_FRD = T R_ENU_FLU F``
  with ``T`` the ENU->NED permutation and ``F = diag(1, -1, -1)``; quaternions ``[w, x, y, z]``
  of those rotations (MAVLink's ATTITUDE_QUATERNION order);
* geodetic coordinates: PX4's azimuthal equidistant projection about a reference point
  (``lib/geo``: mean Earth radius 6371 km), so that local NED offsets and latitude/longitude
  agree with what PX4 reports in LOCAL_POSITION_NED and GLOBAL_POSITION_INT.

All functions are vectorized over leading axes (``(..., 3)`` vectors, ``(...)`` angles).
"""

import numpy as np

from drake_vrb.math.rotations import rotation_to_rpy

EARTH_RADIUS = 6371000.0  # m, PX4's CONSTANTS_RADIUS_OF_EARTH

# Coordinates: v_NED = ENU_TO_NED @ v_ENU (a symmetric permutation with a sign, its own inverse).
ENU_TO_NED = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
FLU_TO_FRD = np.diag([1.0, -1.0, -1.0])
_SWAP = [1, 0, 2]
_FLIP_Z = np.array([1.0, 1.0, -1.0])
_FLIP_YZ = np.array([1.0, -1.0, -1.0])


def enu_to_ned(vector):
    """``(..., 3)`` ENU vectors (position, velocity, acceleration) as NED vectors."""
    return np.asarray(vector, dtype=float)[..., _SWAP] * _FLIP_Z


def ned_to_enu(vector):
    """``(..., 3)`` NED vectors as ENU vectors (the same permutation as :func:`enu_to_ned`)."""
    return enu_to_ned(vector)


def flu_to_frd(vector):
    """``(..., 3)`` body vectors or body rates, FLU -> FRD (and back: its own inverse)."""
    return np.asarray(vector, dtype=float) * _FLIP_YZ


frd_to_flu = flu_to_frd


def wrap_angle(angle):
    """Angles wrapped to [-pi, pi)."""
    return (np.asarray(angle, dtype=float) + np.pi) % (2.0 * np.pi) - np.pi


def yaw_enu_to_ned(yaw):
    """Heading: ENU yaw (0 = east, counter-clockwise) -> NED yaw (0 = north, clockwise)."""
    return wrap_angle(0.5 * np.pi - np.asarray(yaw, dtype=float))


def yaw_ned_to_enu(yaw):
    """Heading: NED yaw -> ENU yaw (the same reflection as :func:`yaw_enu_to_ned`)."""
    return yaw_enu_to_ned(yaw)


def rpy_enu_to_ned(rpy):
    """``(..., 3)`` ZYX angles of R_ENU_FLU -> ZYX angles of R_NED_FRD (the same attitude)."""
    rpy = np.asarray(rpy, dtype=float)
    return np.stack([rpy[..., 0], -rpy[..., 1], yaw_enu_to_ned(rpy[..., 2])], axis=-1)


def rpy_ned_to_enu(rpy):
    """``(..., 3)`` ZYX angles of R_NED_FRD -> ZYX angles of R_ENU_FLU."""
    rpy = np.asarray(rpy, dtype=float)
    return np.stack([rpy[..., 0], -rpy[..., 1], yaw_ned_to_enu(rpy[..., 2])], axis=-1)


def rotation_enu_to_ned(R_ENU_FLU):
    """``(..., 3, 3)`` rotations R_ENU_FLU -> R_NED_FRD = T R F."""
    return ENU_TO_NED @ np.asarray(R_ENU_FLU, dtype=float) @ FLU_TO_FRD


def rotation_ned_to_enu(R_NED_FRD):
    """``(..., 3, 3)`` rotations R_NED_FRD -> R_ENU_FLU = T R F (T and F are involutions)."""
    return rotation_enu_to_ned(R_NED_FRD)


def quaternion_from_rpy(rpy):
    """``(N, 3)`` ZYX angles -> ``(N, 4)`` unit quaternions ``[w, x, y, z]`` of Rz Ry Rx, w >= 0,
    in closed form (checked against scipy in tests/mavlink/test_frames.py)."""
    half = 0.5 * np.atleast_2d(np.asarray(rpy, dtype=float))
    (cr, cp, cy), (sr, sp, sy) = np.cos(half).T, np.sin(half).T
    q = np.stack([cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
                  cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy], axis=1)
    return q * np.where(q[:, :1] < 0.0, -1.0, 1.0)


def rotation_from_quaternion(q):
    """``(N, 4)`` quaternions ``[w, x, y, z]`` (normalized here) -> ``(N, 3, 3)`` rotations, in
    closed form (scipy's Rotation costs ~30 us a call; this runs for every telemetry message)."""
    q = np.asarray(q, dtype=float).reshape(-1, 4)
    w, x, y, z = (q * (1.0 / np.sqrt((q * q).sum(axis=1)))[:, None]).T
    R = np.empty((len(q), 3, 3))
    R[:, 0, 0], R[:, 0, 1], R[:, 0, 2] = 1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)
    R[:, 1, 0], R[:, 1, 1], R[:, 1, 2] = 2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)
    R[:, 2, 0], R[:, 2, 1], R[:, 2, 2] = 2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)
    return R


def ned_quaternion_from_enu_rpy(rpy):
    """``(N, 3)`` ZYX angles of R_ENU_FLU -> ``(N, 4)`` quaternions of R_NED_FRD (MAVLink's
    ATTITUDE_QUATERNION)."""
    return quaternion_from_rpy(rpy_enu_to_ned(np.atleast_2d(rpy)))


def enu_rpy_from_ned_quaternion(q):
    """``(N, 4)`` quaternions of R_NED_FRD -> ``(N, 3)`` ZYX angles of R_ENU_FLU."""
    return rotation_to_rpy(rotation_ned_to_enu(rotation_from_quaternion(q)))


def geodetic_to_ned(lat_deg, lon_deg, alt_m, reference):
    """Geodetic points -> ``(..., 3)`` NED offsets (m) from ``reference`` = (lat deg, lon deg,
    alt m), with PX4's azimuthal equidistant projection (``map_projection_project``)."""
    lat0, lon0 = np.radians(reference[0]), np.radians(reference[1])
    lat, lon = np.radians(np.asarray(lat_deg, dtype=float)), np.radians(np.asarray(lon_deg, dtype=float))
    cos_dlon = np.cos(lon - lon0)
    arg = np.clip(np.sin(lat0) * np.sin(lat) + np.cos(lat0) * np.cos(lat) * cos_dlon, -1.0, 1.0)
    c = np.arccos(arg)
    sin_c = np.sin(c)
    k = np.where(np.abs(c) > 0.0, c / np.where(sin_c == 0.0, 1.0, sin_c), 1.0)
    north = k * (np.cos(lat0) * np.sin(lat) - np.sin(lat0) * np.cos(lat) * cos_dlon) * EARTH_RADIUS
    east = k * np.cos(lat) * np.sin(lon - lon0) * EARTH_RADIUS
    down = float(reference[2]) - np.asarray(alt_m, dtype=float)
    return np.stack(np.broadcast_arrays(north, east, down), axis=-1)


def ned_to_geodetic(ned, reference):
    """``(..., 3)`` NED offsets from ``reference`` -> ``(lat deg, lon deg, alt m)`` arrays, the
    inverse of :func:`geodetic_to_ned` (PX4's ``map_projection_reproject``)."""
    ned = np.asarray(ned, dtype=float)
    lat0, lon0 = np.radians(reference[0]), np.radians(reference[1])
    x, y = ned[..., 0] / EARTH_RADIUS, ned[..., 1] / EARTH_RADIUS
    c = np.hypot(x, y)
    sin_c, cos_c = np.sin(c), np.cos(c)
    safe_c = np.where(c > 0.0, c, 1.0)
    lat = np.where(c > 0.0, np.arcsin(cos_c * np.sin(lat0) + x * sin_c * np.cos(lat0) / safe_c), lat0)
    lon = np.where(c > 0.0, lon0 + np.arctan2(y * sin_c, c * np.cos(lat0) * cos_c - x * np.sin(lat0) * sin_c),
                   lon0)
    return np.degrees(lat), np.degrees(lon), float(reference[2]) - ned[..., 2]
