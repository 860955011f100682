"""Geometric SE(3) tracking control with flatness feed-forward, and rotor allocation.

Lee, Leok, McClamroch, "Geometric tracking control of a quadrotor UAV on SE(3)", CDC 2010
(the paper's ref. [39]); the feed-forward (a_d, R_d, w_d, w_dot_d) comes from the flat
outputs (drake_vrb.quadrotor.flatness), which is what this project adds to common implementations that
feed forward only the acceleration and the yaw rate.

Frames: world W (z up), body B (x nose, y left, z up), R = R_WB. Drake state conventions
(Euler-angle RATES in state[9:12]) are converted to body rates here.
"""

import dataclasses

import numpy as np

from drake_vrb.math.rotations import NEXT, PREV, cross_rows
from drake_vrb.quadrotor.params import per_params_constants, torque_constants
from drake_vrb.quadrotor.plant import rotor_wrench_matrix


def _as_gain(name, value):
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 0:
        arr = np.full(3, float(arr))
    if arr.shape != (3,):
        raise ValueError(f"ControllerGains.{name}: expected a scalar or 3 numbers, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)) or np.any(arr <= 0):
        raise ValueError(f"ControllerGains.{name}: expected positive finite values, got {arr.tolist()}")
    return arr


@dataclasses.dataclass
class ControllerGains:
    """SE(3) controller gains, NORMALIZED so one set works across vehicle sizes.

    kp [1/s^2], kv [1/s]: position / velocity gains per unit mass (x, y, z world axes); the
        force is ``m (-kp * e_x - kv * e_v + a_d + g e3)``.
    kR [1/s^2], kw [1/s]: attitude / body-rate gains per unit inertia (body x, y, z); the
        torque feedback is ``-J (kR * e_R) - J (kw * e_w)``.

    Defaults: position as RotorPy's SE3Control (6.5, 6.5, 15) / (4, 4, 9); attitude
    kR = 544, kw = 46.6 (RotorPy's values, natural frequency 23 rad/s, damping ratio 1).
    Stable at hover for Drake's default quadrotor and the Crazyflie preset
    (tests/quadrotor/test_linearization.py checks the closed-loop eigenvalues).
    """

    kp: list[float] = dataclasses.field(default_factory=lambda: [6.5, 6.5, 15.0])
    kv: list[float] = dataclasses.field(default_factory=lambda: [4.0, 4.0, 9.0])
    kR: list[float] = dataclasses.field(default_factory=lambda: [544.0, 544.0, 544.0])
    kw: list[float] = dataclasses.field(default_factory=lambda: [46.64, 46.64, 46.64])

    def __post_init__(self):
        # Lists (not tuples) so that scenario files load into this class with yaml_load_typed.
        for name in ("kp", "kv", "kR", "kw"):
            setattr(self, name, _as_gain(name, getattr(self, name)).tolist())


def se3_control(state, reference, params, gains=None):
    """Lee et al. (2010) geometric tracking controller, vectorized over N quads.

    Args:
        state: ``(N, 12)`` Drake QuadrotorPlant states (float, or object arrays of AutoDiffXd
            / Expression for linearization).
        reference: drake_vrb.quadrotor.flatness.FlatReference for the same N quads (floats).
        params: QuadrotorParams.
        gains: ControllerGains (default ``ControllerGains()``).
    Returns:
        ``(N, 4)`` wrench ``[F (N), tau_x, tau_y, tau_z (N m, body frame)]``.

    Implementation (Lee et al., eqs. for f, e_R, e_Omega, M): the desired force
    ``A = m(-kp e_x - kv e_v + a_d + g e3)`` gives ``F = A . R e3``; the commanded attitude
    ``R_c`` has ``b3 = A / |A|`` and the flat yaw (body x axis = ``y_c x b3`` normalized, as in
    drake_vrb.quadrotor.flatness, so ``R_c`` equals the flatness ``R_d`` when the errors vanish); the
    angular feed-forward ``w_d, w_dot_d`` is the flatness one::

        e_R = 0.5 vee(R_c^T R - R^T R_c),   e_w = w - R^T R_c w_d
        tau = -J kR e_R - J kw e_w + w x J w - J (hat(w) R^T R_c w_d - R^T R_c w_dot_d)
    """
    gains = ControllerGains() if gains is None else gains
    axes = np.asarray(reference.rotation).transpose(2, 1, 0)
    rates = np.array([np.asarray(reference.body_rate).T, np.asarray(reference.body_rate_dot).T])
    return se3_control_rows(np.asarray(state).T, np.asarray(reference.position).T,
                            np.asarray(reference.velocity).T, np.asarray(reference.acceleration).T,
                            axes, rates, params, gains).T


def se3_control_rows(X, position, velocity, acceleration, axes, rates, params, gains):
    """:func:`se3_control` in component-major form (the controller's fast path).

    Args:
        X: ``(12, N)`` states, row k = Drake state component k (float or object).
        position, velocity, acceleration: ``(3, N)`` reference (world frame, m, m/s, m/s^2).
        axes: ``(3, 3, N)`` reference body axes, ``axes[j, i]`` = component i of axis j
            (world), i.e. ``R_d[:, i, j]``.
        rates: ``(2, 3, N)`` reference body rate and body angular acceleration (body frame).
        params: QuadrotorParams; gains: ControllerGains.
    Returns:
        ``(4, N)`` wrench rows ``[F, tau_x, tau_y, tau_z]``.

    Vectors are ``(3, N)`` blocks and matrices ``(3, 3, N)`` so one numpy call serves every
    quad and component (the per-call overhead, not arithmetic, is the cost at these sizes).
    """
    m, g = params.mass, params.gravity
    kp, kv, kR, kw = gain_columns(gains)
    # One contiguous copy: numpy's strided (transposed-view) loops cost several times more.
    X = np.ascontiguousarray(X)
    sin, cos = np.sin(X[3:6]), np.cos(X[3:6])
    sr, sp, sy = sin[0], sin[1], sin[2]
    cr, cp, cy = cos[0], cos[1], cos[2]
    sp_sr, sp_cr = sp * sr, sp * cr
    # R = Rz(yaw) Ry(pitch) Rx(roll), R[i, k] = entry (i, k) for every quad.
    R = np.array([[cy * cp, cy * sp_sr - sy * cr, cy * sp_cr + sy * sr],
                  [sy * cp, sy * sp_sr + cy * cr, sy * sp_cr - cy * sr],
                  [-sp, cp * sr, cp * cr]])
    rd, pd, yd = X[9], X[10], X[11]
    cp_yd = cp * yd
    wx, wy, wz = rd - sp * yd, cr * pd + sr * cp_yd, cr * cp_yd - sr * pd
    # w_cyclic[1:4] = [wy, wz, wx], w_cyclic[2:5] = [wz, wx, wy]: cross products by slicing.
    w_cyclic = np.array([wx, wy, wz, wx, wy])
    w = w_cyclic[:3]

    A = m * (acceleration - kp * (X[0:3] - position) - kv * (X[6:9] - velocity))
    A[2] += m * g
    thrust = (A * R[:, 2]).sum(axis=0)

    # Commanded attitude from the desired force and the reference heading. The reference's
    # body x axis projects horizontally onto [cos yaw, sin yaw], so y_c = e3 x x_ref / |.|.
    x_ref = axes[0]
    inv_h = 1.0 / np.sqrt(x_ref[0] ** 2 + x_ref[1] ** 2)
    cos_yaw, sin_yaw = x_ref[0] * inv_h, x_ref[1] * inv_h
    b3 = A / np.sqrt((A * A).sum(axis=0))
    # b1 = y_c x b3 with y_c = [-sin yaw, cos yaw, 0], written out.
    # |b1|^2 = b3z^2 (cos^2 + sin^2) + b1z^2.
    b3z = b3[2]
    b1z = -sin_yaw * b3[1] - cos_yaw * b3[0]
    inv_b1 = 1.0 / np.sqrt(b3z * b3z + b1z * b1z)
    b3z_inv = b3z * inv_b1
    b1x, b1y = cos_yaw * b3z_inv, sin_yaw * b3z_inv
    b1 = np.array([b1x, b1y, b1z * inv_b1, b1x, b1y])  # cyclic rows, as w_cyclic
    b2 = b3[NEXT] * b1[2:5] - b3[PREV] * b1[1:4]      # b3 x b1
    commanded_axes = np.array([b1[:3], b2, b3])

    E = np.einsum("jin,ikn->jkn", commanded_axes, R)  # R_c^T R
    e_R = 0.5 * (E[PREV, NEXT] - E[NEXT, PREV])   # vee(E - E^T) / 2
    # R^T R_c [w_d, w_dot_d] = E^T [w_d, w_dot_d] in one product.
    feed_forward = np.einsum("jkn,mjn->mkn", E, rates)
    w_d_body, w_dot_d_body = feed_forward[0], feed_forward[1]
    w_cross_w_d = w_cyclic[1:4] * w_d_body[PREV] - w_cyclic[2:5] * w_d_body[NEXT]
    alpha = w_dot_d_body - kR * e_R - kw * (w - w_d_body) - w_cross_w_d
    J, gyro = torque_constants(params)
    if gyro is None:
        torque = J @ alpha + cross_rows(w, J @ w)
    else:
        torque = J * alpha + gyro * (w_cyclic[1:4] * w_cyclic[2:5])  # w x J w, principal axes
    return np.concatenate([thrust[None], torque])


_GAIN_COLUMNS = {}


def gain_columns(gains):
    """``(4, 3, 1)`` columns kp, kv, kR, kw, cached by VALUE (ControllerGains is mutable)."""
    key = (*gains.kp, *gains.kv, *gains.kR, *gains.kw)
    columns = _GAIN_COLUMNS.get(key)
    if columns is None:
        if len(_GAIN_COLUMNS) >= 64:
            _GAIN_COLUMNS.clear()
        columns = _GAIN_COLUMNS[key] = np.array(key).reshape(4, 3, 1)
        columns.flags.writeable = False  # shared between calls
    return columns


@per_params_constants
def allocation_inverse(params):
    """``(4, 4)`` inverse of Drake's "+" rotor map: ``u = allocation_inverse(params) @ [F, Mx, My, Mz]``."""
    return np.linalg.inv(rotor_wrench_matrix(params))


def allocate_rotors(wrench, params):
    """Rotor inputs for body wrenches, inverting Drake's "+" allocation, then clamped.

    Args:
        wrench: ``(N, 4)`` ``[F, Mx, My, Mz]`` (N, N m, body frame).
        params: QuadrotorParams (kF, kM, L, max_rotor_thrust).
    Returns:
        rotor_thrusts: ``(N, 4)`` Drake inputs ``u`` clamped to ``[0, max_rotor_thrust]``.
        clamped: ``(N,)`` bool, True where any rotor of that quad was clamped (the achieved
            wrench then differs from the requested one; callers count these).
    """
    u, clamped = allocate_rotors_rows(np.asarray(wrench).T, params)
    return u.T, clamped


def allocate_rotors_rows(wrench, params):
    """:func:`allocate_rotors` component-major: ``(4, N)`` wrench rows -> ``(4, N)`` u, ``(N,)``."""
    u = allocation_inverse(params) @ wrench
    if u.dtype != object:
        high = params.max_rotor_thrust
        if u.size == 0 or (u.min() >= 0.0 and u.max() <= high):  # the common case: two reductions
            return u, np.zeros(u.shape[1], dtype=bool)
        clamped = ((u < 0.0) | (u > high)).any(axis=0)
        if clamped.any():
            u = np.clip(u, 0.0, high)
        return u, clamped
    # AutoDiffXd / Expression (linearization): the clamp is not differentiable, so a
    # linearization point where it acts is refused rather than silently smoothed.
    values = np.vectorize(_value_of, otypes=[float])(u)
    clamped = ((values < 0.0) | (values > params.max_rotor_thrust)).any(axis=0)
    if clamped.any():
        raise ValueError(f"allocate_rotors: rotor limits active for quads "
                         f"{np.nonzero(clamped)[0].tolist()} at a non-float evaluation "
                         "(linearization point must not saturate)")
    return u, clamped


def _value_of(x):
    return x.value() if hasattr(x, "value") else float(x.Evaluate())
