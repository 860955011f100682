"""Sources of the Virtual Rigid Body trajectory: teleoperated (Sec. IV) or keyframed (Sec. III).

Both output ``vrb_jet`` (30 = ``(2, 5, 3)``, docs/interfaces.md): ``[0]`` the VRB position
p_v (world, m) and its derivatives 0..4, ``[1]`` ZYX Euler angles [roll, pitch, yaw] (rad) and
derivatives 0..4.

Teleoperation (``VrbTeleopSource``)
-----------------------------------
The paper maps filtered sticks to the VRB through ``v' = -a v + u1`` with
``u1 = [e1 theta_J, e1 phi_dot_J, e2 f_J, e3 psi_dot_J]`` (its phi_dot_J is, by symmetry with
theta_J and with u2, most likely a typo for phi_J: here roll moves the VRB sideways at a speed
proportional to the stick, as pitch does forward) and a separate filter
``a_v' = -alpha a_v + u2`` for the acceleration. Those two filters do not agree with each other
(the filtered acceleration is not the derivative of the filtered velocity), so here ONE linear
chain per axis produces p, v, a, j, s that are exact derivatives of each other:

    v_cmd  = u1 / a                      (the paper's steady state of v' = -a v + u1)
    v      = v_cmd through (a / (s + a)) (alpha / (s + alpha))^3     (real poles, no overshoot;
                                          critically damped when alpha == a, the default)
    p' = v,  a = v',  j = v'',  s = v'''  (state [p, v, a, j, s]; s' is bounded -> C4 jet)

The chain is linear and time invariant; it is discretised exactly with a zero-order hold on
v_cmd (``expm`` of the augmented matrix, once at construction). Yaw uses the same chain on
the yaw rate (yaw_rate_cmd = e3 psi_dot_J / a), yaw by integration; roll = pitch = 0.

Sign conventions (sticks act in the VRB HEADING frame, not the world frame):
    pitch > 0    -> forward, along the VRB heading (cos yaw, sin yaw)
    roll > 0     -> sideways to the RIGHT of the heading (body -y; Drake bodies have +y left),
                    like banking an aircraft right
    yaw_rate > 0 -> counter-clockwise seen from above (yaw increases; z up)
    throttle > 0 -> up (world +z); throttle 0 holds altitude. Set e2 = 0 to fly at a fixed height.

V1 (eq. 2-3, ``obstacle_field.v1_field``) is added to the commanded horizontal velocity, with
the heading v_hat taken from the stick's commanded velocity (the VRB's yaw when still); for
shapes other than the paper's cylinders it is the same field in 3-D (``v1_shapes``). Its
gain B must stay below the top stick speed e1/a so the operator can always push through (the
paper's requirement; checked at construction): the VRB is virtual and the quads' own V2 field
keeps them off the obstacle. At the flight volume's planes (ground, ceiling, fence walls) the
command is limited instead (``boundary_limit``): the VRB stops with its formation a standoff
short of the plane, whatever the stick, and slides along it.

Keyframes (``VrbKeyframeSource``): ``min_snap.min_snap_vrb`` through keyframed positions and
Euler angles (the Pyramid "rotates in place": keep the position, key roll/pitch/yaw), evaluated
at the context time (no state).
"""

import dataclasses
import math

import numpy as np
from pydrake.systems.framework import LeafSystem

from drake_vrb.math.checks import as_obstacles, check_non_negative, check_positive, finite_array
from drake_vrb.math.layouts import (
    DEFAULT_PERIOD,
    EULER_YAW,
    FILTERED_COMMAND_SIZE,
    FILTERED_PITCH,
    FILTERED_ROLL,
    FILTERED_THROTTLE,
    FILTERED_YAW_RATE,
    JET_SIZE,
    VRB_EULER,
    VRB_EULER_OFFSET,
    VRB_JET_SIZE,
    VRB_POSITION,
)
from drake_vrb.math.linear_chains import companion, zoh_discretize
from drake_vrb.vrb.boundary_limit import BoundaryLimiter
from drake_vrb.vrb.min_snap import min_snap_vrb
from drake_vrb.vrb.obstacle_field import VrbFieldParams, limited, v1_field_unchecked, v1_shapes


