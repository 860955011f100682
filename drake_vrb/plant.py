"""N quadrotors as one Drake LeafSystem, with exactly the dynamics of Drake's QuadrotorPlant.

State per quad (12), Drake's ``pydrake.examples.QuadrotorPlant`` convention:
``[x, y, z, roll, pitch, yaw, xdot, ydot, zdot, rolldot, pitchdot, yawdot]`` -- world frame
(z up), ZYX Euler angles ``R = Rz(yaw) Ry(pitch) Rx(roll)``, and Euler-angle RATES (not body
rates) in 9..11. The swarm state is ``(N, 12)`` flattened quad-major to ``12N``.

Input per quad (4): Drake's rotor command ``u`` ("+" layout, rotor 0 on body +x, 1 on +y,
2 on -x, 3 on -y). From Drake's ``examples/quadrotor/quadrotor_plant.cc``::

    F  = kF (u0 + u1 + u2 + u3)            along body +z
    Mx = L kF (u1 - u3),  My = L kF (u2 - u0),  Mz = kM (u0 - u1 + u2 - u3)

Drake models no rotor limits and no drag; neither does this plant (the controller clamps and
counts). ``tests/test_plant.py`` checks the derivatives against Drake's own plant to 1e-12.

One vectorized system is used instead of N Drake plants because a per-quad system costs a
Python/C++ call chain per quad per step (see DESIGN.md, "Figures measured").
"""

import functools

import numpy as np

from pydrake.systems.framework import LeafSystem_
from pydrake.systems.scalar_conversion import TemplateSystem

from drake_vrb.params import QuadrotorParams

STATE_SIZE = 12
INPUT_SIZE = 4


def _columns(columns):
    """``(N, k)`` array from k ``(N,)`` columns (np.stack costs ~5x more per call)."""
    return np.array(columns).T


def _stack_last(arrays):
    """``(N, 3, k)`` array from k ``(N, 3)`` arrays (e.g. the columns of R)."""
    return np.array(arrays).transpose(1, 2, 0)


def rotor_wrench_matrix(params):
    """``(4, 4)`` matrix A with ``[F, Mx, My, Mz] = A u`` (Drake's "+" layout)."""
    kF, kM, L = params.force_constant, params.moment_constant, params.arm_length
    return np.array([[kF, kF, kF, kF],
                     [0.0, L * kF, 0.0, -L * kF],
                     [-L * kF, 0.0, L * kF, 0.0],
                     [kM, -kM, kM, -kM]])


def rotor_wrench(rotor_thrusts, params):
    """Body-frame collective thrust and torques of Drake's "+" rotor layout.

    Args:
        rotor_thrusts: ``(N, 4)`` rotor inputs ``u``.
        params: QuadrotorParams.
    Returns:
        ``(N, 4)`` ``[F (N), Mx, My, Mz (N m)]`` in the body frame.
    """
    u = rotor_thrusts
    kF, kM, L = params.force_constant, params.moment_constant, params.arm_length
    u0, u1, u2, u3 = u[:, 0], u[:, 1], u[:, 2], u[:, 3]
    return _columns([kF * (u0 + u1 + u2 + u3), (L * kF) * (u1 - u3), (L * kF) * (u2 - u0),
                     kM * (u0 - u1 + u2 - u3)])


def euler_rates_to_body_rates(rpy, rpy_dot):
    """Body angular velocity ``w_B`` (rad/s, body frame) from ZYX Euler angles and rates.

    ``rpy``, ``rpy_dot``: ``(N, 3)``. Returns ``(N, 3)``. Works for float and object arrays.
    """
    sin, cos = np.sin(rpy[:, :2]), np.cos(rpy[:, :2])
    sr, sp, cr, cp = sin[:, 0], sin[:, 1], cos[:, 0], cos[:, 1]
    rd, pd, yd = rpy_dot[:, 0], rpy_dot[:, 1], rpy_dot[:, 2]
    return _columns([rd - sp * yd, cr * pd + sr * cp * yd, cr * cp * yd - sr * pd])


