"""drake-vrb: fly a quadrotor swarm as one Virtual Rigid Body, built on Drake's systems framework.

The paper: Zhou, Wang, Schwager, "Agile Coordination and Assistive Collision Avoidance for
Quadrotor Swarms Using Virtual Structures".

The subpackages follow the diagram, each importing only from the ones before it
(docs/interfaces.md): ``math`` (jets, rotations, chains, layouts, bounded YAML, the compiled
kernels' switch) -> ``geometry`` (obstacle shapes, the flight volume, moving obstacles, their
distances and SceneGraph) -> ``mavlink`` (endpoints, signing, frames, modes, UDP links,
obstacle feeds) -> ``quadrotor`` (params, plant, flatness, SE(3) control) -> ``environment``
(wind, downwash, the sensed estimate, presets) -> ``vrb`` (Prop. 1/2, V1, VRB sources, minimum
snap) -> ``formations`` (formations, assignment, transformations, library, planner) ->
``fields`` (V0, V2, V3) -> ``safety`` (braking certificates, ``SafetyFilter``) ->
``operator_input`` (stick filter, scripted and live input) -> ``monitoring`` (clearance,
tracking, visualizer, plots, logs) -> ``faults`` (injected faults, their detection, the
keep-outs of failed quads) -> ``vehicles`` (MAVLink vehicles, simulated and real) -> the
modules ``shipped``, ``ranges``, ``feasibility``, ``world_checks``, ``scenario``, ``diagram``,
``simulation`` -> ``analysis`` (the swarm loop linearized) -> ``studies`` (sweeps on Ray) ->
``apps`` (the command line).

The public API is re-exported here; names load on first use, so that ``import drake_vrb``
stays fast (pydrake's imports take about a second).
"""

import importlib

_PUBLIC = {
    "QuadrotorParams": "drake_vrb.quadrotor.params",
    "SwarmQuadrotorPlant": "drake_vrb.quadrotor.plant",
    "ControllerGains": "drake_vrb.quadrotor.se3",
    "FlatnessController": "drake_vrb.quadrotor.controller",
    "VrbComposer": "drake_vrb.vrb.kinematics",
    "VrbTeleopSource": "drake_vrb.vrb.sources",
    "VrbKeyframeSource": "drake_vrb.vrb.sources",
    "MinSnapTrajectory": "drake_vrb.vrb.min_snap",
    "Formation": "drake_vrb.formations.formation",
    "FormationLibrary": "drake_vrb.formations.library",
    "plan_transformation": "drake_vrb.formations.transformation",
    "FormationPlanner": "drake_vrb.formations.planner",
    "VectorFieldSystem": "drake_vrb.fields.field_system",
    "JoystickFilter": "drake_vrb.operator_input.stick_filter",
    "ScriptedOperator": "drake_vrb.operator_input.scripted",
    "ClearanceMonitor": "drake_vrb.monitoring.clearance",
    "SwarmVisualizer": "drake_vrb.monitoring.visualizer",
    "SwarmLogger": "drake_vrb.monitoring.log",
    "Scenario": "drake_vrb.scenario",
    "load_scenario": "drake_vrb.scenario",
    "build_swarm_diagram": "drake_vrb.diagram",
    "initialize_context": "drake_vrb.diagram",
}


def __getattr__(name):
    if name in _PUBLIC:
        return getattr(importlib.import_module(_PUBLIC[name]), name)
    raise AttributeError(f"module 'drake_vrb' has no attribute {name!r}")


def __dir__():
    return sorted(list(globals()) + list(_PUBLIC))


__all__ = sorted(_PUBLIC)