@dataclasses.dataclass
class VrbDynamicsParams:
    """Virtual VRB dynamics (Sec. IV), SI units.

    Attributes:
        e1: horizontal stick scale (m/s^2 per unit stick); top speed e1 / a.
        e2: throttle scale (m/s^2 per unit stick); top climb rate e2 / a.
        e3: yaw stick scale (rad/s^2 per unit stick); top yaw rate e3 / a.
        a: 1/s, the paper's velocity filter rate (first pole of the chain).
        alpha: 1/s, the three smoothing poles that give a, j, s (the paper's acceleration filter).
        obstacle_field: V1 parameters (VrbFieldParams).

    Defaults: top speed 1 m/s, climb 0.5 m/s, yaw rate 0.5 rad/s, all poles at 3 /s (a step of
    the stick reaches 90 % of its speed in about 2.2 s; peak acceleration ~ 1.1 m/s^2).
    """

    e1: float = 3.0
    e2: float = 1.5
    e3: float = 1.5
    a: float = 3.0
    alpha: float = 3.0
    obstacle_field: VrbFieldParams = dataclasses.field(default_factory=VrbFieldParams)

    def __post_init__(self):
        for name in ("e1", "e2", "e3"):
            check_non_negative(getattr(self, name), f"VrbDynamicsParams.{name}")
        for name in ("a", "alpha"):
            check_positive(getattr(self, name), f"VrbDynamicsParams.{name} (a rate, 1/s)")

    @property
    def max_speed(self):
        """m/s, horizontal speed at full stick."""
        return self.e1 / self.a


def vrb_chain(a, alpha):
    """``(F (5, 5), G (5, 1))`` of one axis: state [p, v, a, j, s], input v_cmd; poles
    ``{0, -a, -alpha, -alpha, -alpha}``, unit DC gain from v_cmd to v."""
    F = companion([0.0, -a, -alpha, -alpha, -alpha])
    G = np.zeros((5, 1))
    G[4, 0] = a * alpha ** 3
    return F, G


def stick_velocity_command(filtered, yaw, params):
    """Stick part of the commanded velocity (before V1).

    Args:
        filtered: ``(8,)`` filtered_command [roll, roll_dot, pitch, pitch_dot, yaw, yaw_rate,
            throttle, throttle_dot].
        yaw: rad, the VRB's current yaw (defines the heading frame).
        params: VrbDynamicsParams.
    Returns:
        ``(4,)`` [vx, vy (world, m/s), vz (m/s), yaw_rate (rad/s)] commands.
    """
    forward = params.e1 / params.a * float(filtered[FILTERED_PITCH])
    left = -params.e1 / params.a * float(filtered[FILTERED_ROLL])  # roll > 0 = right = body -y
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([c * forward - s * left, s * forward + c * left,
                     params.e2 / params.a * float(filtered[FILTERED_THROTTLE]),
                     params.e3 / params.a * float(filtered[FILTERED_YAW_RATE])])


