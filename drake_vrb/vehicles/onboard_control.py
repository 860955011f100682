"""The simulated vehicles' onboard flight controller: a cascade of the kind PX4 runs
(``mc_pos_control`` -> ``mc_att_control`` -> ``mc_rate_control``), vectorized over N vehicles.

Per vehicle, in the world frame (ENU, z up; the MAVLink edge converts from NED):

1. position P: ``v_sp = v_ff + Kp (p_sp - p)`` on every axis whose position is controlled (a NaN
   position component means "not controlled", PX4's convention; the velocity feed-forward then
   is the velocity setpoint of that axis), limited to the horizontal and vertical speed limits;
2. velocity PI: ``a_sp = a_ff + Kv (v_sp - v) + Ki int(v_sp - v)`` (NaN velocity: acceleration
   control), the integral clamped (anti-windup) and reset while the motors are off;
3. thrust vector ``F = m (a_sp + g e3)`` with PX4's limits: minimum thrust, tilt at most
   ``tilt_max`` from vertical, magnitude at most the maximum thrust with vertical priority;
4. attitude P: the commanded attitude has body z along F and the setpoint's heading (the current
   heading when the yaw is NaN); ``w_sp = -K_att e_R + R^T e3 yaw_rate_ff`` (body rates,
   clamped to the rate limits), with PX4's quaternion error ``e_R = 2 Im(q)``, q the unit
   quaternion (w >= 0) of ``R_sp^T R``: ``2 sin(theta / 2)`` about the error's axis, which is
   Lee's ``vee(R_sp^T R - R^T R_sp) / 2 = sin(theta)`` to third order but, unlike it, does not
   vanish at theta = 180 deg (a heading reversal, as MAVSDK's examples command, turns at once);
5. rate P: ``tau = J K_rate (w_sp - w) + w x J w``; thrust ``F . R e3``; rotors from Drake's
   "+" allocation, clamped and counted (``drake_vrb.quadrotor.se3.allocate_rotors_rows``).

Gains: the position and velocity loops and the limits are PX4's defaults (MPC_XY_P, MPC_Z_P,
MPC_*_VEL_P_ACC, MPC_*_VEL_I_ACC, MC_*RATE_MAX, MPC_TILTMAX_AIR, MPC_THR_MIN). The attitude loop
is that of a tuned small quadrotor (MC_ROLL_P = MC_PITCH_P = 12, MC_YAW_P = 5; PX4's generic
defaults are 6.5 and 2.8): with the defaults the paper's obstacle experiment, whose references
accelerate at up to 4 m/s^2 with 22 m/s^3 of jerk round the cylinders, is tracked to 24 cm at
worst and two quads touch; with these to 11 cm (3.7 and 1.8 cm RMS). PX4's rate gains are
normalized per airframe, so the rate loop is given as a bandwidth (1/s).

Attitude and rate targets (MAVLink SET_ATTITUDE_TARGET) enter below the position loops, as in
PX4's ``mc_att_control`` / ``mc_rate_control``: with a roll and pitch the commanded attitude is
their ZYX rotation with the setpoint's heading (step 4 unchanged; no tilt limit), with body rates
only they are the rate setpoint (step 5); the collective thrust is the given fraction of the
maximum (at least the minimum thrust), or -- without one (ArduCopter's climb-rate convention) --
what the vertical velocity loop asks for, divided by the cosine of the tilt.

Onboard setpoint layout (21 per vehicle, :data:`SETPOINT_SIZE`): ``[motors (1 spinning / 0
off), p (3), v (3), a (3), yaw, yaw_rate, max horizontal speed, max climb rate, max descent
rate, roll, pitch, body rates (3, FLU), thrust (fraction of the maximum)]``; world frame, m,
m/s, m/s^2, rad (ENU ZYX angles), rad/s; NaN = not controlled.
"""

import dataclasses
import math

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import LeafSystem, ValueProducer

from drake_vrb.math.checks import check_num_quads, check_positive
from drake_vrb.math.layouts import ROTOR_COUNT, STATE_SIZE
from drake_vrb.math.rotations import NEXT, PREV, cross_rows
from drake_vrb.quadrotor.params import QuadrotorParams
from drake_vrb.quadrotor.se3 import allocate_rotors_rows

