"""Operating points of the swarm diagram: hovering in formation, cruising, turning, or the
state a simulation reached at a time.

For hover, cruise and turn the scenario's diagram is built with its operator replaced by a
constant stick (a one-sample ``ScriptedOperator``) and the Context is trimmed by hand: the stick
filter holds the stick, the VRB chains move at the commanded velocity or yaw rate with every
higher derivative zero, the field chains are at rest (free space: checked), and every quad flies
its slot on the flatness trajectory of that VRB motion (``flat_to_state_and_input``), so the
controller starts with zero error; then the diagram's initialization events run (the safety
layer starts on the nominal). In free space hover is an equilibrium (near a cylinder V1 and V2
push the VRB and the references: the linearization's ``drift`` says how much); a cruise is one up to a translation and a
turn up to a rotation about the vertical, whose one-period Jacobian is that of the
instant (its drift is reported). ``at`` simulates the scenario itself to the time and takes its
Context as it is there.
"""

import dataclasses
import math

import numpy as np
from pydrake.systems.analysis import Simulator

from drake_vrb.diagram import build_swarm_diagram, initialize_context
from drake_vrb.math.layouts import (
    EULER_YAW,
    FILTERED_PITCH,
    FILTERED_ROLL,
    FILTERED_THROTTLE,
    FILTERED_YAW,
    FILTERED_YAW_RATE,
    JET_SIZE,
    VRB_EULER,
    VRB_POSITION,
)
from drake_vrb.operator_input.scripted import OperatorScript, ScriptedOperator
from drake_vrb.quadrotor.flatness import flat_to_state_and_input
from drake_vrb.scenario import PlantKind, resolve_scenario
from drake_vrb.vrb.kinematics import flat_outputs


class OperatingPointError(ValueError):
    """An operating point that cannot be reached; the message says why."""


@dataclasses.dataclass(frozen=True)
class OperatingPoint:
    """Where a linearization is taken.

    Attributes:
        kind: ``"hover"``, ``"cruise"``, ``"turn"`` or ``"at"``.
        time: s, the Context's time.
        command: ``(4,)`` the stick held there ``[roll, pitch, yaw_rate, throttle]``.
        velocity: ``(3,)`` VRB velocity (world, m/s); yaw_rate: rad/s.
        description: one line for people.
    """

    kind: str
    time: float
    command: np.ndarray
    velocity: np.ndarray
    yaw_rate: float
    description: str


def analysis_scenario(scenario):
    """``(scenario, adjustments)``: the scenario with the RK4 plant (the discrete diagram the
    analysis linearizes; the continuous plants have the same dynamics), and what was changed."""
    if scenario.plant is PlantKind.SWARM_RK4:
        return scenario, []
    config = dataclasses.replace(scenario.config, plant=PlantKind.SWARM_RK4.value)
    return (resolve_scenario(config, scenario.source, scenario.base_dir),
            [f"plant: '{scenario.plant.value}' analyzed as 'swarm_rk4' (the same dynamics, stepped by RK4 at "
             f"the control period)"])


def stick_for(scenario, velocity=(0.0, 0.0, 0.0), yaw_rate=0.0):
    """The stick ``(4,)`` that holds the VRB at ``velocity`` (world, m/s) or turning at
    ``yaw_rate`` (rad/s) from the scenario's initial heading; raises OperatingPointError naming the limit
    when it is outside [-1, 1] (the commanded velocity is e1/a, e2/a, e3/a per unit stick)."""
    dynamics = scenario.config.vrb_dynamics
    yaw = scenario.config.initial_vrb.yaw
    vx, vy, vz = (float(v) for v in velocity)
    forward = math.cos(yaw) * vx + math.sin(yaw) * vy
    left = -math.sin(yaw) * vx + math.cos(yaw) * vy

    def stick(value, gain):
        if value == 0.0:
            return 0.0
        return value * dynamics.a / gain if gain > 0 else math.inf

    command = np.array([-stick(left, dynamics.e1), stick(forward, dynamics.e1), stick(yaw_rate, dynamics.e3),
                        stick(vz, dynamics.e2)])
    for value, what, top in ((max(abs(command[0]), abs(command[1])), "horizontal speed", dynamics.e1),
                             (abs(command[3]), "climb rate", dynamics.e2), (abs(command[2]), "yaw rate", dynamics.e3)):
        if not value <= 1.0:
            raise OperatingPointError(f"the {what} asked for is beyond full stick: the scenario's vrb_dynamics give "
                                      f"at most {top / dynamics.a:.4g} (m/s or rad/s)")
    return command


