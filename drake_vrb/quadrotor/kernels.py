"""Compiled twins of the plant's RK4 step and of the controller step (see drake_vrb.math.compiled).

Each kernel is one loop over the quads that follows its numpy original line by line
(``plant._derivative_rows`` / ``plant.rk4_step``; ``flatness.reference_rows`` ->
``se3.se3_control_rows`` -> ``se3.allocate_rotors_rows``), with the same operations in the same
order, so results agree to round-off (tests/quadrotor/test_kernels.py: 1e-12; only the sums of
numpy's matrix products may associate differently). Both cover principal-axes (diagonal)
inertia, as both presets have; a full inertia matrix takes the numpy path.

Layouts are quad-major, as the ports carry them: state ``(N, 12)``, rotor inputs ``(N, 4)``,
flat outputs ``(N, 20)`` (``layouts.flat_index``), so no transposed copies are made.
"""

import math

import numpy as np
from numba import prange, types

from drake_vrb.math.compiled import CHUNK, F8, IN1, IN2, OUT2, OUT_BOOL1, kernel, parallel_kernel

# Status codes of controller_kernel (the numpy path then raises the detailed error).
OK, FREE_FALL, HORIZONTAL_AXIS = 0, 1, 2


@kernel()
def _euler_accelerations(sr, cr, sp, cp, rd, pd, yd, alpha0, alpha1, alpha2, out):
    """``math.rotations.euler_accelerations`` for one quad, written into ``out[9:12]``."""
    cr_cp, sr_cp = cr * cp, sr * cp
    rd_pd, sp_pd = rd * pd, sp * pd
    bx = alpha0 + cp * (pd * yd)
    by = alpha1 + sr * rd_pd - (cr_cp * rd - sr * sp_pd) * yd
    bz = alpha2 + cr * rd_pd + (sr_cp * rd + cr * sp_pd) * yd
    yaw_dd = (sr * by + cr * bz) / cp
    out[9] = bx + sp * yaw_dd
    out[10] = cr * by - sr * bz
    out[11] = yaw_dd


@kernel()
def _derivative(x, f, a0, a1, a2, gyro, gravity, out):
    """``plant._derivative_rows`` for one quad: ``x`` (12,), held input ``[f, a0, a1, a2]``
    (F / m and J^-1 M), principal-axes ``gyro`` (3,); writes ``out`` (12,)."""
    sr, sp, sy = math.sin(x[3]), math.sin(x[4]), math.sin(x[5])
    cr, cp, cy = math.cos(x[3]), math.cos(x[4]), math.cos(x[5])
    rd, pd, yd = x[9], x[10], x[11]
    for k in range(6):
        out[k] = x[6 + k]
    cr_f, sr_f = cr * f, sr * f
    sp_cr_f = sp * cr_f
    out[6] = cy * sp_cr_f + sy * sr_f
    out[7] = sy * sp_cr_f - cy * sr_f
    out[8] = cp * cr_f - gravity
    cr_cp, sr_cp = cr * cp, sr * cp
    wx, wy, wz = rd - sp * yd, cr * pd + sr_cp * yd, cr_cp * yd - sr * pd
    alpha0 = a0 - gyro[0] * (wy * wz)
    alpha1 = a1 - gyro[1] * (wz * wx)
    alpha2 = a2 - gyro[2] * (wx * wy)
    _euler_accelerations(sr, cr, sp, cp, rd, pd, yd, alpha0, alpha1, alpha2, out)


