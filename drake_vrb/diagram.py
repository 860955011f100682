"""The swarm diagram: operator input to N quadrotor plants, one Drake Diagram.

::

    operator ─> joystick_filter ─> vrb_source ───────────────┐ vrb_jet
    (scripted or live)               ^ (or keyframes)         v
       └─ formation_request ─> formation_planner ─> vector_fields ─> composer ─> safety ─> controller ─> plant
                                 slot_targets    local_reference    nominal │  flat_reference  rotor_thrusts │
                                                     speed_scale <──────────┘                 state <────────┘
    plant.state ─> clearance, visualizer (Meshcat)

With an environment other than ``ideal`` (``scenario.environment``) the plant steps the true
quads' model, and ``environment.wiring.add_environment`` adds the wind, the downwash and the
sensor between the plant and the controller: the controller reads ``estimated_state``, every
monitor the true ``state``.

Every box is one LeafSystem for the whole swarm. ``build_swarm_diagram`` names the subsystems
as above and exports the output ports of :data:`EXPORTED_OUTPUTS`, so users can add their own
systems, log any port, or linearize a sub-diagram.
"""

import dataclasses

import numpy as np
from pydrake.geometry import SceneGraph
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import Multiplexer

from drake_vrb.environment.config import plant_model
from drake_vrb.environment.wiring import add_environment, initialize_environment
from drake_vrb.faults.detection import FaultDetector
from drake_vrb.faults.injection import REFERENCE_KINDS, ReferenceFaults, RotorFaults
from drake_vrb.fields.field_system import VectorFieldSystem
from drake_vrb.formations.planner import FormationPlanner
from drake_vrb.geometry.movers import MovingObstacles
from drake_vrb.geometry.scene import register_moving, register_world
from drake_vrb.geometry.shapes import bounding_radius
from drake_vrb.mavlink.obstacle_feed import MavlinkObstacleFeed
from drake_vrb.monitoring.clearance import ClearanceMonitor
from drake_vrb.monitoring.visualizer import SwarmVisualizer
from drake_vrb.operator_input.scripted import ScriptedOperator
from drake_vrb.operator_input.stick_filter import JoystickFilter
from drake_vrb.quadrotor.controller import FlatnessController, connect_drake_plants
from drake_vrb.quadrotor.flatness import flat_to_state_and_input
from drake_vrb.quadrotor.plant import SwarmQuadrotorPlant
from drake_vrb.safety.filter import STATUS, SafetyFilter
from drake_vrb.scenario import PlantKind
from drake_vrb.vrb.kinematics import VrbComposer, flat_outputs, vrb_jet
from drake_vrb.vrb.sources import VrbKeyframeSource, VrbTeleopSource

# Exported output port -> (subsystem, its port).
EXPORTED_OUTPUTS = {
    "operator_command": ("operator", "operator_command"),
    "formation_request": ("operator", "formation_request"),
    "state": ("plant", "state"),
    "estimated_state": ("plant", "state"),
    "nominal_reference": ("composer", "flat_reference"),
    "flat_reference": ("safety", "flat_reference"),
    "safety_status": ("safety", "safety_status"),
    "vrb_jet": ("vrb_source", "vrb_jet"),
    "local_reference": ("vector_fields", "local_reference"),
    "slot_targets": ("formation_planner", "slot_targets"),
    "formation_index": ("formation_planner", "formation_index"),
    "slot_assignment": ("formation_planner", "slot_assignment"),
    "rotor_thrusts": ("controller", "rotor_thrusts"),
    "clearance": ("clearance", "clearance"),
    "collision_counts": ("clearance", "collision_counts"),
    "geometry_query": ("scene_graph", "query"),
}


