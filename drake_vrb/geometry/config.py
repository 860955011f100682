"""Obstacles as a scenario names them (the ``obstacles`` key), resolved into ShapeSpecs.

``{center: [x, y], radius: r}`` is the paper's vertically infinite cylinder, as always. Any of
Drake's shapes is named by ``shape`` with its sizes, at a pose ``position`` [x, y, z] (world,
m) and ``rpy`` [roll, pitch, yaw] (rad, ZYX; default level):

=================  ===========================================================================
``shape``          keys
=================  ===========================================================================
vertical_cylinder  ``center`` [x, y], ``radius`` (the default shape)
sphere             ``position``, ``radius``
box                ``position``, ``size`` [x, y, z] side lengths, ``rpy``
capsule, cylinder  ``position`` (the centre), ``radius``, ``length`` (of the cylindrical part),
                   ``axis`` [x, y, z] or ``rpy`` (default: vertical)
ellipsoid          ``position``, ``size`` [a, b, c] semi-axes, ``rpy``
half_space         ``position`` (a point on the plane), ``normal`` (outward, into free space)
convex             ``position``, ``rpy``, and ``points`` [[x, y, z], ...] or ``mesh`` (an OBJ
                   file, relative to the scenario file) with ``scale``: the convex hull, as
                   Drake's ``Convex`` takes it
prism              ``position`` [x, y] or [x, y, 0], ``points`` [[x, y], ...]: a convex
                   polygon extruded infinitely up and down (a fence post of any section)
=================  ===========================================================================

A non-convex obstacle is several convex ones (a gate: two posts and a beam); a mesh stands for
its convex hull. Any shape but a half-space may move: ``motion`` (:mod:`drake_vrb.geometry.movers`)
gives scripted keyframes of its frame or a live feed, and the declared bounds ``max_speed`` and
``max_acceleration``; ``position`` is then optional (the first keyframe's) and ``rpy`` / ``axis``
orient the shape in the moving frame.
"""

import dataclasses
import pathlib

import numpy as np
from pydrake.geometry import Convex

from drake_vrb.geometry.flight_volume import is_convex, self_intersects, signed_area
from drake_vrb.geometry.movers import LIVE_MESSAGES, Mover, ObstacleMotion, keyframe_trajectory, peak_speed
from drake_vrb.geometry.shapes import KINDS, ShapeSpec, bounding_radius, rotation_to
from drake_vrb.math.checks import check_coordinates
from drake_vrb.math.rotations import rotation_from_rpy

# The keys each shape takes (beyond shape and name).
KEYS = {"vertical_cylinder": {"center", "radius"}, "sphere": {"position", "radius"},
        "box": {"position", "size", "rpy"}, "capsule": {"position", "radius", "length", "axis", "rpy"},
        "cylinder": {"position", "radius", "length", "axis", "rpy"}, "ellipsoid": {"position", "size", "rpy"},
        "half_space": {"position", "normal"}, "convex": {"position", "rpy", "points", "mesh", "scale"},
        "prism": {"position", "points"}}
REQUIRED = {"vertical_cylinder": {"center", "radius"}, "sphere": {"position", "radius"},
            "box": {"position", "size"}, "capsule": {"position", "radius", "length"},
            "cylinder": {"position", "radius", "length"}, "ellipsoid": {"position", "size"},
            "half_space": {"position", "normal"}, "convex": {"position"}, "prism": {"points"}}


@dataclasses.dataclass
class Obstacle:
    """One obstacle (module docstring): ``shape`` (default ``vertical_cylinder``) and the keys of
    that shape; ``name`` for messages and the view. Unset keys keep their empty defaults."""

    shape: str = "vertical_cylinder"
    name: str = ""
    center: list[float] = dataclasses.field(default_factory=list)
    radius: float = 0.0
    position: list[float] = dataclasses.field(default_factory=list)
    rpy: list[float] = dataclasses.field(default_factory=list)
    axis: list[float] = dataclasses.field(default_factory=list)
    normal: list[float] = dataclasses.field(default_factory=list)
    size: list[float] = dataclasses.field(default_factory=list)
    length: float = 0.0
    points: list[list[float]] = dataclasses.field(default_factory=list)
    mesh: str = ""
    scale: float = 1.0
    motion: ObstacleMotion = dataclasses.field(default_factory=ObstacleMotion)

    def given(self):
        """The keys set away from their empty defaults (besides shape, name and motion)."""
        defaults = Obstacle()
        return {f.name for f in dataclasses.fields(self)
                if f.name not in ("shape", "name", "motion") and getattr(self, f.name) != getattr(defaults, f.name)}


