"""Differential flatness of the quadrotor: flat outputs -> Drake state and rotor thrusts.

The flat outputs of N quads are a jet ``(N, 5, 4)``: derivative order 0..4 of
``[x, y, z, yaw]`` (world frame, z up, m and rad; yaw is the body's ZYX yaw = Drake state[5]).
The endogenous transformation (paper Sec. III, the map behind eq. (1); Mellinger & Kumar,
with the body x axis chosen as Faessler et al. do so that the body's ZYX yaw IS the flat yaw):

    t   = a + g e3,   f = m |t|,   z_b = t / |t|
    y_c = [-sin yaw, cos yaw, 0],   x_b = (y_c x z_b) / |y_c x z_b|,   y_b = z_b x x_b
    R   = [x_b y_b z_b],   hat(w) = R^T R',   w' = vee(R^T R'' - hat(w)^2)
    tau = J w' + w x J w

``flat_to_reference`` projects the order-2 jet of R onto the body axes by hand (closed form,
about 70 numpy calls for any N, no per-quad loop: it runs every controller step); the work
is done component-major by ``reference_rows``, which the controller's fast path uses
directly.
``flat_to_reference_jets`` carries R as a jet with the generic arithmetic of
:mod:`drake_vrb.math.jets` (slower; an independent implementation, checked equal to 1e-12
in tests/quadrotor/test_flatness.py). Both are exact to round-off: no finite differences anywhere.
"""

import math
from typing import NamedTuple

import numpy as np

from drake_vrb.math import jets
from drake_vrb.math.layouts import flat_index
from drake_vrb.math.rotations import (
    NEXT,
    PREV,
    body_rates_to_euler_rates,
    columns,
    cross_last,
    cross_rows,
    rotation_to_rpy,
)
from drake_vrb.quadrotor.params import torque_constants
from drake_vrb.quadrotor.plant import rotor_wrench_matrix

# Below this mass-normalized thrust (m/s^2) the body z axis is undefined (free fall).
MIN_SPECIFIC_THRUST = 1e-6


class FlatReference(NamedTuple):
    """Feed-forward for N quads (world frame unless noted; SI units).

    position, velocity, acceleration: ``(N, 3)``; rotation: ``(N, 3, 3)`` R_WB (columns are
    the body axes in world); body_rate, body_rate_dot: ``(N, 3)`` body frame, rad/s, rad/s^2;
    thrust: ``(N,)`` collective thrust in N; torque: ``(N, 3)`` body frame, N m.
    position / velocity / acceleration (and the rest) are transposed views of the
    component-major :class:`ReferenceRows`.
    """
    position: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray
    rotation: np.ndarray
    body_rate: np.ndarray
    body_rate_dot: np.ndarray
    thrust: np.ndarray
    torque: np.ndarray


class ReferenceRows(NamedTuple):
    """The feed-forward of :class:`FlatReference`, COMPONENT-MAJOR (last axis = quad).

    flat: ``(20, N)`` copy of the flat outputs, row ``4 k + i`` = derivative order k of
    component i of ``[x, y, z, yaw]`` (so position = rows 0..2, velocity 4..6, acceleration
    8..10); axes: ``(3, 3, N)``, ``axes[j, i]`` = component i of body axis j (world), i.e.
    ``R[:, i, j]``; rates: ``(2, 3, N)`` body rate and body angular acceleration (body frame);
    thrust: ``(N,)`` N; torque: ``(3, N)`` N m, body frame.
    """
    flat: np.ndarray
    axes: np.ndarray
    rates: np.ndarray
    thrust: np.ndarray
    torque: np.ndarray

    @property
    def position(self):
        """``(3, N)`` m, world."""
        return self.flat[POSITION_ROWS]

    @property
    def velocity(self):
        """``(3, N)`` m/s, world."""
        return self.flat[VELOCITY_ROWS]

    @property
    def acceleration(self):
        """``(3, N)`` m/s^2, world."""
        return self.flat[ACCELERATION_ROWS]


def _check_flat(flat):
    """``flat`` as a float array (or as it is, an object array of AutoDiffXd: the controller's
    derivatives with respect to its reference), checked."""
    flat = np.asarray(flat)
    flat = flat if flat.dtype == object else flat.astype(float, copy=False)
    if flat.ndim != 3 or flat.shape[1:] != (5, 4):
        raise ValueError(f"flat outputs: expected shape (N, 5, 4) (derivative order 0..4 of "
                         f"[x, y, z, yaw]), got {flat.shape}")
    if flat.dtype == object:
        return flat
    # One reduction on the fast path; a non-finite sum (or an overflowing one) is looked at.
    if not math.isfinite(flat.sum()) and not np.isfinite(flat).all():
        bad = np.unique(np.nonzero(~np.isfinite(flat))[0])
        raise ValueError(f"flat outputs: non-finite values for quads {bad.tolist()}")
    return flat


def _rows(order):
    """Rows of the x, y, z components of derivative ``order`` in the (20, N) layout."""
    return slice(flat_index(order, 0), flat_index(order, 3))