@parallel_kernel(types.void(IN2, IN2, IN2, IN1, F8, F8, OUT2))
def rk4_kernel(state, rotor_thrusts, input_map, gyro, gravity, h, out):
    """``plant.rk4_step`` for principal-axes inertia: ``state`` ``(N, 12)``, ``rotor_thrusts``
    ``(N, 4)``, ``input_map`` ``(4, 4)`` and ``gyro`` ``(3,)`` from
    ``plant._derivative_constants``; writes the state after ``h`` s into ``out`` ``(N, 12)``."""
    half = 0.5 * h
    sixth = h / 6.0
    n = state.shape[0]
    for chunk in prange((n + CHUNK - 1) // CHUNK):
        k = np.empty((4, 12))
        stage = np.empty(12)
        held = np.empty(4)
        for i in range(chunk * CHUNK, min(n, (chunk + 1) * CHUNK)):
            x = state[i]
            u0, u1, u2, u3 = rotor_thrusts[i, 0], rotor_thrusts[i, 1], rotor_thrusts[i, 2], rotor_thrusts[i, 3]
            for r in range(4):
                held[r] = input_map[r, 0] * u0 + input_map[r, 1] * u1 + input_map[r, 2] * u2 + input_map[r, 3] * u3
            _derivative(x, held[0], held[1], held[2], held[3], gyro, gravity, k[0])
            for c in range(12):
                stage[c] = x[c] + half * k[0, c]
            _derivative(stage, held[0], held[1], held[2], held[3], gyro, gravity, k[1])
            for c in range(12):
                stage[c] = x[c] + half * k[1, c]
            _derivative(stage, held[0], held[1], held[2], held[3], gyro, gravity, k[2])
            for c in range(12):
                stage[c] = x[c] + h * k[2, c]
            _derivative(stage, held[0], held[1], held[2], held[3], gyro, gravity, k[3])
            for c in range(12):
                out[i, c] = x[c] + sixth * (k[0, c] + 2.0 * (k[1, c] + k[2, c]) + k[3, c])


@kernel()
def _control_quad(i, flat, state, mass, gravity, inertia, gyro, kp, kv, kR, kw, allocation, max_rotor_thrust,
                  min_thrust, rotor_thrusts, clamped):
    """``controller_kernel`` for quad ``i``: writes its row of ``rotor_thrusts`` and ``clamped``,
    returns its status."""
    F = flat[i]
    # -- flatness.reference_rows: body axes and body rates of the reference --
    tx, ty, tz = F[8], F[9], F[10] + gravity
    c = math.sqrt(tx * tx + ty * ty + tz * tz)
    if not c >= min_thrust:
        return FREE_FALL
    inv_c = 1.0 / c
    zx, zy, zz = tx * inv_c, ty * inv_c, tz * inv_c
    psi_d, psi_dd = F[7], F[11]
    cos_psi, sin_psi = math.cos(F[3]), math.sin(F[3])
    vx, vy, vz = cos_psi * zz, sin_psi * zz, -sin_psi * zy - cos_psi * zx
    n = math.sqrt(vx * vx + vy * vy + vz * vz)
    if not n >= 1e-9:
        return HORIZONTAL_AXIS
    xx, xy, xz = vx / n, vy / n, vz / n
    yx, yy, yz = zy * xz - zz * xy, zz * xx - zx * xz, zx * xy - zy * xx
    jx, jy, jz, sx, sy = F[12], F[13], F[14], F[16], F[17]
    xj = xx * jx + xy * jy + xz * jz
    yj = yx * jx + yy * jy + yz * jz
    zj = zx * jx + zy * jy + zz * jz
    xs = xx * sx + xy * sy + xz * F[18]
    ys = yx * sx + yy * sy + yz * F[18]
    xxc = xx * cos_psi + xy * sin_psi
    yxc = yx * cos_psi + yy * sin_psi
    zxc = zx * cos_psi + zy * sin_psi
    yyc = yy * cos_psi - yx * sin_psi
    zyc = zy * cos_psi - zx * sin_psi
    c_d = zj
    wrx = -yj * inv_c
    wry = xj * inv_c
    wrz = (wry * zyc + psi_d * xxc) / yyc
    wry_d = (xs - 2.0 * c_d * wry) * inv_c - wrx * wrz
    wrx_d = wry * wrz - (ys + 2.0 * c_d * wrx) * inv_c
    wrz_d = (wry_d * zyc - wry * (wrx * yyc + psi_d * zxc) + psi_dd * xxc
             + psi_d * (wrz * yxc - wry * zxc) - wrz * (wrx * zyc - psi_d * yxc)) / yyc

    # -- se3.se3_control_rows: Lee et al.'s controller --
    X = state[i]
    sr, sp, sy_ = math.sin(X[3]), math.sin(X[4]), math.sin(X[5])
    cr, cp, cy = math.cos(X[3]), math.cos(X[4]), math.cos(X[5])
    sp_sr, sp_cr = sp * sr, sp * cr
    R00, R01, R02 = cy * cp, cy * sp_sr - sy_ * cr, cy * sp_cr + sy_ * sr
    R10, R11, R12 = sy_ * cp, sy_ * sp_sr + cy * cr, sy_ * sp_cr - cy * sr
    R20, R21, R22 = -sp, cp * sr, cp * cr
    rd, pd, yd = X[9], X[10], X[11]
    cp_yd = cp * yd
    wx, wy, wz = rd - sp * yd, cr * pd + sr * cp_yd, cr * cp_yd - sr * pd
    A0 = mass * (F[8] - kp[0] * (X[0] - F[0]) - kv[0] * (X[6] - F[4]))
    A1 = mass * (F[9] - kp[1] * (X[1] - F[1]) - kv[1] * (X[7] - F[5]))
    A2 = mass * (F[10] - kp[2] * (X[2] - F[2]) - kv[2] * (X[8] - F[6]))
    A2 += mass * gravity
    thrust = A0 * R02 + A1 * R12 + A2 * R22
    inv_h = 1.0 / math.sqrt(xx * xx + xy * xy)
    cos_yaw, sin_yaw = xx * inv_h, xy * inv_h
    norm_A = math.sqrt(A0 * A0 + A1 * A1 + A2 * A2)
    b3x, b3y, b3z = A0 / norm_A, A1 / norm_A, A2 / norm_A
    b1z = -sin_yaw * b3y - cos_yaw * b3x
    inv_b1 = 1.0 / math.sqrt(b3z * b3z + b1z * b1z)
    b3z_inv = b3z * inv_b1
    b1x, b1y = cos_yaw * b3z_inv, sin_yaw * b3z_inv
    b1z = b1z * inv_b1
    b2x, b2y, b2z = b3y * b1z - b3z * b1y, b3z * b1x - b3x * b1z, b3x * b1y - b3y * b1x
    # E = R_c^T R (rows: commanded axes b1, b2, b3 dotted with the columns of R)
    E00 = b1x * R00 + b1y * R10 + b1z * R20
    E01 = b1x * R01 + b1y * R11 + b1z * R21
    E02 = b1x * R02 + b1y * R12 + b1z * R22
    E10 = b2x * R00 + b2y * R10 + b2z * R20
    E11 = b2x * R01 + b2y * R11 + b2z * R21
    E12 = b2x * R02 + b2y * R12 + b2z * R22
    E20 = b3x * R00 + b3y * R10 + b3z * R20
    E21 = b3x * R01 + b3y * R11 + b3z * R21
    E22 = b3x * R02 + b3y * R12 + b3z * R22
    eR0, eR1, eR2 = 0.5 * (E21 - E12), 0.5 * (E02 - E20), 0.5 * (E10 - E01)
    # E^T [w_d, w_dot_d]
    wdx = E00 * wrx + E10 * wry + E20 * wrz
    wdy = E01 * wrx + E11 * wry + E21 * wrz
    wdz = E02 * wrx + E12 * wry + E22 * wrz
    wddx = E00 * wrx_d + E10 * wry_d + E20 * wrz_d
    wddy = E01 * wrx_d + E11 * wry_d + E21 * wrz_d
    wddz = E02 * wrx_d + E12 * wry_d + E22 * wrz_d
    al0 = wddx - kR[0] * eR0 - kw[0] * (wx - wdx) - (wy * wdz - wz * wdy)
    al1 = wddy - kR[1] * eR1 - kw[1] * (wy - wdy) - (wz * wdx - wx * wdz)
    al2 = wddz - kR[2] * eR2 - kw[2] * (wz - wdz) - (wx * wdy - wy * wdx)
    t0 = inertia[0] * al0 + gyro[0] * (wy * wz)
    t1 = inertia[1] * al1 + gyro[1] * (wz * wx)
    t2 = inertia[2] * al2 + gyro[2] * (wx * wy)

    # -- se3.allocate_rotors_rows: invert the "+" allocation, clamp and flag --
    hit = False
    for r in range(4):
        u = allocation[r, 0] * thrust + allocation[r, 1] * t0 + allocation[r, 2] * t1 + allocation[r, 3] * t2
        if u < 0.0:
            u, hit = 0.0, True
        elif u > max_rotor_thrust:
            u, hit = max_rotor_thrust, True
        rotor_thrusts[i, r] = u
    clamped[i] = hit
    return OK


@parallel_kernel(types.UniTuple(types.int64, 2)(IN2, IN2, F8, F8, IN1, IN1, IN1, IN1, IN1, IN1, IN2, F8, F8, OUT2,
                                      OUT_BOOL1))
def controller_kernel(flat, state, mass, gravity, inertia, gyro, kp, kv, kR, kw, allocation,
                      max_rotor_thrust, min_thrust, rotor_thrusts, clamped):
    """``controller.controller_step`` for principal-axes inertia.

    ``flat`` ``(N, 20)`` flat outputs, ``state`` ``(N, 12)``; ``inertia``, ``gyro`` ``(3,)``
    (``params.torque_constants``), gains ``(3,)`` each, ``allocation`` ``(4, 4)`` (the inverse
    rotor map). Writes ``rotor_thrusts`` ``(N, 4)`` (clamped to [0, max_rotor_thrust]) and
    ``clamped`` ``(N,)``. Returns ``(status, quad)``: OK, or FREE_FALL / HORIZONTAL_AXIS and the
    first such quad (nothing is meaningful then: the caller reruns the numpy path, which raises).
    """
    status = np.empty(flat.shape[0], np.int64)
    for i in prange(flat.shape[0]):
        status[i] = _control_quad(i, flat, state, mass, gravity, inertia, gyro, kp, kv, kR, kw, allocation,
                                  max_rotor_thrust, min_thrust, rotor_thrusts, clamped)
    for i in range(flat.shape[0]):
        if status[i] != OK:
            return status[i], i
    return OK, -1



@kernel()
def _model_derivative(x, W, wind, force, quad, shared, out):
    """``plant_model.model_derivatives`` for one quad: ``x`` (12,) state, ``W`` (4,) rotor speeds,
    ``wind`` / ``force`` (3,), ``quad`` (15,) and ``shared`` (16,) from
    ``PlantModel.kernel_constants``; writes ``out`` (12,)."""
    arm, gravity = shared[3], shared[14]
    sr, sp, sy = math.sin(x[3]), math.sin(x[4]), math.sin(x[5])
    cr, cp, cy = math.cos(x[3]), math.cos(x[4]), math.cos(x[5])
    sp_sr, sp_cr = sp * sr, sp * cr
    R00, R01, R02 = cy * cp, cy * sp_sr - sy * cr, cy * sp_cr + sy * sr
    R10, R11, R12 = sy * cp, sy * sp_sr + cy * cr, sy * sp_cr - cy * sr
    R20, R21, R22 = -sp, cp * sr, cp * cr
    rd, pd, yd = x[9], x[10], x[11]
    cr_cp, sr_cp = cr * cp, sr * cp
    wx, wy, wz = rd - sp * yd, cr * pd + sr_cp * yd, cr_cp * yd - sr * pd
    # Thrusts and yaw moments of the true rotors (Drake's "+" layout: hubs at arm * (1, 0),
    # (0, 1), (-1, 0), (0, -1) in body x, y).
    T0, T1, T2, T3 = quad[7] * W[0] * W[0], quad[8] * W[1] * W[1], quad[9] * W[2] * W[2], quad[10] * W[3] * W[3]
    fx = fy = 0.0
    mz = quad[11] * W[0] * W[0] + quad[12] * W[1] * W[1] + quad[13] * W[2] * W[2] + quad[14] * W[3] * W[3]
    mx = my = 0.0
    if shared[15] > 0.0:
        k_d, k_z, k_h, k_flap = shared[7], shared[8], shared[9], shared[10]
        dvx, dvy, dvz = x[6] - wind[0], x[7] - wind[1], x[8] - wind[2]
        ax = R00 * dvx + R10 * dvy + R20 * dvz  # body airspeed R^T (v - wind)
        ay = R01 * dvx + R11 * dvy + R21 * dvz
        az = R02 * dvx + R12 * dvy + R22 * dvz
        # Local airspeed v_air + w x r at each hub, then RotorPy's H-force, lift and flapping.
        wr = wz * arm
        l0x, l0y, l0z = ax, ay + wr, az - wy * arm
        l1x, l1y, l1z = ax - wr, ay, az + wx * arm
        l2x, l2y, l2z = ax, ay - wr, az + wy * arm
        l3x, l3y, l3z = ax + wr, ay, az - wx * arm
        T0 += k_h * (l0x * l0x + l0y * l0y) - W[0] * k_z * l0z
        T1 += k_h * (l1x * l1x + l1y * l1y) - W[1] * k_z * l1z
        T2 += k_h * (l2x * l2x + l2y * l2y) - W[2] * k_z * l2z
        T3 += k_h * (l3x * l3x + l3y * l3y) - W[3] * k_z * l3z
        h0x, h0y = -W[0] * k_d * l0x, -W[0] * k_d * l0y
        h1x, h1y = -W[1] * k_d * l1x, -W[1] * k_d * l1y
        h2x, h2y = -W[2] * k_d * l2x, -W[2] * k_d * l2y
        h3x, h3y = -W[3] * k_d * l3x, -W[3] * k_d * l3y
        fx = h0x + h1x + h2x + h3x
        fy = h0y + h1y + h2y + h3y
        mz += arm * (h0y - h1x - h2y + h3x)
        mx = -k_flap * (W[0] * l0y + W[1] * l1y + W[2] * l2y + W[3] * l3y)
        my = k_flap * (W[0] * l0x + W[1] * l1x + W[2] * l2x + W[3] * l3x)
        speed = math.sqrt(ax * ax + ay * ay + az * az)
        fx -= speed * shared[4] * ax
        fy -= speed * shared[5] * ay
        fz = T0 + T1 + T2 + T3 - speed * shared[6] * az
    else:
        fz = T0 + T1 + T2 + T3
    mx += arm * (T1 - T3)
    my += arm * (T2 - T0)
    for k in range(6):
        out[k] = x[6 + k]
    inv_mass = quad[0]
    out[6] = (R00 * fx + R01 * fy + R02 * fz + force[0]) * inv_mass
    out[7] = (R10 * fx + R11 * fy + R12 * fz + force[1]) * inv_mass
    out[8] = (R20 * fx + R21 * fy + R22 * fz + force[2]) * inv_mass - gravity
    alpha0 = (mx - quad[4] * (wy * wz)) * quad[1]
    alpha1 = (my - quad[5] * (wz * wx)) * quad[2]
    alpha2 = (mz - quad[6] * (wx * wy)) * quad[3]
    _euler_accelerations(sr, cr, sp, cp, rd, pd, yd, alpha0, alpha1, alpha2, out)


@kernel(types.void(IN2, IN2, IN2, IN2, IN2, IN2, IN1, F8, OUT2, OUT2))
def model_rk4_kernel(state, speeds, rotor_thrusts, wind, force, quad, shared, h, out, out_speeds):
    """``plant_model.model_rk4_step``: ``state`` ``(N, 12)``, ``speeds`` ``(N, 4)`` (rad/s; read
    only with motor lag), ``rotor_thrusts`` ``(N, 4)`` Drake inputs u, ``wind`` / ``force``
    ``(N, 3)``, ``quad`` ``(N, 12)`` and ``shared`` ``(16,)`` from ``PlantModel.kernel_constants``;
    writes the state and rotor speeds after ``h`` s into ``out`` and ``out_speeds``."""
    k = np.empty((4, 12))
    stage = np.empty(12)
    commands = np.empty(4)
    start = np.empty(4)
    middle = np.empty(4)
    end = np.empty(4)
    half = 0.5 * h
    sixth = h / 6.0
    inv_tau = shared[11]
    decay_half = math.exp(-half * inv_tau)  # the lag's exact solution at the stages' times
    decay = math.exp(-h * inv_tau)
    for i in range(state.shape[0]):
        for j in range(4):
            W = math.sqrt(max(rotor_thrusts[i, j], 0.0) * shared[0])
            commands[j] = min(max(W, shared[12]), shared[13])
            if inv_tau > 0.0:
                start[j] = speeds[i, j]
                middle[j] = commands[j] + (start[j] - commands[j]) * decay_half
                end[j] = commands[j] + (start[j] - commands[j]) * decay
            else:
                start[j] = middle[j] = end[j] = commands[j]
            out_speeds[i, j] = end[j]
        x, q, w, f = state[i], quad[i], wind[i], force[i]
        _model_derivative(x, start, w, f, q, shared, k[0])
        for c in range(12):
            stage[c] = x[c] + half * k[0, c]
        _model_derivative(stage, middle, w, f, q, shared, k[1])
        for c in range(12):
            stage[c] = x[c] + half * k[1, c]
        _model_derivative(stage, middle, w, f, q, shared, k[2])
        for c in range(12):
            stage[c] = x[c] + h * k[2, c]
        _model_derivative(stage, end, w, f, q, shared, k[3])
        for c in range(12):
            out[i, c] = x[c] + sixth * (k[0, c] + 2.0 * (k[1, c] + k[2, c]) + k[3, c])