SP_MOTORS = 0
SP_POSITION = slice(1, 4)
SP_VELOCITY = slice(4, 7)
SP_ACCELERATION = slice(7, 10)
SP_YAW = 10
SP_YAW_RATE = 11
SP_MAX_HORIZONTAL_SPEED, SP_MAX_CLIMB_RATE, SP_MAX_DESCENT_RATE = 12, 13, 14
SP_ATTITUDE = slice(15, 17)  # roll, pitch
SP_BODY_RATES = slice(17, 20)
SP_THRUST = 20
SETPOINT_SIZE = 21


@dataclasses.dataclass(frozen=True)
class CascadeGains:
    """Gains and limits of the onboard cascade (per axis x, y, z or roll, pitch, yaw)."""

    position_p: tuple = (0.95, 0.95, 1.0)  # 1/s: MPC_XY_P, MPC_Z_P
    velocity_p: tuple = (1.8, 1.8, 4.0)  # 1/s: MPC_XY_VEL_P_ACC, MPC_Z_VEL_P_ACC
    velocity_i: tuple = (0.4, 0.4, 2.0)  # 1/s^2: MPC_XY_VEL_I_ACC, MPC_Z_VEL_I_ACC
    velocity_i_limit: float = 3.0  # m/s^2: largest integral contribution
    attitude_p: tuple = (12.0, 12.0, 5.0)  # 1/s: MC_ROLL_P, MC_PITCH_P, MC_YAW_P of a tuned small quad
    rate_bandwidth: tuple = (40.0, 40.0, 15.0)  # 1/s
    max_rates: tuple = (math.radians(220.0), math.radians(220.0), math.radians(200.0))  # MC_*RATE_MAX
    tilt_max: float = math.radians(45.0)  # MPC_TILTMAX_AIR
    thrust_min_fraction: float = 0.12  # MPC_THR_MIN, of the maximum thrust

    def __post_init__(self):
        for name in ("position_p", "velocity_p", "velocity_i", "attitude_p", "rate_bandwidth", "max_rates"):
            value = np.asarray(getattr(self, name), dtype=float)
            if value.shape != (3,) or not np.all(np.isfinite(value)) or np.any(value <= 0):
                raise ValueError(f"CascadeGains.{name}: expected 3 positive numbers, got {getattr(self, name)!r}")
            object.__setattr__(self, name, tuple(value.tolist()))
        check_positive(self.velocity_i_limit, "CascadeGains.velocity_i_limit")
        if not 0.0 < self.tilt_max < 0.5 * math.pi:
            raise ValueError(f"CascadeGains.tilt_max: expected 0 < tilt_max < pi/2 rad, got {self.tilt_max}")
        if not 0.0 <= self.thrust_min_fraction < 1.0:
            raise ValueError(f"CascadeGains.thrust_min_fraction: expected [0, 1), got {self.thrust_min_fraction}")


def gain_columns(gains):
    """``(6, 3, 1)`` columns of a CascadeGains: position P, velocity P, velocity I, attitude P,
    rate bandwidth and rate limits (for broadcasting over ``(3, N)`` rows)."""
    return np.array([gains.position_p, gains.velocity_p, gains.velocity_i, gains.attitude_p,
                     gains.rate_bandwidth, gains.max_rates]).reshape(6, 3, 1)


def cascade_control(setpoint, state, integral, params, gains):
    """One evaluation of the cascade for N vehicles (module docstring, steps 1-5).

    Args:
        setpoint: ``(N, 21)`` onboard setpoints (layout in the module docstring).
        state: ``(N, 12)`` Drake quadrotor states.
        integral: ``(N, 3)`` velocity-error integrals (m).
        params: QuadrotorParams; gains: CascadeGains.
    Returns:
        ``(wrench (N, 4) [F, tau_x, tau_y, tau_z] body frame, velocity_error (N, 3))``: the
        error to integrate (zero on axes without velocity control and for motors off); the
        wrench of vehicles whose motors are off is zero.
    """
    wrench, velocity_error = cascade_control_rows(
        np.asarray(setpoint, dtype=float).T, np.asarray(state, dtype=float).T,
        np.asarray(integral, dtype=float).T, params, gains, gain_columns(gains))
    return wrench.T, velocity_error.T