def camera_pose(scenario):
    """``(camera_in_world, target_in_world)`` that frames the scene: the initial formation and
    every obstacle's centre, seen from behind the start heading and above (live and in the
    replay)."""
    start, euler = scenario.initial_vrb_pose()
    formation = scenario.library[scenario.config.initial_formation].positions
    centres = np.array([spec.p_WO[:2] for spec in scenario.world.obstacle_shapes]).reshape(-1, 2)
    points = np.concatenate([start + formation, np.c_[centres, np.full(len(centres), start[2])]])
    lo, hi = points.min(axis=0), points.max(axis=0)
    target = 0.5 * (lo + hi)
    extent = max(float(np.max(hi - lo)), 4.0)
    yaw = euler[2]
    back = -np.array([np.cos(yaw), np.sin(yaw), 0.0])
    side = np.array([-np.sin(yaw), np.cos(yaw), 0.0])
    return target + extent * (0.35 * back - 0.4 * side + np.array([0, 0, 0.45])), target


def scene_extent(scenario):
    """``(centre (2,), half-width)`` (world xy, m) of the scene: the camera's framing, at least
    20 m across (the drawn ground and ceiling)."""
    _, target = camera_pose(scenario)
    start, _ = scenario.initial_vrb_pose()
    formation = scenario.library[scenario.config.initial_formation].positions
    reach = max(10.0, 2.0 * float(np.linalg.norm(target[:2] - start[:2])) + float(np.abs(formation).max()) + 10.0)
    return target[:2], reach


def add_moving_obstacles(builder, scene_graph, source, world, period):
    """The ``moving_obstacles`` subsystem (``geometry.movers.MovingObstacles``) posing the
    world's movers in SceneGraph (a live one's feed opened here), or ``(None, [])`` without
    movers; returns it and the movers' frame ids."""
    if not world.movers:
        return None, []
    frames = register_moving(scene_graph, source, world)
    movers = [mover if mover.trajectory is not None else dataclasses.replace(
        mover, feed=MavlinkObstacleFeed(mover.motion.live, mover.spec.name)) for mover in world.movers]
    system = builder.AddNamedSystem("moving_obstacles", MovingObstacles(
        movers, period, [bounding_radius(mover.spec) for mover in movers], frames))
    builder.Connect(system.get_geometry_pose_output_port(), scene_graph.get_source_pose_port(source))
    return system, frames


class MovingOutputs:
    """The ``obstacle_motion`` and ``obstacle_status`` of every moving row of the World's table
    (the movers, then the failed quads' keep-outs), one output port each."""

    def __init__(self, motion, status):
        self.motion, self.status = motion, status

    @classmethod
    def combine(cls, builder, movers, detector):
        """The movers' and the fault detector's outputs, stacked by Multiplexers when there are
        both (or None when there is neither)."""
        ports = [(movers.get_obstacle_motion_output_port(), movers.get_obstacle_status_output_port())
                 if movers is not None else None,
                 (detector.get_keep_out_motion_output_port(), detector.get_keep_out_status_output_port())
                 if detector is not None else None]
        ports = [p for p in ports if p is not None]
        if not ports:
            return None
        if len(ports) == 1:
            return cls(*ports[0])
        stacked = []
        for k, name in enumerate(("moving_motion", "moving_status")):
            mux = builder.AddNamedSystem(name, Multiplexer([p[k].size() for p in ports]))
            for i, p in enumerate(ports):
                builder.Connect(p[k], mux.get_input_port(i))
            stacked.append(mux.get_output_port(0))
        return cls(*stacked)


def connect_moving(builder, moving, system):
    """Connect the moving rows' ``obstacle_motion`` and ``obstacle_status`` to ``system``."""
    if moving is not None:
        builder.Connect(moving.motion, system.get_obstacle_motion_input_port())
        builder.Connect(moving.status, system.get_obstacle_status_input_port())


