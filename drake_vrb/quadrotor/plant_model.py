"""The quadrotors as they really fly: per-quad mass, inertia and rotor constants that differ
from what the controller assumes, RotorPy's aerodynamics, motors with a speed lag, wind and an
external force (``SwarmQuadrotorPlant(model=...)``).

Per quad, with the rotor speeds W ((N, 4); states when the motors have a time constant, else
the speed command itself) and the wind at the quad (world, m/s) and an external force (world,
N) held over a step::

    m p'' = R F_B + f_ext - m g e3,     J w' = M_B - w x J w,     W' = (W_cmd - W) / tau_m

where ``(F_B, M_B)`` is RotorPy's body wrench (``aerodynamics.body_wrench``) with the true
rotor constants ``k_eta g_T`` and ``k_m g_Q`` of each rotor, and the state keeps Drake's
QuadrotorPlant layout (Euler-angle rates in 9..11). With nominal figures (``PlantModel.nominal``:
the assumed mass and inertia, gains 1, no aerodynamics, no motor lag) this is exactly Drake's
QuadrotorPlant plus ``f_ext / m`` (tests/quadrotor/test_plant_model.py).

``model_rk4_step`` is the numpy reference of one step (commands, wind and force held): the rotor
speeds by the lag's exact solution, the rigid body by classical RK4 with the speeds at each
stage's time (an RK4 step of the lag itself is unstable beyond h = 2.8 tau, and RotorPy's
Hummingbird has tau = 5 ms against 1/64 s steps); ``model_rk4_step_compiled`` is its compiled
twin (``quadrotor.kernels.model_rk4_kernel``).
"""

import dataclasses

import numpy as np

from drake_vrb.math import compiled
from drake_vrb.math.layouts import ROTOR_COUNT, STATE_SIZE
from drake_vrb.math.rotations import cross_last, euler_accelerations, rotation_and_body_rate
from drake_vrb.quadrotor.aerodynamics import ROTOR_DIRECTIONS, Aerodynamics, Motors, body_wrench, command_speeds
from drake_vrb.quadrotor.kernels import model_rk4_kernel
from drake_vrb.quadrotor.params import QuadrotorParams


def _per_quad(value, shape, name):
    array = np.array(np.broadcast_to(np.asarray(value, dtype=float), shape))
    if not np.all(np.isfinite(array)) or np.any(array <= 0):
        raise ValueError(f"PlantModel.{name}: expected positive finite values of shape {shape}")
    array.setflags(write=False)
    return array


@dataclasses.dataclass(frozen=True, eq=False)
class PlantModel:
    """The plant's true quadrotors (module docstring).

    Attributes:
        params: the QuadrotorParams the controller assumes (arm length, kF, kM, gravity).
        mass: ``(N,)`` kg.
        inertia: ``(N, 3)`` principal moments kg m^2 (body axes).
        thrust_gain, moment_gain: ``(N, 4)`` each rotor's true thrust / yaw-moment coefficient
            over the assumed one.
        aerodynamics: Aerodynamics (RotorPy's coefficients; all zero: none).
        motors: Motors (the speed command's rotor constant, lag, limits, noise).
    """

    params: QuadrotorParams
    mass: np.ndarray
    inertia: np.ndarray
    thrust_gain: np.ndarray
    moment_gain: np.ndarray
    aerodynamics: Aerodynamics = Aerodynamics()
    motors: Motors = Motors()

    def __post_init__(self):
        n = np.size(self.mass)
        object.__setattr__(self, "mass", _per_quad(self.mass, (n,), "mass"))
        for name, shape in (("inertia", (n, 3)), ("thrust_gain", (n, ROTOR_COUNT)), ("moment_gain", (n, ROTOR_COUNT))):
            object.__setattr__(self, name, _per_quad(getattr(self, name), shape, name))
        p, a, m = self.params, self.aerodynamics, self.motors
        k_m = m.thrust_coefficient * p.moment_constant / p.force_constant
        J = self.inertia
        quad = np.column_stack([1.0 / self.mass, 1.0 / J, J[:, 2] - J[:, 1], J[:, 0] - J[:, 2], J[:, 1] - J[:, 0],
                                m.thrust_coefficient * self.thrust_gain,
                                k_m * ROTOR_DIRECTIONS * self.moment_gain])
        shared = np.array([p.force_constant / m.thrust_coefficient, m.thrust_coefficient, k_m, p.arm_length,
                           *a.parasitic_drag, a.rotor_drag, a.inflow, a.translational_lift, a.flapping,
                           1.0 / m.time_constant if m.dynamic else 0.0, m.min_speed, m.max_speed, p.gravity,
                           float(a.enabled)])
        for array in (quad, shared):
            array.setflags(write=False)
        object.__setattr__(self, "_kernel_constants", (np.ascontiguousarray(quad), shared))

    @classmethod
    def nominal(cls, params, num_quads, aerodynamics=None, motors=None):
        """N quads exactly as ``params`` says (principal-axes inertia), with ``aerodynamics``
        and ``motors`` (default: a speed that follows its command at once, no limits)."""
        inertia = params.inertia_matrix
        if np.any(inertia != np.diag(np.diag(inertia))):
            raise ValueError("PlantModel: the plant model needs a principal-axes (diagonal) inertia")
        return cls(params, np.full(num_quads, params.mass), np.tile(np.diag(inertia), (num_quads, 1)),
                   np.ones((num_quads, ROTOR_COUNT)), np.ones((num_quads, ROTOR_COUNT)),
                   Aerodynamics() if aerodynamics is None else aerodynamics, Motors() if motors is None else motors)

    @property
    def num_quads(self):
        return int(self.mass.size)

    @property
    def kernel_constants(self):
        """``(quad (N, 15), shared (16,))`` of ``model_rk4_kernel``: per quad ``[1 / m, 1 / Jx,
        1 / Jy, 1 / Jz, Jz - Jy, Jx - Jz, Jy - Jx, k_eta g_T (4), dir k_m g_Q (4)]``; shared
        ``[kF / k_eta, k_eta, k_m, L, c_D (3), k_d, k_z, k_h, k_flap, 1 / tau_m (0: no lag),
        min_speed, max_speed, g, aerodynamics on]``."""
        return self._kernel_constants

    def hover_speeds(self):
        """``(N, 4)`` rotor speeds of the controller's hover command (every rotor at
        ``params.hover_rotor_thrust``)."""
        u = np.full((self.num_quads, ROTOR_COUNT), self.params.hover_rotor_thrust)
        return command_speeds(u, self.params.force_constant, self.motors)