def cascade_control_rows(S, X, integral, params, gains, columns):
    """:func:`cascade_control` COMPONENT-MAJOR: ``S`` (21, N), ``X`` (12, N), ``integral``
    (3, N), ``columns`` = ``gain_columns(gains)``; returns wrench rows (4, N) and the velocity
    error (3, N). One numpy call serves every vehicle (the per-call cost dominates)."""
    kp, kv, ki, k_att, k_rate, max_rates = columns
    motors = S[SP_MOTORS] > 0.5
    X = np.ascontiguousarray(X)
    sin, cos = np.sin(X[3:6]), np.cos(X[3:6])
    sr, sp, sy = sin
    cr, cp, cy = cos
    sp_sr, sp_cr = sp * sr, sp * cr
    R = np.array([[cy * cp, cy * sp_sr - sy * cr, cy * sp_cr + sy * sr],
                  [sy * cp, sy * sp_sr + cy * cr, sy * sp_cr - cy * sr],
                  [-sp, cp * sr, cp * cr]])
    rd, pd, yd = X[9], X[10], X[11]
    w = np.array([rd - sp * yd, cr * pd + sr * cp * yd, cr * cp * yd - sr * pd])

    # 1. Position P plus velocity feed-forward; NaN = axis not controlled.
    position_term = kp * (S[SP_POSITION] - X[0:3])
    v_ff = S[SP_VELOCITY]
    v_sp = np.where(np.isnan(position_term), v_ff, np.where(np.isnan(v_ff), position_term, v_ff + position_term))
    v_xy = np.where(np.isnan(v_sp[:2]), 0.0, v_sp[:2])
    horizontal = np.sqrt(v_xy[0] ** 2 + v_xy[1] ** 2)
    limit = S[SP_MAX_HORIZONTAL_SPEED]
    v_sp[:2] *= np.where(horizontal > limit, limit / np.maximum(horizontal, 1e-12), 1.0)
    v_sp[2] = np.clip(v_sp[2], -S[SP_MAX_DESCENT_RATE], S[SP_MAX_CLIMB_RATE])

    # 2. Velocity PI plus acceleration feed-forward.
    controlled = ~np.isnan(v_sp) & motors
    velocity_error = np.where(controlled, v_sp - X[6:9], 0.0)
    a_ff = S[SP_ACCELERATION]
    a_sp = np.where(np.isnan(a_ff), 0.0, a_ff) + kv * velocity_error + np.where(controlled, ki * integral, 0.0)

    # 3. Thrust vector with PX4's limits (vertical priority).
    f_max = ROTOR_COUNT * params.force_constant * params.max_rotor_thrust
    force = params.mass * a_sp
    force[2] = np.clip(force[2] + params.mass * params.gravity, gains.thrust_min_fraction * f_max, f_max)
    horizontal_force = np.sqrt(force[0] ** 2 + force[1] ** 2)
    allowed = np.minimum(force[2] * math.tan(gains.tilt_max), np.sqrt(f_max ** 2 - force[2] ** 2))
    force[:2] *= np.where(horizontal_force > allowed, allowed / np.maximum(horizontal_force, 1e-12), 1.0)

    # Attitude or rate targets: body z and the collective thrust as commanded.
    yaw = np.where(np.isnan(S[SP_YAW]), X[5], S[SP_YAW])
    attitude_target = ~np.isnan(S[SP_ATTITUDE.start])
    direct = attitude_target | ~np.isnan(S[SP_BODY_RATES.start])
    if direct.any():
        roll, pitch = np.where(attitude_target, S[SP_ATTITUDE], 0.0)
        z_target = np.array([np.cos(yaw) * np.sin(pitch) * np.cos(roll) + np.sin(yaw) * np.sin(roll),
                             np.sin(yaw) * np.sin(pitch) * np.cos(roll) - np.cos(yaw) * np.sin(roll),
                             np.cos(pitch) * np.cos(roll)])  # R_z(yaw) R_y(pitch) R_x(roll) e3
        z_target = np.where(attitude_target, z_target, R[:, 2])
        thrust_given = np.clip(S[SP_THRUST], gains.thrust_min_fraction, 1.0) * f_max
        thrust_climb = np.clip(force[2] / np.maximum(z_target[2], math.cos(gains.tilt_max)),
                               gains.thrust_min_fraction * f_max, f_max)
        collective = np.where(np.isnan(S[SP_THRUST]), thrust_climb, thrust_given)
        force = np.where(direct, collective * z_target, force)

    # 4. Attitude: body z along the force, the setpoint's heading (flatness's construction).
    b3 = force / np.sqrt((force * force).sum(axis=0))
    y_c = np.array([-np.sin(yaw), np.cos(yaw), np.zeros_like(yaw)])
    b1 = cross_rows(y_c, b3)
    b1 /= np.sqrt((b1 * b1).sum(axis=0))
    axes = np.array([b1, cross_rows(b3, b1), b3])  # axes[j, i] = component i of axis j
    e_R = attitude_error_rows(np.einsum("jin,ikn->jkn", axes, R))  # of R_sp^T R
    yaw_rate_ff = np.where(np.isnan(S[SP_YAW_RATE]), 0.0, S[SP_YAW_RATE])
    w_sp = -k_att * e_R + R[2] * yaw_rate_ff  # R^T e3 = row 2 of R
    rates_target = direct & ~attitude_target
    w_sp = np.clip(np.where(rates_target, S[SP_BODY_RATES], w_sp), -max_rates, max_rates)

    # 5. Rate P with the gyroscopic term; thrust along the current body z (the collective as
    # commanded for attitude and rate targets).
    J = params.inertia_matrix
    torque = J @ (k_rate * (w_sp - w)) + cross_rows(w, J @ w)
    thrust = np.maximum((force * R[:, 2]).sum(axis=0), 0.0)
    if direct.any():
        thrust = np.where(direct, np.sqrt((force * force).sum(axis=0)), thrust)
    wrench = np.concatenate([thrust[None], torque])
    wrench[:, ~motors] = 0.0
    return wrench, velocity_error