def build_swarm_diagram(scenario, meshcat=None, operator_source=None, plant_override=None):
    """The swarm diagram of ``scenario`` (a ``LoadedScenario`` from ``load_scenario``).

    Args:
        scenario: from ``drake_vrb.scenario.load_scenario``.
        meshcat: a pydrake Meshcat to draw into (adds the ``visualizer`` subsystem), or None.
        operator_source: an ``OperatorSource`` (outputs ``operator_command`` (4) and
            ``formation_request`` (2)) that replaces the scenario's scripted operator (live
            teleoperation); ignored for a keyframed VRB except for formation requests.
        plant_override: a system with a ``flat_reference`` input (20N) and a ``state`` output
            (12N) that replaces the controller and the plant (e.g. ``MavlinkSwarm``: real
            vehicles, each with its own onboard controller); it is added as ``plant`` and sets
            its own initial state, and ``rotor_thrusts`` is not exported.
    Returns:
        The Diagram, with the named subsystems and exported output ports listed in the module
        docstring. Set the initial conditions with ``initialize_context``.
    """
    config = scenario.config
    n = scenario.num_quads
    params = scenario.params
    obstacles = scenario.obstacles
    world = scenario.world
    library = scenario.library
    planning = config.rates.planning
    builder = DiagramBuilder()

    operator = operator_source or ScriptedOperator(config.operator, library.names)
    builder.AddNamedSystem("operator", operator)
    if config.operator.keyframes:
        frames = config.operator.keyframes
        vrb_source = VrbKeyframeSource([k.time for k in frames], [k.position for k in frames],
                                       [k.euler for k in frames])
        builder.AddNamedSystem("vrb_source", vrb_source)
    else:
        joystick = builder.AddNamedSystem("joystick_filter", JoystickFilter(
            planning, config.joystick.time_constant, initial_yaw=config.initial_vrb.yaw))
        vrb_source = builder.AddNamedSystem("vrb_source", VrbTeleopSource(
            planning, config.vrb_dynamics, obstacles, config.initial_vrb.position,
            config.initial_vrb.yaw, shapes=world.push_table, half_spaces=world.half_spaces(),
            slots=np.concatenate([formation.positions for formation in library]),
            standoff=config.fields.boundary_cutoff))
        builder.Connect(operator.get_operator_command_output_port(),
                        joystick.get_operator_command_input_port())
        builder.Connect(joystick.get_filtered_command_output_port(),
                        vrb_source.get_filtered_command_input_port())

    planner = builder.AddNamedSystem("formation_planner", FormationPlanner(
        library, config.initial_formation, scenario.transformation_duration, planning))
    scene_graph = builder.AddNamedSystem("scene_graph", SceneGraph())
    source = register_world(scene_graph, world, height=2.0 * scenario.initial_vrb_pose()[0][2] + 2.0,
                            extent=scene_extent(scenario))
    movers, moving_frames = add_moving_obstacles(builder, scene_graph, source, world, planning)
    detection = scenario.fault_detection or config.fault_detection
    detector = builder.AddNamedSystem("fault_detector", FaultDetector(
        n, detection, len(world.keep_outs), planning)) if world.keep_outs else None
    moving = MovingOutputs.combine(builder, movers, detector)
    horizon = scenario.safety_constants().mover_horizon
    fields = builder.AddNamedSystem("vector_fields", VectorFieldSystem(n, world, config.fields, planning, horizon))
    connect_moving(builder, moving, fields)
    composer = builder.AddNamedSystem("composer", VrbComposer(n))
    vrb_port = vrb_source.get_vrb_jet_output_port()
    builder.Connect(operator.get_formation_request_output_port(),
                    planner.get_formation_request_input_port())
    builder.Connect(planner.get_slot_targets_output_port(), fields.get_slot_targets_input_port())
    builder.Connect(vrb_port, fields.get_vrb_jet_input_port())
    builder.Connect(vrb_port, composer.get_vrb_jet_input_port())
    builder.Connect(fields.get_local_reference_output_port(), composer.get_local_reference_input_port())

    period = config.rates.controller
    reference_port = composer.get_flat_reference_output_port()
    exports = dict(EXPORTED_OUTPUTS)
    if config.safety.enabled:
        safety = builder.AddNamedSystem("safety", SafetyFilter(n, scenario.safety_constants(), world))
        builder.Connect(reference_port, safety.get_nominal_reference_input_port())
        connect_moving(builder, moving, safety)
        reference_port = safety.get_flat_reference_output_port()
        if detector is not None:
            builder.Connect(detector.get_cooperative_output_port(), safety.get_cooperative_input_port())
        if not config.operator.keyframes:  # a keyframed VRB keeps its schedule
            builder.Connect(safety.get_speed_scale_output_port(), vrb_source.get_speed_scale_input_port())
    else:
        exports["flat_reference"] = exports["nominal_reference"]
        del exports["safety_status"]
    commanded_port = reference_port
    if any(f.kind in REFERENCE_KINDS for f in config.faults):
        reference_faults = builder.AddNamedSystem("reference_faults", ReferenceFaults(n, config.faults, planning))
        builder.Connect(reference_port, reference_faults.get_flat_reference_input_port())
        reference_port = reference_faults.get_flat_reference_output_port()
    if plant_override is not None:
        plant = builder.AddNamedSystem("plant", plant_override)
        builder.Connect(reference_port, plant.GetInputPort("flat_reference"))
        state_port = estimate_port = plant.GetOutputPort("state")
        del exports["rotor_thrusts"]
    else:
        if scenario.plant is PlantKind.SWARM_RK4:
            # The plant's RK4 update reads the controller's output at the step time, so the
            # controller is evaluated once per step with no extra delay (a discrete controller at
            # the same period would apply each command one step late). Saturation is sampled at
            # the same instants from the cached command.
            controller = FlatnessController(n, params, config.controller, saturation_sample_period=period)
            model = None if scenario.ideal else plant_model(scenario.environment, params, n)
            plant = SwarmQuadrotorPlant(n, params, time_step=period, model=model)
        else:
            controller = FlatnessController(n, params, config.controller, period=period)
            plant = SwarmQuadrotorPlant(n, params) if scenario.plant is PlantKind.SWARM else None
        builder.AddNamedSystem("controller", controller)
        builder.Connect(reference_port, controller.get_flat_reference_input_port())
        if plant is None:
            state_port, _ = connect_drake_plants(builder, controller, n, params)
            estimate_port = state_port
            # The Multiplexer that stacks the Drake plants' states stands in for the swarm plant.
            state_port.get_system().set_name("plant")
            exports["state"] = exports["estimated_state"] = ("plant", state_port.get_name())
        else:
            builder.AddNamedSystem("plant", plant)
            thrust_port = controller.get_rotor_thrusts_output_port()
            if any(f.kind == "motor_loss" for f in config.faults):
                ground = world.volume.ground_height if world.volume is not None and world.volume.ground else -np.inf
                rotor_faults = builder.AddNamedSystem("rotor_faults", RotorFaults(n, config.faults, params.radius,
                                                                                  ground))
                builder.Connect(thrust_port, rotor_faults.get_rotor_thrusts_input_port())
                builder.Connect(plant.get_state_output_port(), rotor_faults.get_state_input_port())
                builder.Connect(rotor_faults.get_held_output_port(), plant.get_held_input_port())
                thrust_port = rotor_faults.get_rotor_thrusts_output_port()
            builder.Connect(thrust_port, plant.get_rotor_thrusts_input_port())
            state_port = estimate_port = plant.get_state_output_port()
            if not scenario.ideal:
                estimate_port = add_environment(builder, scenario.environment, n, params, period, plant, state_port,
                                                thrust_port)
                if estimate_port is not state_port:
                    exports["estimated_state"] = ("sensor", "estimated_state")
            builder.Connect(estimate_port, controller.get_state_input_port())

    if detector is not None:
        builder.Connect(estimate_port, detector.get_state_input_port())      # (what the swarm can see)
        builder.Connect(commanded_port, detector.get_flat_reference_input_port())
        if plant_override is not None and plant_override.HasOutputPort("vehicle_status"):   # a lost link
            builder.Connect(plant_override.GetOutputPort("vehicle_status"), detector.get_vehicle_status_input_port())
        exports["cooperative"] = ("fault_detector", "cooperative")
        exports["fault_detections"] = ("fault_detector", "detections")
    clearance = builder.AddNamedSystem("clearance", ClearanceMonitor(
        n, world, params.radius, period=scenario.monitor_period))
    builder.Connect(state_port, clearance.get_state_input_port())
    connect_moving(builder, moving, clearance)
    if meshcat is not None:
        # Cylinders drawn well above the start altitude (they are infinitely tall in the model).
        height = 2.0 * scenario.initial_vrb_pose()[0][2] + 2.0
        visualizer = builder.AddNamedSystem("visualizer", SwarmVisualizer(
            meshcat, n, params, world, config=config.visualization, library=library,
            transformation_duration=scenario.transformation_duration or library.transformation_duration,
            vrb_dynamics=None if config.operator.keyframes else config.vrb_dynamics,
            camera=camera_pose(scenario), obstacle_height=height, scene_graph=scene_graph,
            moving_frames=moving_frames))
        if movers is not None:
            builder.Connect(movers.get_obstacle_motion_output_port(), visualizer.get_obstacle_motion_input_port())
        builder.Connect(state_port, visualizer.get_state_input_port())
        builder.Connect(vrb_port, visualizer.get_vrb_jet_input_port())
        builder.Connect(planner.get_formation_index_output_port(), visualizer.get_formation_index_input_port())
        builder.Connect(planner.get_slot_assignment_output_port(), visualizer.get_slot_assignment_input_port())
        builder.Connect(operator.get_formation_request_output_port(),
                        visualizer.get_formation_request_input_port())
        if not config.operator.keyframes:
            builder.Connect(joystick.get_filtered_command_output_port(),
                            visualizer.get_filtered_command_input_port())
        if hasattr(operator, "get_input_status_output_port"):  # a live source
            builder.Connect(operator.get_input_status_output_port(), visualizer.get_input_status_input_port())

    if moving is not None:
        exports["obstacle_motion"] = (moving.motion.get_system().get_name(), moving.motion.get_name())
        exports["obstacle_status"] = (moving.status.get_system().get_name(), moving.status.get_name())
    for name, (system_name, port_name) in exports.items():
        system = next(s for s in builder.GetSystems() if s.get_name() == system_name)
        builder.ExportOutput(system.GetOutputPort(port_name), name)
    diagram = builder.Build()
    diagram.set_name("swarm")
    return diagram


