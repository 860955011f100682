"""The onboard cascade: hover is an equilibrium, NaN means "not controlled" per axis as in PX4,
limits hold, the integrator removes a model error, a moving target with feed-forward is
tracked closely on the airframe, the attitude error is PX4's quaternion error, and attitude and
rate targets set the attitude and the collective thrust."""

import dataclasses
import math

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from scipy.spatial.transform import Rotation

from drake_vrb.quadrotor.params import QuadrotorParams
from drake_vrb.vehicles.airframe import GroundedSwarmPlant
from drake_vrb.vehicles.onboard_control import (
    SETPOINT_SIZE,
    SP_ACCELERATION,
    SP_ATTITUDE,
    SP_BODY_RATES,
    SP_POSITION,
    SP_THRUST,
    SP_VELOCITY,
    SP_YAW,
    CascadeGains,
    OnboardController,
    attitude_error_rows,
    cascade_control,
)

H = 1.0 / 128.0
PARAMS = QuadrotorParams()
GAINS = CascadeGains()


def setpoint(position=(np.nan,) * 3, velocity=(np.nan,) * 3, acceleration=(np.nan,) * 3, yaw=np.nan,
             motors=1.0, limits=(12.0, 3.0, 1.5)):
    sp = np.full(SETPOINT_SIZE, np.nan)
    sp[0] = motors
    sp[SP_POSITION], sp[SP_VELOCITY], sp[SP_ACCELERATION] = position, velocity, acceleration
    sp[SP_YAW] = yaw
    sp[12:15] = limits
    return sp[None]


def hover_state(position=(0.0, 0.0, 2.0), yaw=0.0):
    state = np.zeros((1, 12))
    state[0, :3] = position
    state[0, 5] = yaw
    return state


def test_hover_at_the_target_is_an_equilibrium():
    wrench, error = cascade_control(setpoint((0, 0, 2), yaw=0.0), hover_state(), np.zeros((1, 3)), PARAMS, GAINS)
    np.testing.assert_allclose(wrench, [[PARAMS.mass * PARAMS.gravity, 0, 0, 0]], atol=1e-12)
    np.testing.assert_array_equal(error, np.zeros((1, 3)))


def test_nan_axes_are_not_controlled():
    state = hover_state()
    # Velocity only on x (position NaN): the velocity setpoint is the feed-forward itself.
    _, error = cascade_control(setpoint((np.nan, 0, 2), velocity=(1.5, np.nan, np.nan)), state, np.zeros((1, 3)),
                               PARAMS, GAINS)
    np.testing.assert_allclose(error, [[1.5, 0.0, 0.0]])
    # Position only: the position loop's P term.
    _, error = cascade_control(setpoint((1.0, 0, 2)), state, np.zeros((1, 3)), PARAMS, GAINS)
    np.testing.assert_allclose(error, [[GAINS.position_p[0] * 1.0, 0.0, 0.0]])
    # Acceleration only on z (no position, no velocity): no velocity control, the force is m (a + g).
    wrench, error = cascade_control(setpoint((0, 0, np.nan), acceleration=(0, 0, 1.0)), state, np.ones((1, 3)),
                                    PARAMS, GAINS)
    assert error[0, 2] == 0.0
    np.testing.assert_allclose(wrench[0, 0], PARAMS.mass * (PARAMS.gravity + 1.0))
    # Motors off: nothing.
    wrench, error = cascade_control(setpoint((5, 5, 5), motors=0.0), state, np.zeros((1, 3)), PARAMS, GAINS)
    assert np.all(wrench == 0) and np.all(error == 0)


def test_speed_limits():
    _, error = cascade_control(setpoint((100.0, 100.0, 100.0), limits=(5.0, 2.0, 1.0)), hover_state(),
                               np.zeros((1, 3)), PARAMS, GAINS)
    np.testing.assert_allclose(np.hypot(*error[0, :2]), 5.0)
    np.testing.assert_allclose(error[0, 2], 2.0)
    _, error = cascade_control(setpoint((0, 0, -100.0), limits=(5.0, 2.0, 1.0)), hover_state(), np.zeros((1, 3)),
                               PARAMS, GAINS)
    np.testing.assert_allclose(error[0, 2], -1.0)


