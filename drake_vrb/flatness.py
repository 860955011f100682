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
about 60 numpy calls for any N, no per-quad loop: it runs every controller step).
``flat_to_reference_jets`` carries R as a jet with the generic arithmetic of
:mod:`drake_vrb.jets` (slower; an independent implementation, checked equal to 1e-12 in
tests/test_flatness.py). Both are exact to round-off: no finite differences anywhere.
"""

from typing import NamedTuple

import numpy as np

from drake_vrb import jets
from drake_vrb.plant import (_columns, _stack_last, body_rates_to_euler_rates,
                             rotor_wrench_matrix)

# Below this mass-normalized thrust (m/s^2) the body z axis is undefined (free fall).
MIN_SPECIFIC_THRUST = 1e-6


class FlatReference(NamedTuple):
    """Feed-forward for N quads (world frame unless noted; SI units).

    position, velocity, acceleration: ``(N, 3)``; rotation: ``(N, 3, 3)`` R_WB (columns are
    the body axes in world); body_rate, body_rate_dot: ``(N, 3)`` body frame, rad/s, rad/s^2;
    thrust: ``(N,)`` collective thrust in N; torque: ``(N, 3)`` body frame, N m.
    position / velocity / acceleration are views into the flat-output array (no copy).
    """
    position: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray
    rotation: np.ndarray
    body_rate: np.ndarray
    body_rate_dot: np.ndarray
    thrust: np.ndarray
    torque: np.ndarray


def _check_flat(flat):
    flat = np.asarray(flat, dtype=float)
    if flat.ndim != 3 or flat.shape[1:] != (5, 4):
        raise ValueError(f"flat outputs: expected shape (N, 5, 4) (derivative order 0..4 of "
                         f"[x, y, z, yaw]), got {flat.shape}")
    if not np.all(np.isfinite(flat)):
        bad = np.unique(np.nonzero(~np.isfinite(flat))[0])
        raise ValueError(f"flat outputs: non-finite values for quads {bad.tolist()}")
    return flat


_NEXT = np.array([1, 2, 0])
_PREV = np.array([2, 0, 1])


def _cross(a, b):
    """Cross product over the last axis of ``(..., 3)`` arrays (5 numpy calls, no stack)."""
    return a[..., _NEXT] * b[..., _PREV] - a[..., _PREV] * b[..., _NEXT]


def _dot(a, b):
    return np.einsum("...i,...i->...", a, b)


def _vee_skew(A):
    """vee of the skew-symmetric part of ``(N, 3, 3)`` matrices -> ``(N, 3)``."""
    return 0.5 * _columns([A[:, 2, 1] - A[:, 1, 2], A[:, 0, 2] - A[:, 2, 0],
                           A[:, 1, 0] - A[:, 0, 1]])


def flat_to_reference(flat, params):
    """Feed-forward reference of N quads from their flat-output jets.

    Args:
        flat: ``(N, 5, 4)`` derivative order 0..4 of ``[x, y, z, yaw]``.
        params: QuadrotorParams (mass, inertia, gravity are used).
    Returns:
        FlatReference.
    Raises:
        ValueError: bad shape, non-finite values, or a quad in free fall (``|a + g e3|``
        below MIN_SPECIFIC_THRUST), where the attitude is undefined.

    The jet of R to order 2 is never formed: its Leibniz expansion is projected onto the
    body axes, which leaves a handful of dot products (with c = |t|, j = jerk, s = snap,
    x_c = [cos yaw, sin yaw, 0]; same result as Faessler et al. 2018, eqs. for w, w_dot)::

        z_b' = (j - c' z_b)/c = w_y x_b - w_x y_b   =>  w_x = -y_b.j/c,  w_y = x_b.j/c
        x_b . y_c = 0 (differentiated)                =>  w_z = (w_y z_b.y_c + yaw' x_b.x_c) / y_b.y_c
        z_b'' = (s - c'' z_b - 2 c' z_b')/c           =>  w_y' = x_b.z_b'' - w_x w_z,
                                                          w_x' = w_y w_z - y_b.z_b''
        and w_z' from differentiating the w_z relation once more.
    """
    flat = _check_flat(flat)
    g, m, J = params.gravity, params.mass, params.inertia_matrix
    t = flat[:, 2, :3].copy()
    t[:, 2] += g
    c = np.sqrt(_dot(t, t))
    if np.any(c < MIN_SPECIFIC_THRUST):
        bad = np.nonzero(c < MIN_SPECIFIC_THRUST)[0]
        raise ValueError(f"flat outputs: |a + g e3| ~ 0 (free fall) for quads {bad.tolist()}; "
                         "the body attitude is undefined there")
    z = t / c[:, None]
    psi_d, psi_dd = flat[:, 1, 3], flat[:, 2, 3]
    cos_psi, sin_psi = np.cos(flat[:, 0, 3]), np.sin(flat[:, 0, 3])
    zero = np.zeros_like(c)
    x_c = _columns([cos_psi, sin_psi, zero])
    y_c = _columns([-sin_psi, cos_psi, zero])
    # v = y_c x z_b, written out (y_c has no z component).
    v = _columns([cos_psi * z[:, 2], sin_psi * z[:, 2], -sin_psi * z[:, 1] - cos_psi * z[:, 0]])
    n = np.sqrt(_dot(v, v))
    if np.any(n < 1e-9):
        bad = np.nonzero(n < 1e-9)[0]
        raise ValueError(f"flat outputs: body z axis is horizontal along the yaw heading for "
                         f"quads {bad.tolist()}; the body x axis is undefined")
    x = v / n[:, None]
    y = _cross(z, x)
    R = _stack_last([x, y, z])
    # All needed dot products in one matmul: rows x_b, y_b, z_b; columns jerk, snap, x_c, y_c.
    D = np.swapaxes(R, 1, 2) @ _stack_last([flat[:, 3, :3], flat[:, 4, :3], x_c, y_c])
    xj, yj, zj, xs, ys = D[:, 0, 0], D[:, 1, 0], D[:, 2, 0], D[:, 0, 1], D[:, 1, 1]
    xxc, yxc, zxc, yyc, zyc = D[:, 0, 2], D[:, 1, 2], D[:, 2, 2], D[:, 1, 3], D[:, 2, 3]
    inv_c = 1.0 / c
    c_d = zj
    wx = -yj * inv_c
    wy = xj * inv_c
    wz = (wy * zyc + psi_d * xxc) / yyc
    wy_d = (xs - 2.0 * c_d * wy) * inv_c - wx * wz
    wx_d = wy * wz - (ys + 2.0 * c_d * wx) * inv_c
    wz_d = (wy_d * zyc - wy * (wx * yyc + psi_d * zxc) + psi_dd * xxc
            + psi_d * (wz * yxc - wy * zxc) - wz * (wx * zyc - psi_d * yxc)) / yyc
    w = _columns([wx, wy, wz])
    w_d = _columns([wx_d, wy_d, wz_d])
    torque = w_d @ J.T + _cross(w, w @ J.T)
    return FlatReference(position=flat[:, 0, :3], velocity=flat[:, 1, :3],
                         acceleration=flat[:, 2, :3], rotation=R, body_rate=w,
                         body_rate_dot=w_d, thrust=m * c, torque=torque)


def flat_to_reference_jets(flat, params):
    """Same as :func:`flat_to_reference`, written with the generic jets of drake_vrb.jets.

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
    torque = w_d @ J.T + _cross(w, w @ J.T)
    return FlatReference(position=flat[:, 0, :3].copy(), velocity=flat[:, 1, :3].copy(),
                         acceleration=flat[:, 2, :3].copy(), rotation=R[:, 0], body_rate=w,
                         body_rate_dot=w_d, thrust=m * c[:, 0], torque=torque)


def rotation_to_rpy(R):
    """ZYX Euler angles ``(N, 3)`` [roll, pitch, yaw] of ``(N, 3, 3)`` rotations."""
    roll = np.arctan2(R[:, 2, 1], R[:, 2, 2])
    pitch = np.arctan2(-R[:, 2, 0], np.hypot(R[:, 2, 1], R[:, 2, 2]))
    yaw = np.arctan2(R[:, 1, 0], R[:, 0, 0])
    return _columns([roll, pitch, yaw])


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