def initial_plant_state(scenario):
    """``(N, 12)``: every quad at its slot of the initial formation, at rest, on the flatness
    trajectory of the VRB at t = 0 (so the controller starts with zero error)."""
    vrb = vrb_jet(*scenario.initial_vrb_pose())
    local = scenario.library[scenario.config.initial_formation].rest_jets()
    state, _ = flat_to_state_and_input(flat_outputs(vrb, local), scenario.params)
    return state


def initialize_context(diagram, context, scenario):
    """Put the plant(s) of ``diagram`` (from build_swarm_diagram) in the ROOT ``context`` at the
    initial state (``initial_plant_state``); the controller's held command starts at hover."""
    state = initial_plant_state(scenario)
    if scenario.plant is PlantKind.DRAKE:
        for i in range(scenario.num_quads):
            plant = diagram.GetSubsystemByName(f"drake_quadrotor_{i}")
            plant.GetMyMutableContextFromRoot(context).SetContinuousState(state[i])
        return
    plant = diagram.GetSubsystemByName("plant")
    if isinstance(plant, SwarmQuadrotorPlant):  # a plant_override sets its own state
        plant.set_swarm_state(plant.GetMyMutableContextFromRoot(context), state)
    if not scenario.ideal:
        initialize_environment(diagram, context, state)