def _vector(value, length, where, positive=False):
    array = np.asarray(value, float)
    if array.shape != (length,):
        raise ValueError(f"{where}: expected {length} numbers, got {value}")
    check_coordinates(array, where)
    if positive and not np.all(array > 0):
        raise ValueError(f"{where}: expected positive numbers, got {value}")
    return array


def _rotation(obstacle, where):
    if obstacle.axis:
        axis = _vector(obstacle.axis, 3, f"{where}.axis")
        if np.linalg.norm(axis) < 1e-9:
            raise ValueError(f"{where}.axis: expected a nonzero direction, got {obstacle.axis}")
        return rotation_to(axis)
    if obstacle.rpy:
        return rotation_from_rpy(_vector(obstacle.rpy, 3, f"{where}.rpy")[None])[0]
    return np.eye(3)


def obstacle_spec(obstacle, where, base_dir="."):
    """The ShapeSpec of one :class:`Obstacle`; ValueError naming ``where`` (e.g.
    ``scenario.yaml: obstacles[2]``), the key and what was expected."""
    kind = obstacle.shape
    if kind not in KINDS:
        raise ValueError(f"{where}.shape: expected one of {list(KINDS)}, got {kind!r}")
    given = obstacle.given()
    extra = sorted(given - KEYS[kind])
    if extra:
        raise ValueError(f"{where}: a {kind} takes {sorted(KEYS[kind])}, not {extra}")
    moving = obstacle.motion.given
    missing = sorted(REQUIRED[kind] - given - ({"position", "center"} if moving else set()))
    if kind == "convex" and not (given & {"points", "mesh"}):
        missing.append("points or mesh")
    if missing:
        raise ValueError(f"{where}: a {kind} needs {missing}")
    if {"axis", "rpy"} <= given:
        raise ValueError(f"{where}: give axis or rpy, not both")
    name = obstacle.name or f"{kind} {where.rsplit('[', 1)[-1].rstrip(']')}"
    size = np.zeros(3)
    if "radius" in REQUIRED.get(kind, ()) and not obstacle.radius > 0:
        raise ValueError(f"{where}.radius: expected a positive number, got {obstacle.radius}")
    size[0] = obstacle.radius
    if kind == "vertical_cylinder":
        centre = _vector(obstacle.center, 2, f"{where}.center") if obstacle.center else np.zeros(2)
        return ShapeSpec(kind, np.array([*centre, 0.0]), np.eye(3), size, name=name)
    if kind in ("capsule", "cylinder"):
        if not obstacle.length > 0:
            raise ValueError(f"{where}.length: expected a positive number, got {obstacle.length}")
        size[1] = obstacle.length
    if kind in ("box", "ellipsoid"):
        size = _vector(obstacle.size, 3, f"{where}.size", positive=True)
    if kind == "prism":
        position = np.zeros(3)
        if obstacle.position:
            xy = np.asarray(obstacle.position, float)
            if xy.shape not in ((2,), (3,)) or (xy.shape == (3,) and xy[2] != 0):
                raise ValueError(f"{where}.position: a prism takes [x, y] (it is infinitely tall), got "
                                 f"{obstacle.position}")
            position[:2] = _vector(xy[:2], 2, f"{where}.position")
        polygon = np.asarray(obstacle.points, float)
        if polygon.ndim != 2 or polygon.shape[1] != 2 or len(polygon) < 3:
            raise ValueError(f"{where}.points: a prism needs at least 3 points [x, y], got {obstacle.points}")
        check_coordinates(polygon, f"{where}.points")
        if abs(signed_area(polygon)) < 1e-9 or self_intersects(polygon):
            raise ValueError(f"{where}.points: expected a simple polygon that encloses an area")
        polygon = polygon if signed_area(polygon) > 0 else polygon[::-1].copy()
        if not is_convex(polygon):
            raise ValueError(f"{where}.points: a prism must be convex (split a concave one into several)")
        return ShapeSpec(kind, position, np.eye(3), size, polygon, name=name)
    position = _vector(obstacle.position, 3, f"{where}.position") if obstacle.position else np.zeros(3)
    if kind == "half_space":
        normal = _vector(obstacle.normal, 3, f"{where}.normal")
        if np.linalg.norm(normal) < 1e-9:
            raise ValueError(f"{where}.normal: expected a nonzero direction, got {obstacle.normal}")
        return ShapeSpec(kind, position, rotation_to(normal), size, name=name)
    points = None
    if kind == "convex":
        if {"points", "mesh"} <= given:
            raise ValueError(f"{where}: give points or mesh, not both")
        if obstacle.mesh:
            path = pathlib.Path(base_dir) / obstacle.mesh
            if not path.is_file():
                raise ValueError(f"{where}.mesh: no such file {path}")
            if not obstacle.scale > 0:
                raise ValueError(f"{where}.scale: expected a positive number, got {obstacle.scale}")
            try:
                hull = Convex(path, obstacle.scale).GetConvexHull()
            except RuntimeError as error:
                raise ValueError(f"{where}.mesh: {path}: {error}") from None
            points = np.array([hull.vertex(i) for i in range(hull.num_vertices())], float)
        else:
            points = np.asarray(obstacle.points, float)
            if points.ndim != 2 or points.shape[1] != 3:
                raise ValueError(f"{where}.points: expected points [x, y, z], got {obstacle.points}")
            check_coordinates(points, f"{where}.points")
        if len(points) < 4 or np.linalg.matrix_rank(points - points.mean(axis=0), tol=1e-6) < 3:
            raise ValueError(f"{where}.points: expected points that span a volume (at least 4, not coplanar)")
    return ShapeSpec(kind, position, _rotation(obstacle, where), size, points, name=name)