POSITION_ROWS, VELOCITY_ROWS, ACCELERATION_ROWS, JERK_ROWS, SNAP_ROWS = map(_rows, range(5))
YAW_ROW, YAW_RATE_ROW, YAW_ACCELERATION_ROW = (flat_index(k, 3) for k in range(3))
# The acceleration as cyclic rows [x, y, z, x, y] (cross products by slicing).
_ACCELERATION_CYCLIC = np.array([flat_index(2, i) for i in (0, 1, 2, 0, 1)])


def _vee_skew(A):
    """vee of the skew-symmetric part of ``(N, 3, 3)`` matrices -> ``(N, 3)``."""
    return 0.5 * columns([A[:, 2, 1] - A[:, 1, 2], A[:, 0, 2] - A[:, 2, 0],
                           A[:, 1, 0] - A[:, 0, 1]])


def flat_to_reference(flat, params):
    """Feed-forward reference of N quads from their flat-output jets.

    Args:
        flat: ``(N, 5, 4)`` derivative order 0..4 of ``[x, y, z, yaw]``.
        params: QuadrotorParams (mass, inertia, gravity are used).
    Returns:
        FlatReference (rotation, body_rate, body_rate_dot and torque are transposed views of
        the component-major result of :func:`reference_rows`).
    Raises:
        ValueError: bad shape, non-finite values, or a quad in free fall (``|a + g e3|``
        below MIN_SPECIFIC_THRUST), where the attitude is undefined.
    """
    rows = reference_rows(flat, params)
    return FlatReference(position=rows.position.T, velocity=rows.velocity.T,
                         acceleration=rows.acceleration.T, rotation=rows.axes.transpose(2, 1, 0),
                         body_rate=rows.rates[0].T, body_rate_dot=rows.rates[1].T,
                         thrust=rows.thrust, torque=rows.torque.T)


def reference_rows(flat, params):
    """:func:`flat_to_reference` in component-major form (the controller's fast path).

    Args:
        flat: ``(N, 5, 4)`` derivative order 0..4 of ``[x, y, z, yaw]``.
        params: QuadrotorParams.
    Returns:
        ReferenceRows.
    Raises:
        ValueError: bad shape, non-finite values, a quad in free fall, or with its body z axis horizontal along the yaw
        heading (attitude undefined).

    Every quantity is a ``(3, N)`` block or an ``(N,)`` row, so each numpy call (~1 us of
    overhead whatever N) serves all quads and all components at once. The jet of R to order
    2 is never formed: its Leibniz expansion is projected onto the body axes, which leaves a
    handful of dot products (with c = |t|, j = jerk, s = snap, x_c = [cos yaw, sin yaw, 0];
    same result as Faessler et al. 2018, eqs. for w, w_dot)::

        z_b' = (j - c' z_b)/c = w_y x_b - w_x y_b   =>  w_x = -y_b.j/c,  w_y = x_b.j/c
        x_b . y_c = 0 (differentiated)                =>  w_z = (w_y z_b.y_c + yaw' x_b.x_c) / y_b.y_c
        z_b'' = (s - c'' z_b - 2 c' z_b')/c           =>  w_y' = x_b.z_b'' - w_x w_z,
                                                          w_x' = w_y w_z - y_b.z_b''
        and w_z' from differentiating the w_z relation once more.
    """
    flat = _check_flat(flat)
    N = flat.shape[0]
    F = np.ascontiguousarray(flat.reshape(N, 20).T)  # strided loops cost several times more
    # Vectors needed in cross products are built as 5 cyclic rows [x, y, z, x, y], so that
    # [y, z, x] and [z, x, y] are slices (a x b = a[1:4] b[2:5] - a[2:5] b[1:4]).
    t = F[_ACCELERATION_CYCLIC]
    t[2] += params.gravity
    c = np.sqrt((t[:3] * t[:3]).sum(axis=0))
    if c.size and not c.min() >= MIN_SPECIFIC_THRUST:
        bad = np.nonzero(c < MIN_SPECIFIC_THRUST)[0]
        raise ValueError(f"flat outputs: |a + g e3| ~ 0 (free fall) for quads {bad.tolist()}; "
                         "the body attitude is undefined there")
    inv_c = 1.0 / c
    z = t * inv_c
    psi_d, psi_dd = F[YAW_RATE_ROW], F[YAW_ACCELERATION_ROW]
    cos_psi, sin_psi = np.cos(F[YAW_ROW]), np.sin(F[YAW_ROW])
    # v = y_c x z_b with y_c = [-sin yaw, cos yaw, 0], written out (y_c has no z component).
    vx, vy, vz = cos_psi * z[2], sin_psi * z[2], -sin_psi * z[1] - cos_psi * z[0]
    v = np.array([vx, vy, vz, vx, vy])
    n = np.sqrt((v[:3] * v[:3]).sum(axis=0))
    if not n.min() >= 1e-9:
        bad = np.nonzero(n < 1e-9)[0]
        raise ValueError(f"flat outputs: body z axis is horizontal along the yaw heading for "
                         f"quads {bad.tolist()}; the body x axis is undefined")
    x = v / n
    axes = np.array([x[:3], z[1:4] * x[2:5] - z[2:5] * x[1:4], z[:3]])
    # The dot products of the body axes with jerk, snap, x_c and y_c, a few blocks at once.
    xj, yj, zj = (axes * F[JERK_ROWS]).sum(axis=1)
    xs, ys = (axes[:2] * F[SNAP_ROWS]).sum(axis=1)
    xxc, yxc, zxc = axes[:, 0] * cos_psi + axes[:, 1] * sin_psi
    yyc, zyc = axes[1:, 1] * cos_psi - axes[1:, 0] * sin_psi
    c_d = zj
    wx = -yj * inv_c
    wy = xj * inv_c
    wz = (wy * zyc + psi_d * xxc) / yyc
    wy_d = (xs - 2.0 * c_d * wy) * inv_c - wx * wz
    wx_d = wy * wz - (ys + 2.0 * c_d * wx) * inv_c
    wz_d = (wy_d * zyc - wy * (wx * yyc + psi_d * zxc) + psi_dd * xxc
            + psi_d * (wz * yxc - wy * zxc) - wz * (wx * zyc - psi_d * yxc)) / yyc
    rates = np.array([[wx, wy, wz], [wx_d, wy_d, wz_d]])
    w, w_d = rates[0], rates[1]
    J, gyro = torque_constants(params)
    if gyro is None:
        torque = J @ w_d + cross_rows(w, J @ w)
    else:
        torque = J * w_d + gyro * (w[NEXT] * w[PREV])  # w x J w for principal axes
    return ReferenceRows(flat=F, axes=axes, rates=rates, thrust=params.mass * c, torque=torque)


