"""ENU/FLU <-> NED/FRD conversions: one definition checked against rotation matrices, against
Drake's rotations, and the geodetic projection against PX4's figures."""

import numpy as np
from pydrake.math import RollPitchYaw, RotationMatrix
from scipy.spatial.transform import Rotation

from drake_vrb.math.rotations import euler_rates_to_body_rates, rotation_from_rpy
from drake_vrb.mavlink import frames

RNG = np.random.default_rng(7)


def test_vectors_swap_east_north_and_flip_up():
    v = np.array([[1.0, 2.0, 3.0], [-4.0, 0.5, -6.0]])
    np.testing.assert_array_equal(frames.enu_to_ned(v), [[2.0, 1.0, -3.0], [0.5, -4.0, 6.0]])
    np.testing.assert_array_equal(frames.ned_to_enu(frames.enu_to_ned(v)), v)
    np.testing.assert_array_equal(frames.enu_to_ned(v), v @ frames.ENU_TO_NED.T)
    # Positions, velocities and accelerations go through the same map: a velocity stays the
    # derivative of a position.
    p = lambda t: np.array([np.sin(t), t ** 2, np.cos(2 * t)])  # noqa: E731
    dt = 1e-6
    velocity_enu = (p(1 + dt) - p(1 - dt)) / (2 * dt)
    velocity_ned = (frames.enu_to_ned(p(1 + dt)) - frames.enu_to_ned(p(1 - dt))) / (2 * dt)
    np.testing.assert_allclose(velocity_ned, frames.enu_to_ned(velocity_enu), atol=1e-8)


def test_yaw_heading_conventions():
    # ENU yaw 0 = facing east = NED heading 90 deg; ENU yaw 90 deg = north = NED heading 0.
    np.testing.assert_allclose(frames.yaw_enu_to_ned([0.0, np.pi / 2, np.pi, -np.pi / 2]),
                               [np.pi / 2, 0.0, -np.pi / 2, -np.pi], atol=1e-15)
    yaw = RNG.uniform(-np.pi, np.pi, 50)
    np.testing.assert_allclose(np.cos(frames.yaw_ned_to_enu(frames.yaw_enu_to_ned(yaw)) - yaw), 1.0)
    # Headings are directions: the NED heading's unit vector is the ENU yaw's, converted.
    east_north = np.c_[np.cos(yaw), np.sin(yaw), np.zeros_like(yaw)]
    heading = frames.yaw_enu_to_ned(yaw)
    np.testing.assert_allclose(frames.enu_to_ned(east_north), np.c_[np.cos(heading), np.sin(heading), 0 * yaw],
                               atol=1e-12)


def test_euler_angles_and_rotations_describe_the_same_attitude():
    rpy = RNG.uniform([-1.2, -1.2, -np.pi], [1.2, 1.2, np.pi], (40, 3))
    R_ENU_FLU = rotation_from_rpy(rpy)
    R_NED_FRD = frames.rotation_enu_to_ned(R_ENU_FLU)
    # A body vector seen in both conventions is the same physical vector.
    body_flu = RNG.normal(size=(40, 3))
    world_enu = np.einsum("nij,nj->ni", R_ENU_FLU, body_flu)
    world_ned = np.einsum("nij,nj->ni", R_NED_FRD, frames.flu_to_frd(body_flu))
    np.testing.assert_allclose(world_ned, frames.enu_to_ned(world_enu), atol=1e-12)
    # The closed-form Euler conversion equals the rotation-matrix one (Drake's RollPitchYaw).
    rpy_ned = frames.rpy_enu_to_ned(rpy)
    for k in range(len(rpy)):
        got = RotationMatrix(RollPitchYaw(rpy_ned[k]))
        assert (got.inverse() @ RotationMatrix(R_NED_FRD[k])).IsNearlyIdentity(1e-12)
    np.testing.assert_allclose(frames.rpy_ned_to_enu(rpy_ned), rpy, atol=1e-12)


def test_quaternions_round_trip_and_match_the_rotation():
    rpy = RNG.uniform([-1.2, -1.2, -np.pi], [1.2, 1.2, np.pi], (30, 3))
    q = frames.ned_quaternion_from_enu_rpy(rpy)
    assert np.all(q[:, 0] >= 0) and np.allclose(np.linalg.norm(q, axis=1), 1.0)
    np.testing.assert_allclose(frames.enu_rpy_from_ned_quaternion(q), rpy, atol=1e-12)
    np.testing.assert_allclose(frames.rotation_from_quaternion(3.0 * q),  # normalized first
                               Rotation.from_quat(q, scalar_first=True).as_matrix(), atol=1e-14)
    scipy_q = Rotation.from_euler("ZYX", rpy[:, ::-1]).as_quat(scalar_first=True)
    np.testing.assert_allclose(frames.quaternion_from_rpy(rpy), scipy_q * np.sign(scipy_q[:, :1]), atol=1e-14)
    # Level, facing north (ENU yaw 90 deg) is the identity in NED/FRD.
    np.testing.assert_allclose(frames.ned_quaternion_from_enu_rpy([[0.0, 0.0, np.pi / 2]]), [[1, 0, 0, 0]],
                               atol=1e-15)
    # A yaw of 90 deg to the east in NED is a quaternion about +z (down) by +90 deg.
    w = np.cos(np.pi / 4)
    np.testing.assert_allclose(frames.ned_quaternion_from_enu_rpy([[0.0, 0.0, 0.0]]), [[w, 0, 0, w]], atol=1e-15)


def test_body_rates_flip_y_and_z():
    rpy = np.array([[0.1, -0.2, 0.3]])
    rates = np.array([[0.4, 0.5, -0.6]])
    body = euler_rates_to_body_rates(rpy, rates)
    np.testing.assert_array_equal(frames.flu_to_frd(body), body * [1, -1, -1])
    # A counter-clockwise (ENU) yaw rate is a negative NED yaw rate.
    assert frames.flu_to_frd(euler_rates_to_body_rates(np.zeros((1, 3)), np.array([[0, 0, 1.0]])))[0, 2] == -1.0


def test_geodetic_projection_round_trip_and_scale():
    reference = (47.397742, 8.545594, 488.0)
    ned = RNG.uniform(-500, 500, (100, 3))
    lat, lon, alt = frames.ned_to_geodetic(ned, reference)
    np.testing.assert_allclose(frames.geodetic_to_ned(lat, lon, alt, reference), ned, atol=1e-6)
    # 1e-5 deg of latitude is 1.112 m north on PX4's 6371 km sphere; altitude up is NED down.
    np.testing.assert_allclose(frames.geodetic_to_ned(reference[0] + 1e-5, reference[1], 490.0, reference),
                               [np.radians(1e-5) * 6371000.0, 0.0, -2.0], atol=1e-6)
    np.testing.assert_allclose(frames.geodetic_to_ned(*reference, reference), [0, 0, 0], atol=1e-12)