def diagnostics(diagram, context):
    """Counters kept by the systems: rotor saturation, planner requests, rejected inputs."""
    planner = diagram.GetSubsystemByName("formation_planner")
    planner_context = planner.GetMyContextFromRoot(context)
    accepted, ignored, _ = planner.get_planner_status_output_port().Eval(planner_context)
    monitor = diagram.GetSubsystemByName("clearance")
    out = {
        "monitor_collisions": monitor.collisions(monitor.GetMyContextFromRoot(context)),
        "monitor_counts": monitor.counts(monitor.GetMyContextFromRoot(context)),
        "formation_requests_accepted": int(accepted),
        "formation_requests_ignored": int(ignored),
        "formation_requests_failed": [vars(f) for f in planner.failed_requests(planner_context)],
        "formation_plans_late": [{"apply_time": t, "waited": w} for t, w in planner.late_plans(planner_context)],
    }
    if diagram.HasSubsystemNamed("controller"):  # not with a plant_override (onboard controllers)
        controller = diagram.GetSubsystemByName("controller")
        controller_context = controller.GetMyContextFromRoot(context)
        out["rotor_saturation_steps"] = controller.saturation_count(controller_context)
        out["weak_thrust_references"] = controller.weak_thrust_count(controller_context)
    plant = diagram.GetSubsystemByName("plant")
    if hasattr(plant, "diagnostics"):  # a plant_override's own counters
        out.update(plant.diagnostics(plant.GetMyContextFromRoot(context)))
    if diagram.HasSubsystemNamed("joystick_filter"):
        joystick = diagram.GetSubsystemByName("joystick_filter")
        out["rejected_operator_samples"] = joystick.rejection_counts(joystick.GetMyContextFromRoot(context))
    if diagram.HasSubsystemNamed("safety"):
        out["safety"] = safety_summary(diagram.GetSubsystemByName("safety"), context)
    return out


