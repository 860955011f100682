"""The obstacles and the flight volume in Drake's SceneGraph.

Every shape of a World is registered as anchored geometry with the proximity role (its true
shape; a half-space as Drake's ``HalfSpace``, a vertically infinite shape as a tall stand-in), so
``QueryObject.ComputeSignedDistanceToPoint`` answers for it, and with the illustration role
(Meshcat cannot draw a half-space: the ground and the ceiling are drawn as thin slabs over the
scene, a fence as a panel along each edge), so the view draws what SceneGraph holds. """

import logging

import numpy as np
from pydrake.geometry import (
    Box,
    GeometryFrame,
    GeometryInstance,
    MakePhongIllustrationProperties,
    ProximityProperties,
    Role,
)
from pydrake.math import RigidTransform, RotationMatrix

from drake_vrb.geometry.flight_volume import circle_polygon, zone_shape
from drake_vrb.geometry.shapes import drake_shape
from drake_vrb.geometry.world import CEILING, FENCE, GROUND, OBSTACLE

COLORS = {OBSTACLE: (0.55, 0.55, 0.6, 0.6), GROUND: (0.55, 0.65, 0.5, 0.25), CEILING: (0.55, 0.65, 0.9, 0.1),
          FENCE: (0.9, 0.35, 0.2, 0.15)}
MOVING_COLOR = (0.85, 0.5, 0.15, 0.75)
SLAB = 0.02   # m, thickness of the drawn ground, ceiling and fence panels


class _NoDeformableHalfSpaceWarning(logging.Filter):
    """Drops Drake's warning that rigid half-spaces have no deformable contact (logged when a
    context's proximity engine takes them in): this project queries points, never contact."""

    def filter(self, record):
        return "half spaces are not currently supported for deformable contact" not in record.getMessage()


logging.getLogger("drake").addFilter(_NoDeformableHalfSpaceWarning())


def _proximity(scene_graph, source, geometry):
    scene_graph.AssignRole(source, geometry, ProximityProperties())


def register_world(scene_graph, world, height=20.0, extent=((0.0, 0.0), 50.0)):
    """Register ``world`` (a World) in ``scene_graph`` as the source ``"obstacles"``; vertical
    kinds ``height`` m tall, the ground and ceiling drawn as slabs of half-width ``extent[1]``
    round ``extent[0]`` (world xy, m). Returns the source id."""
    source = scene_graph.RegisterSource("obstacles")
    still = world.obstacle_shapes + list(world.boundaries)      # (the movers get frames of their own)
    for k, (spec, group) in enumerate(zip(still, world.groups)):
        shape, pose = drake_shape(spec, height)
        geometry = scene_graph.RegisterAnchoredGeometry(source, GeometryInstance(pose, shape, f"{k} {spec.name}"))
        _proximity(scene_graph, source, geometry)
        if spec.kind != "half_space":
            scene_graph.AssignRole(source, geometry, MakePhongIllustrationProperties(COLORS[group]))
    centre, half = extent
    volume = world.volume
    for name, z, group in (("ground", None if volume is None or not volume.ground else volume.ground_height, GROUND),
                           ("ceiling", (volume.ceiling or None) if volume is not None else None, CEILING)):
        if z is not None:
            _drawing(scene_graph, source, f"{name} drawn", Box(2 * half, 2 * half, SLAB),
                     RigidTransform([centre[0], centre[1], z - 0.5 * SLAB if group == GROUND else z + 0.5 * SLAB]),
                     COLORS[group])
    if volume is not None:
        kind, value = zone_shape(volume.inclusion, "flight_volume.inclusion", optional=True)
        if kind is not None:
            polygon = circle_polygon(*value) if kind == "circle" else value
            bottom = volume.ground_height if volume.ground else 0.0
            top = volume.ceiling or bottom + height
            for e, (a, b) in enumerate(zip(polygon, np.roll(polygon, -1, axis=0))):
                edge = b - a
                yaw = float(np.arctan2(edge[1], edge[0]))
                middle = 0.5 * (a + b)
                pose = RigidTransform(RotationMatrix.MakeZRotation(yaw), [middle[0], middle[1], 0.5 * (top + bottom)])
                _drawing(scene_graph, source, f"fence edge {e} drawn", Box(float(np.hypot(*edge)), SLAB, top - bottom),
                         pose, COLORS[FENCE])
    return source


def register_moving(scene_graph, source, world):
    """A frame per mover of ``world`` (source ``source``), holding its shape with both roles;
    returns the frame ids, in ``obstacle_motion``'s order."""
    frames = []
    for k, spec in enumerate(mover.spec for mover in world.movers):
        frame = scene_graph.RegisterFrame(source, GeometryFrame(f"moving {k} {spec.name}"))
        shape, pose = drake_shape(spec)
        geometry = scene_graph.RegisterGeometry(source, frame, GeometryInstance(pose, shape, f"moving {k} {spec.name}"))
        _proximity(scene_graph, source, geometry)
        scene_graph.AssignRole(source, geometry, MakePhongIllustrationProperties(MOVING_COLOR))
        frames.append(frame)
    return frames


def _drawing(scene_graph, source, name, shape, pose, rgba):
    geometry = scene_graph.RegisterAnchoredGeometry(source, GeometryInstance(pose, shape, name))
    scene_graph.AssignRole(source, geometry, MakePhongIllustrationProperties(rgba))


def illustrated(inspector):
    """``[(name, shape, X_FG, frame id, rgba)]`` of every geometry with the illustration role."""
    out = []
    for geometry in inspector.GetAllGeometryIds(Role.kIllustration):
        properties = inspector.GetIllustrationProperties(geometry)
        rgba = properties.GetProperty("phong", "diffuse")
        out.append((inspector.GetName(geometry), inspector.GetShape(geometry), inspector.GetPoseInFrame(geometry),
                    inspector.GetFrameId(geometry), rgba))
    return out