def trimmed_diagram(scenario, velocity=(0.0, 0.0, 0.0), yaw_rate=0.0):
    """``(diagram, context, OperatingPoint)``: hover (default), cruise at ``velocity`` or turn
    at ``yaw_rate`` (module docstring). Raises OperatingPointError for a keyframed VRB (no stick)
    unless hovering, and for both a velocity and a yaw rate (a circle is no steady state of the
    chains)."""
    velocity = np.asarray(velocity, dtype=float)
    moving, turning = bool(np.any(velocity != 0.0)), yaw_rate != 0.0
    if moving and turning:
        raise OperatingPointError("an operating point cruises or turns, not both (a circling VRB chain is not at rest)")
    keyframed = bool(scenario.config.operator.keyframes)
    if keyframed and (moving or turning):
        raise OperatingPointError("a keyframed VRB follows its keyframes: analyze it at a time of its flight instead")
    command = np.zeros(4) if keyframed else stick_for(scenario, velocity, yaw_rate)
    script = OperatorScript(joystick=[[0.0, *command.tolist()]], interpolation="hold")
    operator = None if keyframed else ScriptedOperator(script, scenario.library.names)
    diagram = build_swarm_diagram(scenario, operator_source=operator)
    context = diagram.CreateDefaultContext()
    initialize_context(diagram, context, scenario)
    position, euler = scenario.initial_vrb_pose()
    vrb = np.zeros((2, JET_SIZE, 3))
    vrb[VRB_POSITION, 0], vrb[VRB_POSITION, 1] = position, velocity
    vrb[VRB_EULER, 0], vrb[VRB_EULER, 1, EULER_YAW] = euler, yaw_rate
    if not keyframed:
        joystick = diagram.GetSubsystemByName("joystick_filter")
        filtered = np.zeros(8)
        filtered[[FILTERED_ROLL, FILTERED_PITCH, FILTERED_YAW_RATE, FILTERED_THROTTLE]] = command[[0, 1, 2, 3]]
        filtered[FILTERED_YAW] = euler[EULER_YAW]
        joystick_context = joystick.GetMyMutableContextFromRoot(context)
        joystick_context.SetDiscreteState(0, filtered)
        joystick_context.SetDiscreteState(1, command)
        source = diagram.GetSubsystemByName("vrb_source")
        source.GetMyMutableContextFromRoot(context).SetDiscreteState(0, vrb.reshape(-1))
    local = scenario.library[scenario.config.initial_formation].rest_jets()
    state, _ = flat_to_state_and_input(flat_outputs(vrb, local), scenario.params)
    plant = diagram.GetSubsystemByName("plant")
    plant.set_swarm_state(plant.GetMyMutableContextFromRoot(context), state)
    diagram.ExecuteInitializationEvents(context)
    if moving:
        kind, what = "cruise", f"cruising at {np.round(velocity, 4).tolist()} m/s"
    elif turning:
        kind, what = "turn", f"turning at {yaw_rate:.4g} rad/s"
    else:
        kind, what = "hover", "hovering"
    point = OperatingPoint(kind, 0.0, command, velocity, float(yaw_rate),
                           f"{what} in {scenario.config.initial_formation}")
    return diagram, context, point


def simulated_diagram(scenario, time):
    """``(diagram, context, OperatingPoint)``: the scenario's own diagram simulated to ``time``
    s (the pending updates of that tick not yet made: the state the next step starts from)."""
    if not 0.0 <= time <= scenario.config.duration:
        raise OperatingPointError(f"--at: expected a time in [0, {scenario.config.duration:g}] s (the scenario's "
                                  f"duration), got {time:g}")
    diagram = build_swarm_diagram(scenario)
    simulator = Simulator(diagram)
    initialize_context(diagram, simulator.get_mutable_context(), scenario)
    simulator.Initialize()
    simulator.AdvanceTo(time)
    context = simulator.get_context().Clone()
    command = np.array(diagram.GetOutputPort("operator_command").Eval(context))
    vrb = np.array(diagram.GetOutputPort("vrb_jet").Eval(context)).reshape(2, JET_SIZE, 3)
    index = int(diagram.GetOutputPort("formation_index").Eval(context)[0])
    point = OperatingPoint("at", float(context.get_time()), command, vrb[VRB_POSITION, 1].copy(),
                           float(vrb[VRB_EULER, 1, EULER_YAW]),
                           f"the flight at t = {context.get_time():.4g} s ({scenario.library.names[index]}, VRB at "
                           f"{np.linalg.norm(vrb[VRB_POSITION, 1]):.3g} m/s, yaw rate "
                           f"{vrb[VRB_EULER, 1, EULER_YAW]:.3g} rad/s)")
    return diagram, context, point
