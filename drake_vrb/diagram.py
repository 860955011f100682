"""The swarm diagram: operator input to N quadrotor plants, one Drake Diagram.

::

    operator ─> joystick_filter ─> vrb_source ──────────────┐ vrb_jet
    (scripted or live)               (or keyframes)          v
       └─ formation_request ─> formation_planner ─> vector_fields ─> composer ─> controller ─> plant
                                 slot_targets       local_reference  flat_reference   rotor_thrusts  │
                                                                                       state <───────┘
    plant.state ─> clearance, visualizer (Meshcat)

Every box is one LeafSystem for the whole swarm (docs/interfaces.md). ``build_swarm_diagram``
names the subsystems as above and exports ``state``, ``flat_reference``, ``vrb_jet``,
``local_reference``, ``slot_targets``, ``formation_index``, ``slot_assignment``, ``rotor_thrusts``
and ``clearance``,
so users can add their own systems, log any port, or linearize a sub-diagram.
"""

import numpy as np

from pydrake.systems.framework import DiagramBuilder

from drake_vrb.controller import FlatnessController, connect_drake_plants
from drake_vrb.flatness import flat_to_state_and_input
from drake_vrb.joystick import JoystickFilter
from drake_vrb.monitors import ClearanceMonitor
from drake_vrb.operator import ScriptedOperator
from drake_vrb.plant import SwarmQuadrotorPlant
from drake_vrb.planner import FormationPlanner
from drake_vrb.scenario import initial_vrb_pose
from drake_vrb.vector_fields import VectorFieldSystem
from drake_vrb.visualization import SwarmVisualizer
from drake_vrb.vrb import VrbComposer, flat_outputs
from drake_vrb.vrb_sources import VrbKeyframeSource, VrbTeleopSource

MONITOR_PERIOD = 1.0 / 32.0  # s, ClearanceMonitor's running collision counts (= the log rate)
EXPORTED_OUTPUTS = {
    "state": ("plant", "state"),
    "flat_reference": ("composer", "flat_reference"),
    "vrb_jet": ("vrb_source", "vrb_jet"),
    "local_reference": ("vector_fields", "local_reference"),
    "slot_targets": ("formation_planner", "slot_targets"),
    "formation_index": ("formation_planner", "formation_index"),
    "slot_assignment": ("formation_planner", "slot_assignment"),
    "rotor_thrusts": ("controller", "rotor_thrusts"),
    "clearance": ("clearance", "clearance"),
    "collision_counts": ("clearance", "collision_counts"),
}


def scenario_obstacles(scenario):
    """``(K, 3)`` rows [x, y, radius] of the scenario's cylinders."""
    return np.array([[*o.center, o.radius] for o in scenario.obstacles], dtype=float).reshape(-1, 3)


def frame_camera(meshcat, scenario):
    """Point Meshcat's camera at the scene: the initial formation and every obstacle, seen
    from behind the start heading and above (recorded into the replay as well)."""
    start, euler = initial_vrb_pose(scenario)
    formation = scenario.library[scenario.initial_formation].positions
    points = [start + formation, np.c_[scenario_obstacles(scenario)[:, :2], np.full(len(scenario.obstacles), start[2])]]
    points = np.concatenate(points)
    lo, hi = points.min(axis=0), points.max(axis=0)
    target = 0.5 * (lo + hi)
    extent = max(float(np.max(hi - lo)), 4.0)
    yaw = euler[2]
    back = -np.array([np.cos(yaw), np.sin(yaw), 0.0])
    side = np.array([-np.sin(yaw), np.cos(yaw), 0.0])
    meshcat.SetCameraPose(target + extent * (0.35 * back - 0.4 * side + np.array([0, 0, 0.45])), target)