class VrbTeleopSource(LeafSystem):
    """Teleoperated VRB: filtered sticks -> consistent C4 VRB jet (module docstring).

    .. pydrake_system::

        name: VrbTeleopSource
        input_ports:
        - filtered_command
        - speed_scale (optional)
        output_ports:
        - vrb_jet
        - obstacle_field
        - boundary_limit

    ``filtered_command`` (8) from the JoystickFilter (its layout). ``vrb_jet`` (30): the
    ``(2, 5, 3)`` jet of p_WV (m) and of the ZYX angles of R_WV (rad; roll = pitch = 0), the
    state itself (no direct feedthrough). ``obstacle_field`` (3): V1 (world, m/s) added
    to the commanded velocity at the last update. ``boundary_limit`` (2): the speed (m/s) the
    flight volume's planes took off the command at the last update, and the updates so far at
    which they took any. ``speed_scale`` (1, optional: full speed when unconnected): the safety
    layer's factor in [0, 1] on the stick commands, which slows the VRB when the swarm cannot
    follow.

    Args:
        period: s (default 1/128).
        params: VrbDynamicsParams (gains e1, e2, e3, a, alpha and V1).
        obstacles: ``(K, 3)`` ``[x, y, radius]`` world frame, or None.
        initial_position: ``(3,)`` world (m); the VRB starts at rest.
        initial_yaw: rad.
        shapes: a ShapeTable of the other obstacles V1 acts from (any of Drake's shapes), or None.
        half_spaces: ``[(normal (3,), offset)]`` of the flight volume's planes (free where
            ``normal . p >= offset``), kept by the boundary limiter.
        slots: ``(M, 3)`` every slot of every formation (VRB frame), for the limiter's extent.
        standoff: m the limiter keeps the slots off each plane.
    """

    def __init__(self, period=DEFAULT_PERIOD, params=None, obstacles=None,
                 initial_position=(0.0, 0.0, 0.0), initial_yaw=0.0, shapes=None, half_spaces=(), slots=None,
                 standoff=0.0):
        super().__init__()
        check_positive(period, "VrbTeleopSource period")
        self.params = VrbDynamicsParams() if params is None else params
        field = self.params.obstacle_field
        if field.gain >= self.params.max_speed and self.params.max_speed > 0:
            raise ValueError(
                f"VrbDynamicsParams.obstacle_field.gain: {field.gain} m/s must be below the top "
                f"stick speed e1/a = {self.params.max_speed:.4g} m/s so the operator can overcome V1")
        self.obstacles = as_obstacles(obstacles)
        initial_position = finite_array(initial_position, "VrbTeleopSource initial_position", (3,))
        initial_yaw = float(finite_array(initial_yaw, "VrbTeleopSource initial_yaw", ()))
        self.period = float(period)
        F, G = vrb_chain(self.params.a, self.params.alpha)
        self._phi, gamma = zoh_discretize(F, G, self.period)
        self._gamma = gamma[:, 0]
        self.shapes = shapes if shapes is not None and len(shapes) else None
        rates = sorted((self.params.a, self.params.alpha))
        self.limiter = BoundaryLimiter(half_spaces, np.zeros((0, 3)) if slots is None else slots, standoff, F,
                                       self._phi, self._gamma, rates) if half_spaces else None
        # Flat indices into the (2, 5, 3) jet of the four chains (columns x, y, z, yaw; rows
        # [p, v, a, j, s]); roll and pitch stay 0.
        orders = np.arange(JET_SIZE)[:, None]
        self._chain_entries = np.concatenate(
            [3 * orders + np.arange(3), VRB_EULER_OFFSET + 3 * orders + EULER_YAW], axis=1)
        self._command_port = self.DeclareVectorInputPort("filtered_command", FILTERED_COMMAND_SIZE)
        # Optional: the safety layer's slow-down; unconnected means full speed.
        self._scale_port = self.DeclareVectorInputPort("speed_scale", 1)
        initial = np.zeros((2, JET_SIZE, 3))
        initial[VRB_POSITION, 0] = initial_position
        initial[VRB_EULER, 0, EULER_YAW] = initial_yaw
        self._jet_index = self.DeclareDiscreteState(initial.reshape(-1))
        self._field_index = self.DeclareDiscreteState(3)
        self._limit_index = self.DeclareDiscreteState(2)
        self.DeclarePeriodicDiscreteUpdateEvent(self.period, 0.0, self._update)
        self._vrb_port = self.DeclareStateOutputPort("vrb_jet", self._jet_index)
        self._field_port = self.DeclareStateOutputPort("obstacle_field", self._field_index)
        self._limit_port = self.DeclareStateOutputPort("boundary_limit", self._limit_index)

    def get_filtered_command_input_port(self):
        return self._command_port

    def get_speed_scale_input_port(self):
        return self._scale_port

    def get_vrb_jet_output_port(self):
        return self._vrb_port

    def get_obstacle_field_output_port(self):
        return self._field_port

    def get_boundary_limit_output_port(self):
        return self._limit_port

    def step(self, jet, filtered, speed_scale=1.0):
        """One exact ZOH step: ``jet`` ``(2, 5, 3)``, ``filtered`` ``(8,)``, the safety layer's
        ``speed_scale`` in [0, 1] (on the stick commands) -> (next jet, V1 (3,), the speed the
        boundary limiter removed (m/s))."""
        flat = np.asarray(jet, dtype=float).reshape(-1)
        yaw = float(flat[VRB_EULER_OFFSET + EULER_YAW])
        command = stick_velocity_command(filtered, yaw, self.params)
        if speed_scale != 1.0:
            command *= speed_scale
        field = np.zeros(3)
        heading = (math.cos(yaw), math.sin(yaw))
        if self.obstacles.shape[0]:
            field[:2] = v1_field_unchecked(flat[:2], command[:2], self.obstacles, self.params.obstacle_field,
                                           heading, cap=self.shapes is None)
        if self.shapes is not None:
            field = limited(field + v1_shapes(flat[:3], command[:3], self.shapes, self.params.obstacle_field,
                                              heading), self.params.obstacle_field.gain)
        command[:3] += field
        chains = flat[self._chain_entries]  # (5, 4): columns x, y, z, yaw; rows [p, v, a, j, s]
        removed = 0.0
        if self.limiter is not None:
            command[:3], removed = self.limiter.limit(chains[:, :3], command[:3])
        chains = self._phi @ chains + self._gamma[:, None] * command[None, :]
        out = np.zeros(VRB_JET_SIZE)
        out[self._chain_entries] = chains
        return out.reshape(2, JET_SIZE, 3), field, removed

    def _update(self, context, discrete_state):
        filtered = self._command_port.Eval(context)
        if not math.isfinite(filtered.sum()) and not np.all(np.isfinite(filtered)):  # (sum: one call)
            raise RuntimeError(f"VrbTeleopSource: non-finite value on input 'filtered_command': {filtered.tolist()}")
        jet = context.get_discrete_state(self._jet_index).get_value()
        scale = float(self._scale_port.Eval(context)[0]) if self._scale_port.HasValue(context) else 1.0
        new_jet, field, removed = self.step(jet, filtered, scale)
        discrete_state.get_mutable_vector(self._jet_index).set_value(new_jet.reshape(-1))
        discrete_state.get_mutable_vector(self._field_index).set_value(field)
        limited_so_far = context.get_discrete_state(self._limit_index).get_value()[1] + (removed > 0)
        discrete_state.get_mutable_vector(self._limit_index).set_value([removed, limited_so_far])


