"""ZYX Euler angles, rotation matrices, body rates and cross products, vectorized over N.

``R = Rz(yaw) Ry(pitch) Rx(roll)`` maps body (or VRB-frame) vectors to the world; angle arrays
are ``(N, 3)`` rows ``[roll, pitch, yaw]``. Functions accept float or object arrays
(AutoDiffXd, symbolic Expression), so the plant and controller that use them linearize.

Two layouts of vector batches appear on the hot paths: quad-major ``(N, 3)`` rows and
COMPONENT-MAJOR ``(3, N)`` blocks (one contiguous row per component: at swarm sizes the ~1 us
overhead of each numpy call, not arithmetic, is the cost, so one call serves all quads).
"""

import numpy as np

# Cyclic component indices: (a x b)_k = a_NEXT[k] b_PREV[k] - a_PREV[k] b_NEXT[k].
NEXT = np.array([1, 2, 0])
PREV = np.array([2, 0, 1])


def columns(values):
    """``(N, k)`` array from k ``(N,)`` columns (np.stack costs ~5x more per call)."""
    return np.array(values).T


def cross_rows(a, b):
    """Cross product of component-major ``(3, N)`` arrays (float or object)."""
    return a[NEXT] * b[PREV] - a[PREV] * b[NEXT]


def cross_last(a, b):
    """Cross product over the last axis of ``(..., 3)`` arrays (np.cross has a large fixed
    overhead)."""
    return a[..., NEXT] * b[..., PREV] - a[..., PREV] * b[..., NEXT]


def rotation_from_rpy(rpy, out=None):
    """``(N, 3, 3)`` rotations ``R = Rz(yaw) Ry(pitch) Rx(roll)`` from ``(N, 3)`` ZYX angles;
    written into ``out`` if given (e.g. the rotation block of an ``(N, 3, 4)`` pose array). The
    plant's and the controller's hot paths inline the same products on their trig rows."""
    rpy = np.asarray(rpy)
    cr, cp, cy = np.cos(rpy).T
    sr, sp, sy = np.sin(rpy).T
    if out is None:
        out = np.empty((rpy.shape[0], 3, 3), dtype=object if rpy.dtype == object else float)
    out[:, 0, 0] = cy * cp
    out[:, 0, 1] = cy * sp * sr - sy * cr
    out[:, 0, 2] = cy * sp * cr + sy * sr
    out[:, 1, 0] = sy * cp
    out[:, 1, 1] = sy * sp * sr + cy * cr
    out[:, 1, 2] = sy * sp * cr - cy * sr
    out[:, 2, 0] = -sp
    out[:, 2, 1] = cp * sr
    out[:, 2, 2] = cp * cr
    return out


def rotation_to_rpy(R):
    """ZYX Euler angles ``(N, 3)`` [roll, pitch, yaw] of ``(N, 3, 3)`` rotations."""
    roll = np.arctan2(R[:, 2, 1], R[:, 2, 2])
    pitch = np.arctan2(-R[:, 2, 0], np.hypot(R[:, 2, 1], R[:, 2, 2]))
    yaw = np.arctan2(R[:, 1, 0], R[:, 0, 0])
    return columns([roll, pitch, yaw])


def euler_rates_to_body_rates(rpy, rpy_dot):
    """Body angular velocity ``w_B`` (rad/s, body frame) from ZYX Euler angles and rates.

    ``rpy``, ``rpy_dot``: ``(N, 3)``. Returns ``(N, 3)``. Works for float and object arrays.
    """
    sin, cos = np.sin(rpy[:, :2]), np.cos(rpy[:, :2])
    sr, sp, cr, cp = sin[:, 0], sin[:, 1], cos[:, 0], cos[:, 1]
    rd, pd, yd = rpy_dot[:, 0], rpy_dot[:, 1], rpy_dot[:, 2]
    return columns([rd - sp * yd, cr * pd + sr * cp * yd, cr * cp * yd - sr * pd])


def body_rates_to_euler_rates(rpy, body_rate):
    """Inverse of :func:`euler_rates_to_body_rates` (singular at pitch = +-pi/2)."""
    sr, cr = np.sin(rpy[:, 0]), np.cos(rpy[:, 0])
    sp, cp = np.sin(rpy[:, 1]), np.cos(rpy[:, 1])
    wx, wy, wz = body_rate[:, 0], body_rate[:, 1], body_rate[:, 2]
    yd = (sr * wy + cr * wz) / cp
    return columns([wx + sp * yd, cr * wy - sr * wz, yd])


def euler_accelerations(sr, cr, sp, cp, rd, pd, yd, alpha):
    """ZYX Euler-angle accelerations ``[roll'', pitch'', yaw'']`` from the body angular
    acceleration ``alpha`` (3 rows) at angles with sines / cosines ``sr, cr, sp, cp`` (roll,
    pitch) and Euler rates ``rd, pd, yd``: ``d/dt (E rpy_dot) = alpha`` gives
    ``rpy_ddot = E^-1 (alpha - E_dot rpy_dot)``. Rows (float or object), component-major."""
    cr_cp, sr_cp = cr * cp, sr * cp
    rd_pd, sp_pd = rd * pd, sp * pd
    bx = alpha[0] + cp * (pd * yd)
    by = alpha[1] + sr * rd_pd - (cr_cp * rd - sr * sp_pd) * yd
    bz = alpha[2] + cr * rd_pd + (sr_cp * rd + cr * sp_pd) * yd
    yaw_dd = (sr * by + cr * bz) / cp
    return bx + sp * yaw_dd, cr * by - sr * bz, yaw_dd


def rotation_and_body_rate(state):
    """``(R_WB (N, 3, 3), w_B (N, 3))`` of ``(N, 12)`` Drake quadrotor states, sharing the
    trig calls."""
    sin, cos = np.sin(state[:, 3:6]), np.cos(state[:, 3:6])
    sr, sp, sy, cr, cp, cy = sin[:, 0], sin[:, 1], sin[:, 2], cos[:, 0], cos[:, 1], cos[:, 2]
    sp_sr, sp_cr = sp * sr, sp * cr
    R = columns([cy * cp, cy * sp_sr - sy * cr, cy * sp_cr + sy * sr,
                 sy * cp, sy * sp_sr + cy * cr, sy * sp_cr - cy * sr,
                 -sp, cp * sr, cp * cr]).reshape(-1, 3, 3)
    rd, pd, yd = state[:, 9], state[:, 10], state[:, 11]
    cp_yd = cp * yd
    w = columns([rd - sp * yd, cr * pd + sr * cp_yd, cr * cp_yd - sr * pd])
    return R, w