def build_swarm_diagram(scenario, meshcat=None, operator_source=None):
    """The swarm diagram of ``scenario`` (a loaded ``drake_vrb.scenario.Scenario``).

    Args:
        scenario: from ``load_scenario``.
        meshcat: a pydrake Meshcat to draw into (adds the ``visualizer`` subsystem), or None.
        operator_source: a LeafSystem with outputs ``operator_command`` (4) and
            ``formation_request`` (2) that replaces the scenario's scripted operator (live
            teleoperation); ignored for a keyframed VRB except for formation requests.
    Returns:
        The Diagram, with the named subsystems and exported output ports listed in the module
        docstring. Set the initial conditions with ``initialize_context``.
    """
    n = scenario.num_quads
    params = scenario.quadrotor.params()
    obstacles = scenario_obstacles(scenario)
    library = scenario.library
    planning = scenario.rates.planning
    builder = DiagramBuilder()

    operator = operator_source or ScriptedOperator(scenario.operator, library.names)
    builder.AddNamedSystem("operator", operator)
    if scenario.operator.keyframes:
        frames = scenario.operator.keyframes
        vrb_source = VrbKeyframeSource([k.time for k in frames], [k.position for k in frames],
                                       [k.euler for k in frames])
        builder.AddNamedSystem("vrb_source", vrb_source)
    else:
        joystick = builder.AddNamedSystem("joystick_filter", JoystickFilter(
            planning, scenario.joystick.time_constant, initial_yaw=scenario.initial_vrb.yaw))
        vrb_source = builder.AddNamedSystem("vrb_source", VrbTeleopSource(
            planning, scenario.vrb_dynamics, obstacles, scenario.initial_vrb.position,
            scenario.initial_vrb.yaw))
        builder.Connect(operator.GetOutputPort("operator_command"), joystick.GetInputPort("operator_command"))
        builder.Connect(joystick.GetOutputPort("filtered_command"), vrb_source.GetInputPort("filtered_command"))

    planner = builder.AddNamedSystem("formation_planner", FormationPlanner(
        library, scenario.initial_formation, scenario.transformation_duration or None, planning))
    fields = builder.AddNamedSystem("vector_fields", VectorFieldSystem(n, obstacles, scenario.fields, planning))
    composer = builder.AddNamedSystem("composer", VrbComposer(n))
    builder.Connect(operator.GetOutputPort("formation_request"), planner.GetInputPort("formation_request"))
    builder.Connect(planner.GetOutputPort("slot_targets"), fields.GetInputPort("slot_targets"))
    builder.Connect(vrb_source.GetOutputPort("vrb_jet"), fields.GetInputPort("vrb_jet"))
    builder.Connect(vrb_source.GetOutputPort("vrb_jet"), composer.GetInputPort("vrb_jet"))
    builder.Connect(fields.GetOutputPort("local_reference"), composer.GetInputPort("local_reference"))

    period = scenario.rates.controller
    if scenario.plant == "swarm_rk4":
        # The plant's RK4 update reads the controller's output at the step time, so the
        # controller is evaluated once per step with no extra delay (a discrete controller at
        # the same period would apply each command one step late). Saturation is sampled at
        # the same instants from the cached command.
        controller = FlatnessController(n, params, scenario.controller, saturation_sample_period=period)
        plant = SwarmQuadrotorPlant(n, params, time_step=period)
    else:
        controller = FlatnessController(n, params, scenario.controller, period=period)
        plant = SwarmQuadrotorPlant(n, params) if scenario.plant == "swarm" else None
    builder.AddNamedSystem("controller", controller)
    builder.Connect(composer.GetOutputPort("flat_reference"), controller.GetInputPort("flat_reference"))
    if plant is None:
        state_port, _ = connect_drake_plants(builder, controller, n, params)
        # The Multiplexer that stacks the Drake plants' states stands in for the swarm plant.
        state_port.get_system().set_name("plant")
        exports = dict(EXPORTED_OUTPUTS, state=("plant", state_port.get_name()))
    else:
        builder.AddNamedSystem("plant", plant)
        builder.Connect(controller.GetOutputPort("rotor_thrusts"), plant.GetInputPort("rotor_thrusts"))
        builder.Connect(plant.GetOutputPort("state"), controller.GetInputPort("state"))
        state_port = plant.GetOutputPort("state")
        exports = EXPORTED_OUTPUTS

    clearance = builder.AddNamedSystem("clearance", ClearanceMonitor(
        n, obstacles, params.radius, period=MONITOR_PERIOD))
    builder.Connect(state_port, clearance.GetInputPort("state"))
    if meshcat is not None:
        config = scenario.visualization
        frame_camera(meshcat, scenario)
        # Cylinders drawn well above the start altitude (they are infinitely tall in the model).
        height = 2.0 * initial_vrb_pose(scenario)[0][2] + 2.0
        formation_edges = [library[name].edges for name in library.names] if config.edges else None
        visualizer = builder.AddNamedSystem("visualizer", SwarmVisualizer(
            meshcat, n, params, obstacles, period=config.period, trails=config.trails,
            obstacle_height=height, formation_edges=formation_edges))
        builder.Connect(state_port, visualizer.GetInputPort("state"))
        builder.Connect(vrb_source.GetOutputPort("vrb_jet"), visualizer.GetInputPort("vrb_jet"))
        if config.edges:
            builder.Connect(planner.GetOutputPort("formation_index"), visualizer.GetInputPort("formation_index"))
            builder.Connect(planner.GetOutputPort("slot_assignment"), visualizer.GetInputPort("slot_assignment"))

    for name, (system_name, port_name) in exports.items():
        system = next(s for s in builder.GetSystems() if s.get_name() == system_name)
        builder.ExportOutput(system.GetOutputPort(port_name), name)
    diagram = builder.Build()
    diagram.set_name("swarm")
    return diagram