def attitude_error_rows(E):
    """``(3, N)`` attitude errors ``2 Im(q)`` of rotations ``E`` ``(3, 3, N)``, q their unit
    quaternions with w >= 0. Below 120 deg (4 w^2 = 1 + trace > 1) directly,
    ``vee(E - E^T) / (2 w)``; beyond, by Shepperd's method (each quaternion from its largest
    component, so exact at 180 deg too, where either sense of rotation is returned)."""
    antisymmetric = E[PREV, NEXT] - E[NEXT, PREV]  # 4 w (x, y, z)
    four_w2 = 1.0 + E[0, 0] + E[1, 1] + E[2, 2]
    if np.all(four_w2 > 1.0):
        return antisymmetric / np.sqrt(four_w2)
    symmetric = E + E.transpose(1, 0, 2)  # off-diagonal: 4 q_i q_j
    halves = 0.5 * np.sqrt(np.maximum(np.concatenate([four_w2[None], 2.0 * np.diagonal(E).T + 2.0 - four_w2]),
                                      0.0))  # |w|, |x|, |y|, |z|
    largest = halves.argmax(axis=0)
    q = np.empty((4, E.shape[2]))
    for k in np.unique(largest):
        rows = largest == k
        scale = 1.0 / (4.0 * halves[k, rows])
        if k == 0:
            q[:, rows] = np.concatenate([halves[:1, rows], antisymmetric[:, rows] * scale])
        else:
            q[0, rows] = antisymmetric[k - 1, rows] * scale
            q[1:, rows] = symmetric[k - 1, :, rows].T * scale
            q[k, rows] = halves[k, rows]
    return 2.0 * q[1:] * np.where(q[0] < 0.0, -1.0, 1.0)