def fly(setpoint_of_time, duration, initial_positions, params=PARAMS, controller_params=PARAMS, log_every=8,
        initial_velocities=None):
    """Closed loop: OnboardController + GroundedSwarmPlant; returns times and (T, N, 12) states."""
    n = len(initial_positions)
    builder = DiagramBuilder()
    controller = builder.AddSystem(OnboardController(n, controller_params, H))
    plant = builder.AddSystem(GroundedSwarmPlant(n, params, H, np.zeros((n, 3))))
    builder.Connect(plant.get_state_output_port(), controller.get_state_input_port())
    builder.Connect(controller.get_rotor_thrusts_output_port(), plant.get_rotor_thrusts_input_port())
    builder.ExportInput(controller.get_setpoint_input_port(), "setpoint")
    diagram = builder.Build()
    simulator = Simulator(diagram)
    root = simulator.get_mutable_context()
    state = np.zeros((n, 12))
    state[:, :3] = initial_positions
    if initial_velocities is not None:
        state[:, 6:9] = initial_velocities
    plant.GetMyMutableContextFromRoot(root).SetDiscreteState(state.reshape(-1))
    times, states = [], []
    for k in range(int(round(duration / H))):
        t = k * H
        diagram.get_input_port(0).FixValue(root, setpoint_of_time(t).reshape(-1))
        simulator.AdvanceTo(t + H)
        if k % log_every == 0:
            times.append(t + H)
            states.append(plant.swarm_state(plant.GetMyContextFromRoot(root)).copy())
    return np.array(times), np.array(states), controller.saturation_count(controller.GetMyContextFromRoot(root))


def circle(t, radius=2.0, w=0.6):
    p = [radius * np.sin(w * t), radius * np.cos(w * t) - radius, 2.0]
    v = [radius * w * np.cos(w * t), -radius * w * np.sin(w * t), 0.0]
    a = [-radius * w * w * np.sin(w * t), -radius * w * w * np.cos(w * t), 0.0]
    return np.array(p), np.array(v), np.array(a)


@pytest.mark.parametrize("feed_forward", [True, False])
def test_a_moving_target_with_feed_forward_is_tracked(feed_forward):
    def sp(t):
        p, v, a = circle(t)
        return setpoint(p, v if feed_forward else (0, 0, 0), a if feed_forward else (0, 0, 0), yaw=0.3)

    times, states, saturated = fly(sp, 10.0, [circle(0.0)[0]], initial_velocities=[circle(0.0)[1]])
    late = times > 2.0
    error = np.linalg.norm(states[late, 0, :3] - np.array([circle(t - H)[0] for t in times[late]]), axis=1)
    if feed_forward:
        assert error.max() < 0.05 and saturated == 0  # the 1.2 m/s circle, PX4-style loops
        np.testing.assert_allclose(states[late, 0, 5], 0.3, atol=0.01)
    else:
        assert error.max() > 0.3  # the same loops without feed-forward lag far behind