def initial_plant_state(scenario):
    """``(N, 12)``: every quad at its slot of the initial formation, at rest, on the flatness
    trajectory of the VRB at t = 0 (so the controller starts with zero error)."""
    from drake_vrb.vrb import vrb_jet
    vrb = vrb_jet(*initial_vrb_pose(scenario))
    local = scenario.library[scenario.initial_formation].rest_jets()
    state, _ = flat_to_state_and_input(flat_outputs(vrb, local), scenario.quadrotor.params())
    return state


def initialize_context(diagram, context, scenario):
    """Put the plant(s) of ``diagram`` (from build_swarm_diagram) in the ROOT ``context`` at the initial
    state (``initial_plant_state``); the controller's held command starts at hover."""
    state = initial_plant_state(scenario)
    if scenario.plant == "drake":
        for i in range(scenario.num_quads):
            plant = diagram.GetSubsystemByName(f"drake_quadrotor_{i}")
            plant.GetMyMutableContextFromRoot(context).SetContinuousState(state[i])
        return
    plant = diagram.GetSubsystemByName("plant")
    plant.set_swarm_state(plant.GetMyMutableContextFromRoot(context), state)


def diagnostics(diagram, context):
    """Counters kept by the systems: rotor saturation, planner requests, rejected inputs."""
    controller = diagram.GetSubsystemByName("controller")
    planner = diagram.GetSubsystemByName("formation_planner")
    planner_context = planner.GetMyContextFromRoot(context)
    status = planner.GetOutputPort("planner_status").Eval(planner_context)
    monitor = diagram.GetSubsystemByName("clearance")
    counts = monitor.GetOutputPort("collision_counts").Eval(monitor.GetMyContextFromRoot(context))
    out = {
        "monitor_collisions": int(counts[2] + counts[3]),
        "rotor_saturation_steps": controller.saturation_count(controller.GetMyContextFromRoot(context)),
        "formation_requests_accepted": int(status[0]),
        "formation_requests_ignored": int(status[1]),
        "formation_requests_failed": [vars(f) for f in planner.failed_requests(planner_context)],
    }
    if diagram.HasSubsystemNamed("joystick_filter"):
        joystick = diagram.GetSubsystemByName("joystick_filter")
        out["rejected_operator_samples"] = joystick.rejection_counts(joystick.GetMyContextFromRoot(context))
    return out