class VrbKeyframeSource(LeafSystem):
    """Choreographed VRB: min-snap through keyframes, ``vrb_jet`` at the context time.

    .. pydrake_system::

        name: VrbKeyframeSource
        output_ports:
        - vrb_jet

    Args:
        times: ``(K,)`` strictly increasing (s).
        positions: ``(K, 3)`` VRB positions (world, m).
        euler: ``(K, 3)`` ZYX Euler angles [roll, pitch, yaw] (rad), yaw unwrapped.
        fixed_derivatives: passed to ``min_snap.min_snap_vrb`` (None = rest at both ends).

    Before the first / after the last keyframe the VRB rests at the end pose (the trajectory
    clamps; with rest-to-rest ends this is C4). Output only, no state.
    """

    def __init__(self, times, positions, euler, fixed_derivatives=None):
        super().__init__()
        self.trajectory = min_snap_vrb(times, positions, euler, fixed_derivatives)
        self._vrb_port = self.DeclareVectorOutputPort("vrb_jet", VRB_JET_SIZE, self._calc_vrb_jet,
                                                      prerequisites_of_calc={self.time_ticket()})

    def get_vrb_jet_output_port(self):
        return self._vrb_port

    def _calc_vrb_jet(self, context, output):
        output.SetFromVector(self.trajectory.jet(context.get_time()).reshape(-1))