def flat_to_reference_jets(flat, params):
    """Same as :func:`flat_to_reference`, written with the generic jets of drake_vrb.math.jets.

    Only derivative orders 0..2 of the attitude jets are meaningful here (the thrust
    vector's jet is known to order 2 from the snap); jet arithmetic is triangular, so the
    unused orders do not contaminate the ones returned. Slower; kept as an independent
    implementation for cross-checks.
    """
    flat = _check_flat(flat)
    N = flat.shape[0]
    g, m, J = params.gravity, params.mass, params.inertia_matrix
    t = np.zeros((N, 5, 3))
    t[:, :3] = flat[:, 2:, :3]
    t[:, 0, 2] += g
    z, c = jets.normalize(t)
    psi = flat[:, :, 3]
    yc = np.stack([-jets.sin(psi), jets.cos(psi), np.zeros((N, 5))], axis=-1)
    x, _ = jets.normalize(jets.cross(yc, z))
    y = jets.cross(z, x)
    R = np.stack([x, y, z], axis=-1)  # (N, 5, 3, 3), columns are body axes
    Rt = np.swapaxes(R[:, 0], 1, 2)
    w = _vee_skew(Rt @ R[:, 1])
    w_d = _vee_skew(Rt @ R[:, 2])
    torque = w_d @ J.T + cross_last(w, w @ J.T)
    return FlatReference(position=flat[:, 0, :3].copy(), velocity=flat[:, 1, :3].copy(),
                         acceleration=flat[:, 2, :3].copy(), rotation=R[:, 0], body_rate=w,
                         body_rate_dot=w_d, thrust=m * c[:, 0], torque=torque)


def wrench_to_rotor_thrusts(wrench, params):
    """Unclamped inverse of Drake's "+" allocation: ``(N, 4)`` [F, Mx, My, Mz] -> ``(N, 4)`` u."""
    return wrench @ np.linalg.inv(rotor_wrench_matrix(params)).T


def flat_to_state_and_input(flat, params):
    """Drake QuadrotorPlant states and rotor inputs that realise the flat trajectories.

    Args:
        flat: ``(N, 5, 4)`` derivative order 0..4 of ``[x, y, z, yaw]`` (world, z up).
        params: QuadrotorParams.
    Returns:
        state: ``(N, 12)`` in Drake's convention (x y z, roll pitch yaw, velocities,
            Euler-angle RATES). Yaw is the commanded yaw itself (not wrapped to (-pi, pi]).
        rotor_thrusts: ``(N, 4)`` Drake inputs ``u`` (thrust = kF u). NOT clamped to
            ``[0, max_rotor_thrust]``: this is what the trajectory needs; callers decide.
    """
    ref = flat_to_reference(flat, params)
    rpy = rotation_to_rpy(ref.rotation)
    psi = np.asarray(flat)[:, 0, 3]
    # x_b's horizontal part points along [cos psi, sin psi], so atan2 gives psi mod 2 pi.
    rpy[:, 2] = psi + (np.mod(rpy[:, 2] - psi + np.pi, 2.0 * np.pi) - np.pi)
    state = np.concatenate([ref.position, rpy, ref.velocity,
                            body_rates_to_euler_rates(rpy, ref.body_rate)], axis=1)
    wrench = np.concatenate([ref.thrust[:, None], ref.torque], axis=1)
    return state, wrench_to_rotor_thrusts(wrench, params)