def body_rates_to_euler_rates(rpy, body_rate):
    """Inverse of :func:`euler_rates_to_body_rates` (singular at pitch = +-pi/2)."""
    sr, cr = np.sin(rpy[:, 0]), np.cos(rpy[:, 0])
    sp, cp = np.sin(rpy[:, 1]), np.cos(rpy[:, 1])
    wx, wy, wz = body_rate[:, 0], body_rate[:, 1], body_rate[:, 2]
    yd = (sr * wy + cr * wz) / cp
    return _columns([wx + sp * yd, cr * wy - sr * wz, yd])


def rotation_from_rpy(rpy):
    """``(N, 3, 3)`` rotation ``R_WB = Rz(yaw) Ry(pitch) Rx(roll)`` from ``(N, 3)`` angles."""
    sin, cos = np.sin(rpy), np.cos(rpy)
    sr, sp, sy, cr, cp, cy = sin[:, 0], sin[:, 1], sin[:, 2], cos[:, 0], cos[:, 1], cos[:, 2]
    return _columns([cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr,
                     sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr,
                     -sp, cp * sr, cp * cr]).reshape(-1, 3, 3)


@functools.lru_cache(maxsize=64)
def _inertia_constants(params):
    """(J, J^-1 transposed for row-vector products) of a (hashable, frozen) QuadrotorParams."""
    J = params.inertia_matrix
    return J.T.copy(), np.linalg.inv(J).T.copy()


def rotation_and_body_rate(state):
    """``(R (N, 3, 3), w_B (N, 3))`` of ``(N, 12)`` Drake states, sharing the trig calls."""
    sin, cos = np.sin(state[:, 3:6]), np.cos(state[:, 3:6])
    sr, sp, sy, cr, cp, cy = sin[:, 0], sin[:, 1], sin[:, 2], cos[:, 0], cos[:, 1], cos[:, 2]
    sp_sr, sp_cr = sp * sr, sp * cr
    R = _columns([cy * cp, cy * sp_sr - sy * cr, cy * sp_cr + sy * sr,
                  sy * cp, sy * sp_sr + cy * cr, sy * sp_cr - cy * sr,
                  -sp, cp * sr, cp * cr]).reshape(-1, 3, 3)
    rd, pd, yd = state[:, 9], state[:, 10], state[:, 11]
    cp_yd = cp * yd
    w = _columns([rd - sp * yd, cr * pd + sr * cp_yd, cr * cp_yd - sr * pd])
    return R, w


@functools.lru_cache(maxsize=64)
def _diagonal_inertia_constants(params):
    """For a diagonal inertia: (1/J_ii, gyroscopic coefficients (J_zz - J_yy)/J_xx, ...)."""
    J = params.inertia_matrix
    if np.any(J != np.diag(np.diag(J))):
        return None
    jx, jy, jz = np.diag(J)
    return (1.0 / jx, 1.0 / jy, 1.0 / jz), ((jz - jy) / jx, (jx - jz) / jy, (jy - jx) / jz)


def quadrotor_derivatives(state, rotor_thrusts, params):
    """Time derivatives of N Drake quadrotors.

    Args:
        state: ``(N, 12)`` Drake QuadrotorPlant states (see module docstring).
        rotor_thrusts: ``(N, 4)`` rotor inputs ``u``.
        params: QuadrotorParams.
    Returns:
        ``(N, 12)`` state derivatives, equal to ``QuadrotorPlant(m, L, I, kF, kM)``'s.

    Float arrays take the vectorized numpy path; numpy object arrays of AutoDiffXd or
    symbolic Expression work through the same code (numpy dispatches sin/cos per element).
    """
    return _derivatives_from_wrench(state, rotor_wrench(rotor_thrusts, params), params)