def test_integral_action_removes_a_mass_error_and_the_tilt_is_limited():
    heavy = dataclasses.replace(PARAMS, mass=1.15 * PARAMS.mass)
    times, states, _ = fly(lambda t: setpoint((0, 0, 2.0), yaw=0.0), 10.0, [[0.0, 0.0, 2.0]], params=heavy)
    assert states[len(times) // 4, 0, 2] < 1.95  # it sags first ...
    np.testing.assert_allclose(states[-1, 0, :3], [0, 0, 2.0], atol=0.02)  # ... then the integral lifts it
    # A 20 m/s^2 sideways acceleration request: the tilt stays at MPC_TILTMAX_AIR (45 deg).
    times, states, _ = fly(lambda t: setpoint((np.nan, 0, 5.0), (np.nan, 0, 0), (20.0, 0, 0), yaw=0.0), 1.5,
                           [[0.0, 0.0, 5.0]])
    tilt = np.degrees(np.arccos(np.cos(states[:, 0, 3]) * np.cos(states[:, 0, 4])))
    assert 40.0 < tilt.max() < 46.0 and math.isclose(states[-1, 0, 2], 5.0, abs_tol=0.2)


def test_attitude_error_is_the_quaternion_error_and_turns_a_heading_reversal():
    """``2 Im(q)`` of R_sp^T R against scipy's quaternions (w >= 0; exact to rounding), Lee's
    ``sin(theta)`` error to third order for small angles, and full size at 180 deg."""
    rotations = Rotation.random(500, random_state=3)
    q = rotations.as_quat()  # x, y, z, w
    q *= np.where(q[:, 3:] < 0.0, -1.0, 1.0)
    np.testing.assert_allclose(attitude_error_rows(rotations.as_matrix().transpose(1, 2, 0)), 2.0 * q[:, :3].T,
                               atol=1e-12)
    rotvec = np.array([0.01, -0.02, 0.005])
    small = Rotation.from_rotvec([rotvec]).as_matrix().transpose(1, 2, 0)
    lee = 0.5 * (small - small.transpose(1, 0, 2))[[2, 0, 1], [1, 2, 0]]
    theta = np.linalg.norm(rotvec)  # 2 sin(theta / 2) - sin(theta) = theta^3 / 8 + O(theta^5)
    np.testing.assert_allclose(attitude_error_rows(small), lee, atol=1.01 * theta ** 3 / 8)
    reversal = Rotation.from_rotvec([[0.0, 0.0, np.pi]]).as_matrix().transpose(1, 2, 0)
    assert np.linalg.norm(attitude_error_rows(reversal)) == pytest.approx(2.0)
    # Hovering facing east, asked to face west: the yaw rate setpoint is at its limit at once.
    wrench, _ = cascade_control(setpoint((0, 0, 2), yaw=np.pi), hover_state(yaw=0.0), np.zeros((1, 3)), PARAMS, GAINS)
    assert abs(wrench[0, 3]) > 1e-3


def attitude_setpoint(roll=np.nan, pitch=np.nan, yaw=np.nan, rates=(np.nan,) * 3, thrust=np.nan, velocity_z=np.nan):
    sp = setpoint(velocity=(np.nan, np.nan, velocity_z), yaw=yaw)
    sp[0, SP_ATTITUDE], sp[0, SP_BODY_RATES], sp[0, SP_THRUST] = (roll, pitch), rates, thrust
    return sp


def test_attitude_and_rate_targets_set_the_attitude_and_the_collective_thrust():
    f_max = 4 * PARAMS.force_constant * PARAMS.max_rotor_thrust
    state = hover_state()
    # Level at the commanded attitude: no torque, the thrust the fraction of the maximum.
    wrench, _ = cascade_control(attitude_setpoint(0.0, 0.0, 0.0, thrust=0.6), state, np.zeros((1, 3)), PARAMS, GAINS)
    np.testing.assert_allclose(wrench[0], [0.6 * f_max, 0, 0, 0], atol=1e-12)
    # Thrust below the minimum is raised to it (PX4's MPC_THR_MIN keeps the motors turning).
    wrench, _ = cascade_control(attitude_setpoint(0.0, 0.0, 0.0, thrust=0.0), state, np.zeros((1, 3)), PARAMS, GAINS)
    assert wrench[0, 0] == pytest.approx(GAINS.thrust_min_fraction * f_max)
    # A roll of 30 deg (ZYX angles of R_WB, FLU: +roll about +x) from level: torque about +x.
    wrench, _ = cascade_control(attitude_setpoint(np.radians(30.0), 0.0, 0.0, thrust=0.5), state, np.zeros((1, 3)),
                                PARAMS, GAINS)
    assert wrench[0, 1] > 0 and abs(wrench[0, 2]) < 1e-9
    # Settled at the commanded attitude, the thrust is not projected: the collective as asked.
    tilted = state.copy()
    tilted[0, 3] = np.radians(30.0)
    wrench, _ = cascade_control(attitude_setpoint(np.radians(30.0), 0.0, 0.0, thrust=0.5), tilted, np.zeros((1, 3)),
                                PARAMS, GAINS)
    np.testing.assert_allclose(wrench[0], [0.5 * f_max, 0, 0, 0], atol=1e-9)
    # Without a thrust (ArduCopter's climb rate), the vertical velocity loop sets it: holding
    # 0 m/s while tilted 30 deg takes m g / cos 30.
    wrench, error = cascade_control(attitude_setpoint(np.radians(30.0), 0.0, 0.0, velocity_z=0.0), tilted,
                                    np.zeros((1, 3)), PARAMS, GAINS)
    assert wrench[0, 0] == pytest.approx(PARAMS.mass * PARAMS.gravity / np.cos(np.radians(30.0)))
    np.testing.assert_array_equal(error, np.zeros((1, 3)))
    # Body rates only: the rate loop tracks them (torque J k_rate w_sp from rest).
    wrench, _ = cascade_control(attitude_setpoint(rates=(0.0, 0.0, 1.0), thrust=0.4), state, np.zeros((1, 3)),
                                PARAMS, GAINS)
    np.testing.assert_allclose(wrench[0, 1:], PARAMS.inertia_matrix @ [0, 0, GAINS.rate_bandwidth[2] * 1.0],
                               atol=1e-12)
    assert wrench[0, 0] == pytest.approx(0.4 * f_max)


def test_an_attitude_target_is_flown():
    """On the airframe: 30 deg of roll at 60 % thrust for 1 s from a hover is reached within
    0.3 s (attitude P 12/s behind a 40/s rate loop) and accelerates it sideways at
    0.6 f_max sin 30 / m = 7.4 m/s^2 (2 % for the roll's rise)."""
    f_max = 4 * PARAMS.force_constant * PARAMS.max_rotor_thrust
    roll = np.radians(30.0)
    times, states, _ = fly(lambda t: attitude_setpoint(roll, 0.0, 0.0, thrust=0.6), 1.0, [[0.0, 0.0, 5.0]],
                           log_every=1)
    settled = times > 0.3
    np.testing.assert_allclose(states[settled, 0, 3], roll, atol=np.radians(1.0))
    late = times > 0.5
    slope = np.polyfit(times[late], states[late, 0, 7], 1)[0]  # world y velocity: +roll tilts body z to -y
    assert slope == pytest.approx(-0.6 * f_max * np.sin(roll) / PARAMS.mass, rel=0.02)