def mover(obstacle, spec, where, notes):
    """The :class:`~drake_vrb.geometry.movers.Mover` of an obstacle with a ``motion`` (spec: its
    ShapeSpec, placed in the moving frame), or None; a scripted path faster than its declared
    bound is noted in ``notes`` (and counted as it flies). ValueError naming ``where``."""
    motion = obstacle.motion
    if not motion.given:
        if motion.max_speed or motion.max_acceleration:
            raise ValueError(f"{where}.motion: expected keyframes or a live feed with the bounds")
        return None
    where = f"{where}.motion"
    if spec.kind == "half_space":
        raise ValueError(f"{where}: a half_space cannot move")
    if motion.keyframes and motion.live.endpoint:
        raise ValueError(f"{where}: give keyframes or live, not both")
    if not (motion.max_speed > 0 and motion.max_acceleration > 0):
        raise ValueError(f"{where}: a moving obstacle needs positive max_speed (m/s) and max_acceleration (m/s^2), "
                         f"the bounds the safety layer rests on; got {motion.max_speed} and {motion.max_acceleration}")
    local = dataclasses.replace(spec, p_WO=np.zeros(3))
    if motion.live.endpoint:
        live = motion.live
        if live.message not in LIVE_MESSAGES:
            raise ValueError(f"{where}.live.message: expected one of {list(LIVE_MESSAGES)}, got {live.message!r}")
        if not 0 < live.system_id < 256:
            raise ValueError(f"{where}.live.system_id: expected the sender's system id (1-255), got {live.system_id}")
        if live.message != "LOCAL_POSITION_NED" and len(live.origin) != 3:
            raise ValueError(f"{where}.live.origin: {live.message} is geodetic: expected [lat, lon, alt] of the "
                             f"world origin, got {live.origin}")
        if not live.timeout > 0:
            raise ValueError(f"{where}.live.timeout: expected a positive number of seconds, got {live.timeout}")
        return Mover(local, motion)
    trajectory = keyframe_trajectory(motion.keyframes, where)
    result = Mover(local, motion, trajectory)
    peak = peak_speed(result, bounding_radius(local))
    if peak > motion.max_speed * 1.001:
        notes.append(f"{where}: its keyframes move it at up to {peak:.3g} m/s, above its max_speed "
                     f"{motion.max_speed:g} m/s: the safety layer's guarantee does not cover it there (counted)")
    return result