def _derivatives_from_wrench(state, wrench, params):
    J_T, J_inv_T = _inertia_constants(params)
    sin, cos = np.sin(state[:, 3:5]), np.cos(state[:, 3:5])
    sr, sp, cr, cp = sin[:, 0], sin[:, 1], cos[:, 0], cos[:, 1]
    sy, cy = np.sin(state[:, 5]), np.cos(state[:, 5])
    rd, pd, yd = state[:, 9], state[:, 10], state[:, 11]

    f = wrench[:, 0] / params.mass
    cr_f, sr_f = cr * f, sr * f
    sp_cr_f = sp * cr_f
    # Translational: (R e3) F / m - g e3, R e3 = third column of Rz Ry Rx.
    accel = _columns([cy * sp_cr_f + sy * sr_f, sy * sp_cr_f - cy * sr_f,
                      cp * cr_f - params.gravity])

    # Body rates w = E(r, p) rpy_dot and Euler's equation J w_dot = M - w x J w.
    cr_cp, sr_cp = cr * cp, sr * cp
    wx = rd - sp * yd
    wy = cr * pd + sr_cp * yd
    wz = cr_cp * yd - sr * pd
    diagonal = _diagonal_inertia_constants(params)
    if diagonal is not None:
        # Principal axes (both presets): Euler's equations component-wise, no 3x3 products.
        (ix, iy, iz), (gx, gy, gz) = diagonal
        ax = wrench[:, 1] * ix - gx * (wy * wz)
        ay = wrench[:, 2] * iy - gy * (wz * wx)
        az = wrench[:, 3] * iz - gz * (wx * wy)
    else:
        w = _columns([wx, wy, wz])
        alpha = (wrench[:, 1:] - _cross(w, w @ J_T)) @ J_inv_T
        ax, ay, az = alpha[:, 0], alpha[:, 1], alpha[:, 2]
    # d/dt (E rpy_dot) = alpha  =>  rpy_ddot = E^-1 (alpha - E_dot rpy_dot).
    rd_pd, sp_pd = rd * pd, sp * pd
    bx = ax + cp * (pd * yd)
    by = ay + sr * rd_pd - (cr_cp * rd - sr * sp_pd) * yd
    bz = az + cr * rd_pd + (sr_cp * rd + cr * sp_pd) * yd
    yaw_dd = (sr * by + cr * bz) / cp
    rpy_ddot = _columns([bx + sp * yaw_dd, cr * by - sr * bz, yaw_dd])
    return np.concatenate([state[:, 6:12], accel, rpy_ddot], axis=1)


_NEXT = np.array([1, 2, 0])
_PREV = np.array([2, 0, 1])


def _cross(a, b):
    """Row-wise cross product of ``(N, 3)`` arrays (float or object)."""
    return a[:, _NEXT] * b[:, _PREV] - a[:, _PREV] * b[:, _NEXT]


def rk4_step(state, rotor_thrusts, params, time_step):
    """One classical Runge-Kutta-4 step of :func:`quadrotor_derivatives` with the input held."""
    h = time_step
    wrench = rotor_wrench(rotor_thrusts, params)
    k1 = _derivatives_from_wrench(state, wrench, params)
    k2 = _derivatives_from_wrench(state + (0.5 * h) * k1, wrench, params)
    k3 = _derivatives_from_wrench(state + (0.5 * h) * k2, wrench, params)
    k4 = _derivatives_from_wrench(state + h * k3, wrench, params)
    return state + (h / 6.0) * (k1 + 2.0 * (k2 + k3) + k4)


def hover_state(positions, yaws=None):
    """``(N, 12)`` states at rest at ``positions`` ``(N, 3)`` with ``yaws`` ``(N,)``."""
    positions = np.atleast_2d(np.asarray(positions, dtype=float))
    state = np.zeros((positions.shape[0], STATE_SIZE))
    state[:, :3] = positions
    if yaws is not None:
        state[:, 5] = yaws
    return state


