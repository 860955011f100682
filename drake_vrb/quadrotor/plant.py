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
counts). ``tests/quadrotor/test_plant.py`` checks the derivatives against Drake's own plant to 1e-12.
Given a ``PlantModel`` (``quadrotor.plant_model``: the true quads' figures, RotorPy's
aerodynamics and motors, the wind) the RK4 plant steps that model instead; an
``external_force`` input adds a force on each quad in either case.

One vectorized system, not N Drake plants: a per-quad system costs a Python/C++ call chain
per quad per step (200 Drake plants ran at 0.3x real time). Inside, the dynamics run
COMPONENT-MAJOR on ``(12, N)`` arrays (``_derivative_rows``).
"""

import numpy as np
from pydrake.systems.framework import LeafSystem_
from pydrake.systems.scalar_conversion import TemplateSystem

from drake_vrb.math import compiled
from drake_vrb.math.checks import check_num_quads
from drake_vrb.math.layouts import ROTOR_COUNT, STATE_SIZE, XYZ
from drake_vrb.math.ports import vector_view
from drake_vrb.math.rotations import columns, cross_rows, euler_accelerations
from drake_vrb.quadrotor.kernels import rk4_kernel
from drake_vrb.quadrotor.params import QuadrotorParams, per_params_constants
from drake_vrb.quadrotor.plant_model import PlantModel, model_rk4_step_compiled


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
    return columns([kF * (u0 + u1 + u2 + u3), (L * kF) * (u1 - u3), (L * kF) * (u2 - u0),
                     kM * (u0 - u1 + u2 - u3)])


@per_params_constants
def _derivative_constants(params):
    """Constants of :func:`_derivative_rows` for a (hashable, frozen) QuadrotorParams.

    Returns ``(input_map, gyro)``: ``input_map`` ``(4, 4)`` maps rotor inputs ``u`` to
    ``[F / m, J^-1 M]`` (one matmul per held input); ``gyro`` is ``(3, 1)`` Euler coefficients
    ``[(Jz - Jy)/Jx, (Jx - Jz)/Jy, (Jy - Jx)/Jz]`` for a diagonal (principal-axes) inertia,
    or ``(J, J^-1)`` for a full one.
    """
    J = params.inertia_matrix
    J_inv = np.linalg.inv(J)
    A = rotor_wrench_matrix(params)
    input_map = np.vstack([A[:1] / params.mass, J_inv @ A[1:]])
    if np.all(J == np.diag(np.diag(J))):
        jx, jy, jz = np.diag(J)
        input_map[1:] = A[1:] / np.diag(J)[:, None]  # exact per-axis division, as before
        gyro = np.array([[(jz - jy) / jx], [(jx - jz) / jy], [(jy - jx) / jz]])
    else:
        gyro = (J, J_inv)
    return input_map, gyro


def _derivative_rows(X, held, params, acceleration=None):
    """Time derivatives of N quads, COMPONENT-MAJOR (the hot loop of the plant).

    Args:
        X: ``(12, N)`` states, row k = Drake state component k of every quad (float or
            object arrays of AutoDiffXd / Expression).
        held: ``(4, N)`` = ``_derivative_constants(params)[0] @ u``: rows ``F / m`` and
            ``J^-1 M`` (body frame) of the rotor input, computed once per held input.
        params: QuadrotorParams.
        acceleration: ``(3, N)`` world-frame acceleration of an external force, or None.
    Returns:
        ``(12, N)`` state derivatives, equal to Drake's QuadrotorPlant's (to round-off).

    Component-major because every numpy call here costs ~1 us whatever N: rows are
    contiguous (views, no strided copies) and the angle and gyroscopic terms run as one
    ``(3, N)`` call each instead of three.
    """
    _, gyro = _derivative_constants(params)
    sin, cos = np.sin(X[3:6]), np.cos(X[3:6])
    sr, sp, sy = sin[0], sin[1], sin[2]
    cr, cp, cy = cos[0], cos[1], cos[2]
    rd, pd, yd = X[9], X[10], X[11]
    # Object (AutoDiffXd / Expression) if either the state or the input is.
    out = np.empty(X.shape, dtype=np.result_type(X, held))
    out[0:6] = X[6:12]

    # Translational: (R e3) F / m - g e3, R e3 = third column of Rz Ry Rx.
    f = held[0]
    cr_f, sr_f = cr * f, sr * f
    sp_cr_f = sp * cr_f
    out[6] = cy * sp_cr_f + sy * sr_f
    out[7] = sy * sp_cr_f - cy * sr_f
    out[8] = cp * cr_f - params.gravity
    if acceleration is not None:
        out[6:9] += acceleration

    # Body rates w = E(r, p) rpy_dot and Euler's equation J w_dot = M - w x J w.
    cr_cp, sr_cp = cr * cp, sr * cp
    wx, wy, wz = rd - sp * yd, cr * pd + sr_cp * yd, cr_cp * yd - sr * pd
    if isinstance(gyro, tuple):
        J, J_inv = gyro
        w = np.array([wx, wy, wz])
        alpha = held[1:] - J_inv @ cross_rows(w, J @ w)
    else:
        # Principal axes (both presets): w x J w is component-wise J-scaled w_j w_k; the
        # rows [wy, wz, wx] and [wz, wx, wy] are slices of one 5-row array (no fancy index).
        w_cyclic = np.array([wx, wy, wz, wx, wy])
        alpha = held[1:] - gyro * (w_cyclic[1:4] * w_cyclic[2:5])
    out[9], out[10], out[11] = euler_accelerations(sr, cr, sp, cp, rd, pd, yd, alpha)
    return out


def _held_input(rotor_thrusts, params):
    """``(4, N)`` rows ``[F / m, J^-1 M]`` of ``(N, 4)`` rotor inputs (see _derivative_rows)."""
    return _derivative_constants(params)[0] @ rotor_thrusts.T


def quadrotor_derivatives(state, rotor_thrusts, params):
    """Time derivatives of N Drake quadrotors.

    Args:
        state: ``(N, 12)`` Drake QuadrotorPlant states (see module docstring).
        rotor_thrusts: ``(N, 4)`` rotor inputs ``u``.
        params: QuadrotorParams.
    Returns:
        ``(N, 12)`` state derivatives, equal to ``QuadrotorPlant(m, L, I, kF, kM)``'s (a
        transposed view of the component-major result; ``reshape(-1)`` gives the flat
        quad-major vector).

    Float arrays take the vectorized numpy path; numpy object arrays of AutoDiffXd or
    symbolic Expression work through the same code (numpy dispatches sin/cos per element).
    """
    X = np.ascontiguousarray(np.asarray(state).T)  # strided loops cost several times more
    return _derivative_rows(X, _held_input(np.asarray(rotor_thrusts), params), params).T


def rk4_step(state, rotor_thrusts, params, time_step, external_force=None):
    """One classical Runge-Kutta-4 step of :func:`quadrotor_derivatives` with the input held.

    ``state`` ``(N, 12)``, ``rotor_thrusts`` ``(N, 4)``, ``external_force`` ``(N, 3)`` (world, N)
    or None; returns the ``(N, 12)`` state after ``time_step`` s (a transposed view). The four
    stages share the held input's wrench and run component-major on one ``(12, N)`` copy.
    """
    h = time_step
    held = _held_input(np.asarray(rotor_thrusts), params)
    push = None if external_force is None else np.asarray(external_force).T / params.mass
    X = np.asarray(state).T.copy()
    k1 = _derivative_rows(X, held, params, push)
    k2 = _derivative_rows(X + (0.5 * h) * k1, held, params, push)
    k3 = _derivative_rows(X + (0.5 * h) * k2, held, params, push)
    k4 = _derivative_rows(X + h * k3, held, params, push)
    return (X + (h / 6.0) * (k1 + 2.0 * (k2 + k3) + k4)).T


def rk4_step_compiled(state, rotor_thrusts, params, time_step, out=None):
    """:func:`rk4_step` by the compiled kernel (``quadrotor.kernels.rk4_kernel``) when the
    kernels are enabled (``drake_vrb.math.compiled``) and the inertia is diagonal, else by
    :func:`rk4_step` itself. ``state`` ``(N, 12)`` and ``rotor_thrusts`` ``(N, 4)`` float
    arrays; returns the ``(N, 12)`` next state (written into ``out`` if given)."""
    input_map, gyro = _derivative_constants(params)
    if not compiled.ENABLED or isinstance(gyro, tuple):
        new = rk4_step(state, rotor_thrusts, params, time_step)
        if out is None:
            return new
        out[...] = new
        return out
    out = np.empty(state.shape) if out is None else out
    rk4_kernel(np.ascontiguousarray(state, dtype=float), np.ascontiguousarray(rotor_thrusts, dtype=float),
               input_map, gyro[:, 0], float(params.gravity), float(time_step), out)
    return out


def hover_state(positions, yaws=None):
    """``(N, 12)`` states at rest at ``positions`` ``(N, 3)`` with ``yaws`` ``(N,)``."""
    positions = np.atleast_2d(np.asarray(positions, dtype=float))
    state = np.zeros((positions.shape[0], STATE_SIZE))
    state[:, :3] = positions
    state[:, 5] = 0.0 if yaws is None else yaws
    return state


def _checked_model(model, num_quads, params, time_step, scalar):
    """``model`` if it is None or a PlantModel the plant can step, else a clear error."""
    if model is None:
        return None
    if not isinstance(model, PlantModel):
        raise TypeError(f"SwarmQuadrotorPlant model: expected a PlantModel, got {type(model).__name__}")
    if model.num_quads != num_quads or model.params != params:
        raise ValueError(f"SwarmQuadrotorPlant model: expected {num_quads} quads assuming the plant's params, got "
                         f"{model.num_quads} quads")
    if time_step is None or scalar is not float:
        raise ValueError("SwarmQuadrotorPlant model: the plant model is stepped by RK4 (give time_step) in floats")
    return model


def hold_quads(old, new, resting, falling, h, gravity):
    """Overwrite the next states ``new`` ``(N, 12)`` of held quads from ``old``: ``resting`` ones
    stay at rest; ``falling`` ones fall freely (exactly) over the step ``h``, not rotating."""
    new[resting] = old[resting]
    new[resting, 6:] = 0.0
    new[falling] = old[falling]
    new[falling, :3] += h * old[falling, 6:9]
    new[falling, 2] -= 0.5 * gravity * h * h
    new[falling, 8] -= gravity * h
    new[falling, 9:] = 0.0


@TemplateSystem.define("SwarmQuadrotorPlant_")
def SwarmQuadrotorPlant_(T):

    class Impl(LeafSystem_[T]):
        """N Drake quadrotors in one system.

        .. pydrake_system::

            name: SwarmQuadrotorPlant
            input_ports:
            - rotor_thrusts
            - external_force
            - wind_velocity
            - motor_noise
            - held
            output_ports:
            - state
            - rotor_speeds

        ``rotor_thrusts`` (4N): Drake's rotor inputs u, quad-major ``(N, 4)`` ("+" layout,
        body frame; thrust kF u per rotor, N). ``external_force`` (3N): ``(N, 3)`` a force on
        each quad's centre of mass (world frame, N), zero when unconnected. ``state`` (12N):
        quad-major ``(N, 12)`` Drake QuadrotorPlant states (world frame, z up; m, rad, m/s,
        Euler-angle rates rad/s); a state output port, so no direct feedthrough.

        With a ``model`` (``plant_model.PlantModel``: the quads' true mass, inertia and rotor
        constants, RotorPy's aerodynamics and motors) the plant also has ``wind_velocity``
        (3N): ``(N, 3)`` the air's velocity at each quad (world frame, m/s; zero when
        unconnected), which acts through the aerodynamics; with motor lag ``rotor_speeds``
        (4N): ``(N, 4)`` rotor speeds (rad/s, state output) and, with motor noise,
        ``motor_noise`` (4N): standard normal samples, new at every plant step, scaled by
        ``model.motors.noise`` and added to the speeds after each step (as RotorPy adds its).
        ``held`` (N, optional; ``faults.injection.RotorFaults``): 1 keeps a quad at rest where
        it is (crashed); 2 lets it fall freely, attitude frozen (motors off; Drake's Euler
        angles could not follow a tumble); 0 or unconnected: flown.

        Args:
            num_quads: N >= 1.
            params: QuadrotorParams (default Drake's QuadrotorPlant defaults).
            time_step: None (default) for 12N continuous states, the exact equivalent of N
                Drake plants integrated by the Simulator's integrator. A float h makes the
                plant discrete: one classical RK4 step of period h per update with the rotor
                input held over the step -- the fast path for large swarms. Pair it with a
                continuous (``period=None``) FlatnessController, evaluated once per plant
                step from the current state (a discrete one at the same period would apply
                the command of one period earlier: simultaneous discrete updates read the
                pre-update state). Over 0.5 s RK4 agrees with the continuous plant to 3e-8
                at h = 1/256 s and 5e-7 at h = 1/128 s (tests/quadrotor/test_plant.py).
            model: None (Drake's QuadrotorPlant dynamics) or a PlantModel of N quads assuming
                ``params``; needs ``time_step`` (one RK4 step of the model per update,
                ``plant_model.model_rk4_step``) and float scalars. An ``external_force``
                without a model steps ``PlantModel.nominal(params, N)``, the same dynamics
                plus the force.
        """

        def _construct(self, num_quads, params=None, time_step=None, model=None, converter=None):
            LeafSystem_[T].__init__(self, converter)
            num_quads = check_num_quads(num_quads, "SwarmQuadrotorPlant")
            if params is None:
                params = QuadrotorParams.drake_default()
            if not isinstance(params, QuadrotorParams):
                raise TypeError(f"SwarmQuadrotorPlant params: expected QuadrotorParams, got {type(params).__name__}")
            if time_step is not None and not (np.isfinite(time_step) and time_step > 0):
                raise ValueError(
                    f"SwarmQuadrotorPlant time_step: expected None or a positive number, got {time_step!r}")
            n = self.num_quads = int(num_quads)
            self.params = params
            self.time_step = None if time_step is None else float(time_step)
            self.model = _checked_model(model, n, params, self.time_step, T)
            self._input = self.DeclareVectorInputPort("rotor_thrusts", ROTOR_COUNT * n)
            self._force = self.DeclareVectorInputPort("external_force", XYZ * n)
            self._held_input = self.DeclareVectorInputPort("held", n)
            self._wind = self._motor_noise = self._speeds_index = None
            if self.model is not None:
                self._wind = self.DeclareVectorInputPort("wind_velocity", XYZ * n)
                if self.model.motors.noise > 0:
                    self._motor_noise = self.DeclareVectorInputPort("motor_noise", ROTOR_COUNT * n)
            if self.time_step is None:
                self._state_index = self.DeclareContinuousState(STATE_SIZE * n)
            else:
                self._state_index = self.DeclareDiscreteState(STATE_SIZE * n)
                if self.model is not None and self.model.motors.dynamic:
                    self._speeds_index = self.DeclareDiscreteState(self.model.hover_speeds().reshape(-1))
                    self._speeds_port = self.DeclareStateOutputPort("rotor_speeds", self._speeds_index)
                self.DeclarePeriodicDiscreteUpdateEvent(self.time_step, 0.0, self._rk4_update)
            self._state_port = self.DeclareStateOutputPort("state", self._state_index)
            self._zeros = np.zeros((n, XYZ))
            self._nominal = None  # the model stepped for an external force without a model
            self._scratch_speeds = np.empty((n, ROTOR_COUNT))

        def _construct_copy(self, other, converter=None):
            Impl._construct(self, other.num_quads, other.params, other.time_step, other.model, converter=converter)

        def _inputs(self, context):
            return vector_view(self._input, context).reshape(self.num_quads, ROTOR_COUNT)

        def _vectors(self, port, context):
            """``(N, 3)`` values of an optional input ``port``, zeros when unconnected."""
            if port is None or not port.HasValue(context):
                return self._zeros
            return vector_view(port, context).reshape(self.num_quads, XYZ)

        def DoCalcTimeDerivatives(self, context, derivatives):
            state = context.get_continuous_state_vector().CopyToVector()
            xdot = quadrotor_derivatives(state.reshape(self.num_quads, STATE_SIZE),
                                         self._inputs(context), self.params)
            if self._force.HasValue(context):
                xdot[:, 6:9] += self._vectors(self._force, context) / self.params.mass
            held = self._held(context)
            if held is not None:
                resting, falling = held
                xdot[resting] = 0.0
                xdot[falling, 3:6] = xdot[falling, 9:] = xdot[falling, 6:8] = 0.0
                xdot[falling, 8] = -self.params.gravity
            derivatives.get_mutable_vector().SetFromVector(xdot.reshape(-1))

        def _held(self, context):
            """``(resting, falling)`` indices of the quads held, or None."""
            if not self._held_input.HasValue(context):
                return None
            held = self._held_input.Eval(context)
            if not held.any():
                return None
            return np.flatnonzero(np.abs(held - 1.0) < 0.5), np.flatnonzero(held > 1.5)

        def _rk4_update(self, context, discrete_state):
            self._rk4_step(context, discrete_state)
            held = self._held(context) if T is float else None
            if held is not None:
                n, index = self.num_quads, self._state_index
                old = context.get_discrete_state(index).get_value().reshape(n, STATE_SIZE)
                new = discrete_state.get_mutable_vector(index).get_mutable_value().reshape(n, STATE_SIZE)
                hold_quads(old, new, *held, self.time_step, self.params.gravity)

        def _rk4_step(self, context, discrete_state):
            n, index = self.num_quads, self._state_index
            if T is not float:  # Drake's dynamics plus the force (linearization, symbolic analysis)
                force = vector_view(self._force, context).reshape(n, XYZ) if self._force.HasValue(context) else None
                state = context.get_discrete_state(index).CopyToVector()
                new = rk4_step(state.reshape(n, STATE_SIZE), self._inputs(context), self.params, self.time_step,
                               force)
                discrete_state.get_mutable_vector(index).SetFromVector(new.reshape(-1))
                return
            state = context.get_discrete_state(index).get_value().reshape(n, STATE_SIZE)
            # Written straight into the new state's storage (a writable view): no copies.
            new = discrete_state.get_mutable_vector(index).get_mutable_value().reshape(n, STATE_SIZE)
            model = self.model
            if model is None:
                if not self._force.HasValue(context):
                    rk4_step_compiled(state, self._inputs(context), self.params, self.time_step, out=new)
                    return
                if self._nominal is None:
                    self._nominal = PlantModel.nominal(self.params, n)
                model = self._nominal
            speeds, out_speeds = self._scratch_speeds, self._scratch_speeds
            if self._speeds_index is not None:
                speeds = context.get_discrete_state(self._speeds_index).get_value().reshape(n, ROTOR_COUNT)
                out_speeds = discrete_state.get_mutable_vector(self._speeds_index).get_mutable_value().reshape(
                    n, ROTOR_COUNT)
            model_rk4_step_compiled(state, speeds, self._inputs(context), self._vectors(self._wind, context),
                                    self._vectors(self._force, context), model, self.time_step, new, out_speeds)
            if self._motor_noise is not None and self._motor_noise.HasValue(context):
                motors = model.motors
                out_speeds += motors.noise * vector_view(self._motor_noise, context).reshape(n, ROTOR_COUNT)
                np.clip(out_speeds, motors.min_speed, motors.max_speed, out=out_speeds)

        def get_rotor_thrusts_input_port(self):
            return self._input

        def get_external_force_input_port(self):
            return self._force

        def get_held_input_port(self):
            return self._held_input

        def get_wind_velocity_input_port(self):
            """The air's velocity at each quad (only with a ``model``)."""
            return self._wind

        def get_motor_noise_input_port(self):
            """Standard normal motor-noise samples (only with a model that has motor noise)."""
            return self._motor_noise

        def get_state_output_port(self):
            return self._state_port

        def get_rotor_speeds_output_port(self):
            """Rotor speeds, rad/s (only with a model that has motor lag)."""
            return self._speeds_port if self._speeds_index is not None else None

        def rotor_speeds(self, context):
            """``(N, 4)`` rotor speeds (rad/s) in ``context`` (a model with motor lag)."""
            if self._speeds_index is None:
                raise RuntimeError("SwarmQuadrotorPlant: rotor speeds are states only with a model with motor lag")
            return context.get_discrete_state(self._speeds_index).get_value().reshape(self.num_quads, ROTOR_COUNT)

        def set_swarm_state(self, context, state):
            """Write ``(N, 12)`` states into ``context`` (continuous or discrete)."""
            state = np.asarray(state)
            if state.shape != (self.num_quads, STATE_SIZE):
                raise ValueError(f"SwarmQuadrotorPlant state: expected shape ({self.num_quads}, 12), got {state.shape}")
            if self.time_step is None:
                context.SetContinuousState(state.reshape(-1))
            else:
                context.SetDiscreteState(self._state_index, state.reshape(-1))

        def swarm_state(self, context):
            """``(N, 12)`` states from ``context``."""
            if self.time_step is None:
                x = context.get_continuous_state_vector().CopyToVector()
            else:
                x = context.get_discrete_state(self._state_index).CopyToVector()
            return x.reshape(self.num_quads, STATE_SIZE)

    return Impl


SwarmQuadrotorPlant = SwarmQuadrotorPlant_[None]