def safety_summary(safety, root_context):
    """The safety layer's activity: how often and how long it intervened, the largest
    correction, its constants and the smallest certificates (never negative)."""
    status = safety.get_safety_status_output_port().Eval(safety.GetMyContextFromRoot(root_context))
    c = safety.constants
    ticks = max(status[STATUS["ticks"]], 1.0)
    return {
        "separation": c.separation,
        "margin": c.margin,
        "downwash_ratio": float(1.0 / c.metric[2]),
        "acceleration_box": [c.accel_horizontal, c.accel_up, c.accel_down],
        "intervening_time": float(status[STATUS["intervening_ticks"]] * c.period),
        "intervening_share": float(status[STATUS["intervening_ticks"]] / ticks),
        "slide_quad_ticks": int(status[STATUS["slide_quad_ticks"]]),
        "brake_quad_ticks": int(status[STATUS["brake_quad_ticks"]]),
        "acceleration_brakes": int(status[STATUS["acceleration_brakes"]]),
        "largest_correction": float(status[STATUS["largest_deviation"]]),
        "min_obstacle_certificate": float(status[STATUS["min_obstacle_certificate"]]),
        "min_pair_certificate": float(status[STATUS["min_pair_certificate"]]),
        "violations": int(status[STATUS["violations"]]),
        "mover_lost": int(status[STATUS["mover_lost"]]),
    }


def environment_summary(scenario):
    """The environment of a run for its summary: the preset, the seed, whether it is ideal and,
    if not, every figure (``environment`` of docs/scenarios.md) as flown."""
    env = scenario.environment
    out = {"preset": env.preset, "seed": env.seed, "ideal": scenario.ideal}
    if not scenario.ideal:
        out["figures"] = {name: value for name, value in dataclasses.asdict(env).items()
                          if name not in ("preset", "seed")}
    return out