@TemplateSystem.define("SwarmQuadrotorPlant_")
def SwarmQuadrotorPlant_(T):

    class Impl(LeafSystem_[T]):
        """N Drake quadrotors in one system.

        Input port ``rotor_thrusts`` (4N, quad-major ``(N, 4)``), output port ``state``
        (12N, quad-major ``(N, 12)``; a state output port, so no direct feedthrough).

        Args:
            num_quads: N >= 1.
            params: QuadrotorParams (default Drake's QuadrotorPlant defaults).
            time_step: None (default) for 12N continuous states, the exact equivalent of N
                Drake plants integrated by the Simulator's integrator. A float h makes the
                plant discrete: one classical RK4 step of period h per update with the rotor
                input held (zero-order hold) over the step. That costs 4 vectorized
                derivative evaluations per step and no integrator overhead -- the fast path
                for large swarms. Pair it with a continuous (``period=None``)
                FlatnessController: the controller output is then evaluated once per plant
                step from the current state, i.e. a zero-order-hold controller at rate 1/h
                with no delay. (With a discrete controller at the same period the plant
                would apply the command computed one period earlier, because simultaneous
                discrete updates all read the pre-update state.) With the input held over a
                step the plant ODE is smooth rigid-body motion: over 0.5 s RK4 agrees with
                the continuous plant to 3e-8 at h = 1/256 s and 5e-7 at h = 1/128 s
                (tests/test_plant.py).
        """

        def _construct(self, num_quads, params=None, time_step=None, converter=None):
            LeafSystem_[T].__init__(self, converter)
            if int(num_quads) != num_quads or num_quads < 1:
                raise ValueError(f"SwarmQuadrotorPlant num_quads: expected an integer >= 1, got {num_quads!r}")
            if params is None:
                params = QuadrotorParams.drake_default()
            if not isinstance(params, QuadrotorParams):
                raise TypeError(f"SwarmQuadrotorPlant params: expected QuadrotorParams, got {type(params).__name__}")
            if time_step is not None and not (np.isfinite(time_step) and time_step > 0):
                raise ValueError(f"SwarmQuadrotorPlant time_step: expected None or a positive number, got {time_step!r}")
            self.num_quads = int(num_quads)
            self.params = params
            self.time_step = None if time_step is None else float(time_step)
            n = self.num_quads
            self._input = self.DeclareVectorInputPort("rotor_thrusts", INPUT_SIZE * n)
            if self.time_step is None:
                index = self.DeclareContinuousState(STATE_SIZE * n)
            else:
                index = self.DeclareDiscreteState(STATE_SIZE * n)
                self.DeclarePeriodicDiscreteUpdateEvent(self.time_step, 0.0, self._rk4_update)
            self.DeclareStateOutputPort("state", index)

        def _construct_copy(self, other, converter=None):
            Impl._construct(self, other.num_quads, other.params, other.time_step, converter=converter)

        def _inputs(self, context):
            return self._input.Eval(context).reshape(self.num_quads, INPUT_SIZE)

        def DoCalcTimeDerivatives(self, context, derivatives):
            state = context.get_continuous_state_vector().CopyToVector()
            xdot = quadrotor_derivatives(state.reshape(self.num_quads, STATE_SIZE),
                                         self._inputs(context), self.params)
            derivatives.get_mutable_vector().SetFromVector(xdot.reshape(-1))

        def _rk4_update(self, context, discrete_state):
            state = context.get_discrete_state_vector().CopyToVector()
            new = rk4_step(state.reshape(self.num_quads, STATE_SIZE), self._inputs(context),
                           self.params, self.time_step)
            discrete_state.get_mutable_vector().SetFromVector(new.reshape(-1))

        def set_swarm_state(self, context, state):
            """Write ``(N, 12)`` states into ``context`` (continuous or discrete)."""
            state = np.asarray(state)
            if state.shape != (self.num_quads, STATE_SIZE):
                raise ValueError(f"SwarmQuadrotorPlant state: expected shape ({self.num_quads}, 12), got {state.shape}")
            if self.time_step is None:
                context.SetContinuousState(state.reshape(-1))
            else:
                context.SetDiscreteState(state.reshape(-1))

        def swarm_state(self, context):
            """``(N, 12)`` states from ``context``."""
            if self.time_step is None:
                x = context.get_continuous_state_vector().CopyToVector()
            else:
                x = context.get_discrete_state_vector().CopyToVector()
            return x.reshape(self.num_quads, STATE_SIZE)

    return Impl


SwarmQuadrotorPlant = SwarmQuadrotorPlant_[None]