def model_derivatives(state, speeds, wind, force, model):
    """State derivatives ``(N, 12)`` of N modelled quads at rotor speeds ``speeds`` ``(N, 4)``
    (rad/s), with the air's velocity ``wind`` and an external force ``force`` ``(N, 3)`` (world,
    m/s and N) and the ``(N, 12)`` Drake quadrotor ``state``. ``model``: PlantModel."""
    p, motors = model.params, model.motors
    R, w = rotation_and_body_rate(state)
    airspeed = np.einsum("nji,nj->ni", R, state[:, 6:9] - wind)
    k_m = motors.thrust_coefficient * p.moment_constant / p.force_constant
    F_B, M_B = body_wrench(w, speeds, airspeed, p.arm_length, model.aerodynamics,
                           motors.thrust_coefficient * model.thrust_gain, k_m * model.moment_gain)
    out = np.empty_like(state)
    out[:, :6] = state[:, 6:12]
    out[:, 6:9] = (np.einsum("nij,nj->ni", R, F_B) + force) / model.mass[:, None]
    out[:, 8] -= p.gravity
    J = model.inertia
    alpha = (M_B - cross_last(w, J * w)) / J
    sin, cos = np.sin(state[:, 3:5].T), np.cos(state[:, 3:5].T)
    out[:, 9:12] = np.array(euler_accelerations(sin[0], cos[0], sin[1], cos[1], *state[:, 9:12].T, alpha.T)).T
    return out


def rotor_speeds_over_step(speeds, commands, motors, fraction_of_step, time_step):
    """Rotor speeds a fraction of the way through a step that starts at ``speeds`` under the held
    ``commands`` ``(N, 4)``: the first-order lag's exact solution
    ``W_c + (W_0 - W_c) exp(-t / tau)`` (so the lag, however fast, never limits the step);
    the commands themselves without lag."""
    if not motors.dynamic:
        return commands
    return commands + (speeds - commands) * np.exp(-fraction_of_step * time_step / motors.time_constant)


def model_rk4_step(state, speeds, rotor_thrusts, wind, force, model, time_step):
    """One step of ``time_step`` s of N modelled quads with the rotor inputs ``u`` ``(N, 4)``,
    the wind and the force held: the rotor speeds exactly (:func:`rotor_speeds_over_step`),
    the rigid body by classical RK4 with the speeds at each stage's time. Returns ``(state (N,
    12), speeds (N, 4))``."""
    h = time_step
    commands = command_speeds(np.asarray(rotor_thrusts, dtype=float), model.params.force_constant, model.motors)
    middle, end = (rotor_speeds_over_step(speeds, commands, model.motors, c, h) for c in (0.5, 1.0))
    start = speeds if model.motors.dynamic else commands
    k1 = model_derivatives(state, start, wind, force, model)
    k2 = model_derivatives(state + (0.5 * h) * k1, middle, wind, force, model)
    k3 = model_derivatives(state + (0.5 * h) * k2, middle, wind, force, model)
    k4 = model_derivatives(state + h * k3, end, wind, force, model)
    return state + (h / 6.0) * (k1 + 2.0 * (k2 + k3) + k4), np.array(end, dtype=float)


def model_rk4_step_compiled(state, speeds, rotor_thrusts, wind, force, model, time_step, out=None, out_speeds=None):
    """:func:`model_rk4_step` by the compiled kernel when the kernels are enabled
    (``drake_vrb.math.compiled``), else by the numpy step; written into ``out`` (N, 12) and
    ``out_speeds`` (N, 4) if given. Returns ``(state, speeds)``."""
    n = state.shape[0]
    out = np.empty((n, STATE_SIZE)) if out is None else out
    out_speeds = np.empty((n, ROTOR_COUNT)) if out_speeds is None else out_speeds
    if not compiled.ENABLED:
        out[...], out_speeds[...] = model_rk4_step(state, speeds, rotor_thrusts, wind, force, model, time_step)
        return out, out_speeds
    quad, shared = model.kernel_constants
    model_rk4_kernel(*(np.ascontiguousarray(a, dtype=float) for a in (state, speeds, rotor_thrusts, wind, force)),
                     quad, shared, float(time_step), out, out_speeds)
    return out, out_speeds