class OnboardController(LeafSystem):
    """The onboard cascade (module docstring) for N simulated vehicles.

    .. pydrake_system::

        name: OnboardController
        input_ports:
        - setpoint
        - state
        output_ports:
        - rotor_thrusts

    ``setpoint`` (21N): onboard setpoints ``(N, 21)`` (module docstring). ``state`` (12N):
    ``(N, 12)`` Drake quadrotor states. ``rotor_thrusts`` (4N): Drake rotor inputs ``(N, 4)``,
    clamped to ``[0, max_rotor_thrust]``; zero for vehicles whose motors are off. The output is
    computed from the inputs when evaluated (direct feedthrough, as a plant stepping at
    ``period`` reads it at the start of each step); the velocity integrals and the count of
    clamped samples are discrete state updated every ``period``.
    """

    def __init__(self, num_quads, params, period, gains=None):
        super().__init__()
        self.num_quads = n = check_num_quads(num_quads, "OnboardController")
        if not isinstance(params, QuadrotorParams):
            raise TypeError(f"OnboardController params: expected QuadrotorParams, got {type(params).__name__}")
        self.params = params
        self.gains = CascadeGains() if gains is None else gains
        self._gain_columns = gain_columns(self.gains)
        self.period = check_positive(period, "OnboardController period")
        self._setpoint_port = self.DeclareVectorInputPort("setpoint", SETPOINT_SIZE * n)
        self._state_port = self.DeclareVectorInputPort("state", STATE_SIZE * n)
        self._integral_index = self.DeclareDiscreteState(3 * n)
        self._clamped_index = self.DeclareDiscreteState(n)
        zero = (np.zeros(ROTOR_COUNT * n), np.zeros(n, bool), np.zeros((n, 3)))
        self._command = self.DeclareCacheEntry(
            "rotor command, clamp flags and velocity errors",
            ValueProducer(allocate=lambda: AbstractValue.Make(zero), calc=self._calc_command),
            {self._setpoint_port.ticket(), self._state_port.ticket(), self.xd_ticket()})
        self._output = self.DeclareVectorOutputPort("rotor_thrusts", ROTOR_COUNT * n, self._calc_output,
                                                    {self._command.ticket()})
        self.DeclarePeriodicDiscreteUpdateEvent(self.period, 0.0, self._update)

    def get_setpoint_input_port(self):
        return self._setpoint_port

    def get_state_input_port(self):
        return self._state_port

    def get_rotor_thrusts_output_port(self):
        return self._output

    def _calc_command(self, context, value):
        n = self.num_quads
        setpoint = self._setpoint_port.Eval(context).reshape(n, SETPOINT_SIZE)
        state = self._state_port.Eval(context).reshape(n, STATE_SIZE)
        integral = context.get_discrete_state(self._integral_index).get_value().reshape(n, 3)
        wrench, velocity_error = cascade_control_rows(setpoint.T, state.T, integral.T, self.params,
                                                      self.gains, self._gain_columns)
        rotors, clamped = allocate_rotors_rows(wrench, self.params)
        value.set_value((rotors.T.reshape(-1), clamped & (wrench[0] > 0), velocity_error.T))

    def _calc_output(self, context, output):
        output.SetFromVector(self._command.Eval(context)[0])

    def _update(self, context, discrete_state):
        n = self.num_quads
        _, clamped, velocity_error = self._command.Eval(context)
        motors = self._setpoint_port.Eval(context).reshape(n, SETPOINT_SIZE)[:, SP_MOTORS] > 0.5
        integral = context.get_discrete_state(self._integral_index).get_value().reshape(n, 3)
        limit = self.gains.velocity_i_limit / np.asarray(self.gains.velocity_i)
        integral = np.where(motors[:, None], np.clip(integral + self.period * velocity_error, -limit, limit), 0.0)
        discrete_state.get_mutable_vector(self._integral_index).SetFromVector(integral.reshape(-1))
        counts = context.get_discrete_state(self._clamped_index).get_value()
        discrete_state.get_mutable_vector(self._clamped_index).SetFromVector(counts + clamped)

    def saturation_count(self, context):
        """Total (vehicle, update) samples with clamped rotors."""
        return int(context.get_discrete_state(self._clamped_index).get_value().sum())
