"""The simulated vehicles' airframes: N quadrotors with the project's dynamics, standing on flat
ground when they are not flying.

In the air a vehicle follows exactly the dynamics of ``SwarmQuadrotorPlant(time_step=h)``: one
classical RK4 step (:func:`drake_vrb.quadrotor.plant.rk4_step_compiled`, as the swarm plant's)
per period with the rotor input held (tests/vehicles/test_airframe.py checks that the two agree
bit for bit away from the ground); with a plant ``model`` (an environment: the true quads'
figures, aerodynamics, motors, wind) the swarm plant's model step
(:func:`drake_vrb.quadrotor.plant_model.model_rk4_step_compiled`). ``SwarmQuadrotorPlant``
models free flight only, and a touchdown is a reset of the state that only the system owning
the state may make, so the ground lives here, in the same update: after the RK4 step every
vehicle whose centre went below its ground height is put on the ground
(:func:`ground_contact`). Contact is inelastic with sticking friction and level landing gear:
height = ground, velocity zero, roll and pitch zero, angular rates zero, heading kept. A
vehicle whose rotors lift more than its weight leaves the ground by the RK4 step itself.
"""

import numpy as np
from pydrake.systems.framework import LeafSystem

from drake_vrb.math.checks import check_num_quads, check_positive
from drake_vrb.math.layouts import ROTOR_COUNT, STATE_SIZE, XYZ
from drake_vrb.quadrotor.params import QuadrotorParams
from drake_vrb.quadrotor.plant import rk4_step_compiled
from drake_vrb.quadrotor.plant_model import model_rk4_step_compiled

# Drake state indices touched by the contact (layout of drake_vrb.math.layouts).
_Z, _ROLL, _PITCH, _YAW = 2, 3, 4, 5


def ground_contact(state, ground_height):
    """Put every vehicle that is below its ground on it.

    Args:
        state: ``(N, 12)`` Drake quadrotor states (world, z up).
        ground_height: ``(N,)`` world z of each vehicle's ground (m).
    Returns:
        ``(N, 12)`` states (a copy) and ``(N,)`` bool: True where the vehicle touches the
        ground (height exactly the ground's, at rest, level, heading kept).
    """
    state = np.array(state, dtype=float)
    ground_height = np.broadcast_to(np.asarray(ground_height, dtype=float), state.shape[:1])
    touching = state[:, _Z] <= ground_height
    rows = np.flatnonzero(touching)
    if rows.size:
        x, y, yaw = state[rows, 0], state[rows, 1], state[rows, _YAW]
        state[rows] = 0.0
        state[rows, 0], state[rows, 1], state[rows, _YAW] = x, y, yaw
        state[rows, _Z] = ground_height[rows]
    return state, touching


class GroundedSwarmPlant(LeafSystem):
    """N quadrotors (SwarmQuadrotorPlant's RK4 dynamics) on flat ground.

    .. pydrake_system::

        name: GroundedSwarmPlant
        input_ports:
        - rotor_thrusts
        - wind_velocity
        - motor_noise
        output_ports:
        - state

    ``rotor_thrusts`` (4N): Drake's rotor inputs ``u`` quad-major ``(N, 4)``. ``state`` (12N):
    ``(N, 12)`` Drake QuadrotorPlant states (world frame, z up; m, rad, m/s, Euler-angle rates
    rad/s), a state output (no direct feedthrough). One discrete update per ``time_step`` h:
    an RK4 step of h with the input held, then :func:`ground_contact`. With a ``model``, as
    ``SwarmQuadrotorPlant``: ``wind_velocity`` (3N, world m/s, zero when unconnected) and, with
    motor noise, ``motor_noise`` (4N standard normal samples); the rotor speeds are states.

    Args:
        num_quads: N >= 1.
        params: QuadrotorParams.
        time_step: h (s).
        initial_positions: ``(N, 3)`` world positions at rest (on the ground: the ground height
            of vehicle i is ``initial_positions[i, 2]``), headings ``initial_yaws`` ``(N,)``.
        model: None or a ``PlantModel`` of the N vehicles assuming ``params``.
    """

    def __init__(self, num_quads, params, time_step, initial_positions, initial_yaws=None, model=None):
        super().__init__()
        self.num_quads = n = check_num_quads(num_quads, "GroundedSwarmPlant")
        if not isinstance(params, QuadrotorParams):
            raise TypeError(f"GroundedSwarmPlant params: expected QuadrotorParams, got {type(params).__name__}")
        self.params = params
        self.time_step = check_positive(time_step, "GroundedSwarmPlant time_step")
        positions = np.asarray(initial_positions, dtype=float)
        if positions.shape != (n, 3) or not np.isfinite(positions).all():
            raise ValueError(f"GroundedSwarmPlant initial_positions: expected finite ({n}, 3), got {positions.shape}")
        self.ground_height = positions[:, 2].copy()
        initial = np.zeros((n, STATE_SIZE))
        initial[:, :3] = positions
        if initial_yaws is not None:
            initial[:, _YAW] = np.asarray(initial_yaws, dtype=float).reshape(n)
        if model is not None and (model.num_quads != n or model.params != params):
            raise ValueError(f"GroundedSwarmPlant model: expected {n} vehicles assuming the airframes' params")
        self.model = model
        self._input = self.DeclareVectorInputPort("rotor_thrusts", ROTOR_COUNT * n)
        self._wind = self._noise = self._speeds_index = None
        if model is not None:
            self._wind = self.DeclareVectorInputPort("wind_velocity", XYZ * n)
            if model.motors.noise > 0:
                self._noise = self.DeclareVectorInputPort("motor_noise", ROTOR_COUNT * n)
        self._state_index = self.DeclareDiscreteState(initial.reshape(-1))
        if model is not None and model.motors.dynamic:
            self._speeds_index = self.DeclareDiscreteState(np.zeros(ROTOR_COUNT * n))  # motors off on the ground
        self.DeclarePeriodicDiscreteUpdateEvent(self.time_step, 0.0, self._update)
        self._state_port = self.DeclareStateOutputPort("state", self._state_index)
        self._no_force = np.zeros((n, XYZ))

    def get_rotor_thrusts_input_port(self):
        return self._input

    def get_wind_velocity_input_port(self):
        """The air's velocity at each vehicle (only with a ``model``)."""
        return self._wind

    def get_motor_noise_input_port(self):
        """Motor-noise samples (only with a model that has motor noise)."""
        return self._noise

    def get_state_output_port(self):
        return self._state_port

    def _update(self, context, discrete_state):
        n = self.num_quads
        state = context.get_discrete_state(self._state_index).get_value().reshape(n, STATE_SIZE)
        u = self._input.Eval(context).reshape(n, ROTOR_COUNT)
        if self.model is None:
            stepped = rk4_step_compiled(state, u, self.params, self.time_step)
        else:
            stepped = self._model_step(context, discrete_state, state, u)
        stepped, _ = ground_contact(stepped, self.ground_height)
        discrete_state.get_mutable_vector(self._state_index).SetFromVector(stepped.reshape(-1))

    def _model_step(self, context, discrete_state, state, u):
        n, motors = self.num_quads, self.model.motors
        wind = self._no_force
        if self._wind.HasValue(context):
            wind = self._wind.Eval(context).reshape(n, XYZ)
        speeds = np.zeros((n, ROTOR_COUNT))
        if self._speeds_index is not None:
            speeds = context.get_discrete_state(self._speeds_index).get_value().reshape(n, ROTOR_COUNT)
        stepped, speeds = model_rk4_step_compiled(state, speeds, u, wind, self._no_force, self.model, self.time_step)
        if self._noise is not None and self._noise.HasValue(context):
            speeds = np.clip(speeds + motors.noise * self._noise.Eval(context).reshape(n, ROTOR_COUNT),
                             motors.min_speed, motors.max_speed)
        if self._speeds_index is not None:
            discrete_state.get_mutable_vector(self._speeds_index).SetFromVector(speeds.reshape(-1))
        return stepped

    def swarm_state(self, context):
        """``(N, 12)`` states from this system's ``context``."""
        return context.get_discrete_state(self._state_index).get_value().reshape(self.num_quads, STATE_SIZE)
