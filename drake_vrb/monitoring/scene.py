"""Meshcat building blocks of the swarm view: colours, the quadrotor geometry, frame triads,
arrows, the VRB frame, point clouds and rate limits. Pure helpers; the drawing logic is in
:mod:`drake_vrb.monitoring.scene_writer`.

``pydrake.examples.QuadrotorGeometry`` downloads its model on first use (fails offline) and
shares one Meshcat path between instances, so quadrotors are built here from Meshcat
primitives under a path of their own. Frames: world W (z up); VRB frame V; a quad's body
frame is Drake's QuadrotorPlant body frame (+x nose, +y left, +z up, rotors in the "+" layout
on +-x and +-y at ``arm_length``).
"""

import math

import numpy as np
from matplotlib import colormaps
from pydrake.geometry import Box, Cylinder, Rgba, Sphere
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.perception import BaseField, Fields, PointCloud

from drake_vrb.math.layouts import VRB_EULER, VRB_POSITION
from drake_vrb.math.rotations import rotation_from_rpy

LOW_MARGIN_RGB = (1.0, 0.55, 0.0)  # orange: safety margin below visualization.low_margin
NO_MARGIN_RGB = (1.0, 0.0, 0.0)  # red: margin below zero (touching)
HIGHLIGHT_RGBA = (1.0, 0.8, 0.1, 1.0)  # full-geometry quads of the cloud view
EDGE_RGBA = (1.0, 0.0, 1.0, 0.8)  # magenta, as the paper's formation edges
GHOST_RGBA = (0.85, 0.85, 0.85, 0.6)  # slots of the requested formation
VELOCITY_RGBA = (0.0, 0.9, 0.9, 1.0)  # the VRB's velocity
COMMAND_RGBA = (1.0, 0.9, 0.0, 1.0)  # the operator's commanded velocity


def quad_colors(num_quads):
    """``(N, 4)`` RGBA colours, distinct per quad: tab10 for N <= 10, else evenly spaced hues
    of matplotlib's ``hsv`` colormap."""
    if num_quads <= 10:
        return np.array([colormaps["tab10"](i) for i in range(num_quads)])
    return np.array(colormaps["hsv"](np.arange(num_quads) / num_quads))


def cloud_colors(num_quads):
    """``(N, 3)`` RGB of the swarm's point cloud: viridis from purple to green, so that the
    orange and red low-margin marks stand out."""
    return np.array(colormaps["viridis"](np.linspace(0.0, 0.8, num_quads)))[:, :3]


def add_quadrotor_geometry(meshcat, path, arm_length, rgba):
    """Quadrotor made of Meshcat primitives under ``path`` (its body frame), scaled by
    ``arm_length`` (m): body box, four arm boxes along +-x and +-y, four rotor discs at the arm
    tips, and a white nose sphere on +x so the heading is visible. ``rgba`` colours the body
    and arms."""
    L = float(arm_length)
    color = Rgba(*rgba)
    meshcat.SetObject(f"{path}/body", Box(0.55 * L, 0.55 * L, 0.22 * L), color)
    arm = Box(L, 0.09 * L, 0.06 * L)
    rotor = Cylinder(0.42 * L, 0.03 * L)
    rotor_color = Rgba(0.15, 0.15, 0.15, 0.55)
    # "+" layout, rotor k at angle k * 90 deg (Drake QuadrotorPlant: 0 on +x, 1 on +y, ...).
    for k in range(4):
        angle = 0.5 * np.pi * k
        direction = np.array([np.cos(angle), np.sin(angle), 0.0])
        arm_pose = RigidTransform(RollPitchYaw(0.0, 0.0, angle), 0.5 * L * direction)
        meshcat.SetObject(f"{path}/arm{k}", arm, color)
        meshcat.SetTransform(f"{path}/arm{k}", arm_pose)
        meshcat.SetObject(f"{path}/rotor{k}", rotor, rotor_color)
        meshcat.SetTransform(f"{path}/rotor{k}",
                             RigidTransform(L * direction + np.array([0.0, 0.0, 0.08 * L])))
    meshcat.SetObject(f"{path}/nose", Sphere(0.12 * L), Rgba(1.0, 1.0, 1.0, 1.0))
    meshcat.SetTransform(f"{path}/nose", RigidTransform([0.42 * L, 0.0, 0.05 * L]))


def add_low_margin_mark(meshcat, path, arm_length):
    """A flat orange plate under a full-geometry quad at ``path``, hidden; shown while the
    quad's safety margin is low."""
    L = float(arm_length)
    meshcat.SetObject(path, Box(2.6 * L, 2.6 * L, 0.04 * L), Rgba(*LOW_MARGIN_RGB, 0.7))
    meshcat.SetTransform(path, RigidTransform([0.0, 0.0, -0.25 * L]))
    meshcat.SetProperty(path, "visible", False)


def add_triad(meshcat, path, length=0.5, radius=0.01, opacity=1.0):
    """Frame triad under ``path``: x red, y green, z blue thin boxes of ``length`` (m)
    (pydrake 1.51's Meshcat has no SetTriad)."""
    axes = (("x", (1, 0, 0)), ("y", (0, 1, 0)), ("z", (0, 0, 1)))
    for name, axis in axes:
        size = np.full(3, 2.0 * radius)
        size[np.argmax(axis)] = length
        meshcat.SetObject(f"{path}/{name}", Box(*size), Rgba(*axis, opacity))
        meshcat.SetTransform(f"{path}/{name}", RigidTransform(0.5 * length * np.array(axis, float)))


def add_arrow(meshcat, path, rgba):
    """A unit arrow along +x under ``path`` (a shaft and a two-bar head, 1 m long, thickness
    4 % of the length): scale ``path`` uniformly to set its length; hidden until shown."""
    color = Rgba(*rgba)
    width = 0.04
    meshcat.SetObject(f"{path}/shaft", Box(0.85, width, width), color)
    meshcat.SetTransform(f"{path}/shaft", RigidTransform([0.425, 0.0, 0.0]))
    for side, sign in (("left", 1.0), ("right", -1.0)):
        angle = sign * 0.8 * np.pi
        tip = np.array([1.0, 0.0, 0.0])
        direction = np.array([math.cos(angle), math.sin(angle), 0.0])
        meshcat.SetObject(f"{path}/{side}", Box(0.25, width, width), color)
        meshcat.SetTransform(f"{path}/{side}", RigidTransform(RollPitchYaw(0.0, 0.0, angle),
                                                              tip + 0.125 * direction))
    meshcat.SetProperty(path, "visible", False)


def arrow_pose(vector, length_per_unit):
    """``(pose (3, 4) whose x axis points along vector, scale)`` of a unit arrow that draws
    ``vector`` (3,) at ``length_per_unit`` m per unit; scale 0 for a zero vector."""
    norm = float(np.linalg.norm(vector))
    pose = np.eye(3, 4)
    if norm < 1e-9:
        return pose, 0.0
    x = np.asarray(vector, dtype=float) / norm
    helper = np.array([0.0, 0.0, 1.0]) if abs(x[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    y = np.cross(helper, x)
    y /= np.linalg.norm(y)
    pose[:3, :3] = np.column_stack([x, y, np.cross(x, y)])
    return pose, norm * length_per_unit


def vrb_pose(vrb):
    """``(R_WV (3, 3), p_WV (3,))`` of a 30-vector / ``(2, 5, 3)`` VRB jet (None: the world
    frame); a non-finite jet also gives None."""
    if vrb is None:
        return None
    jet = np.asarray(vrb, dtype=float).reshape(2, 5, 3)
    if not np.all(np.isfinite(jet[:, 0])):
        return None
    return rotation_from_rpy(jet[VRB_EULER, 0][None])[0], jet[VRB_POSITION, 0].copy()


def pose_matrix(rotation, translation):
    """``(3, 4)`` ``[R | p]``."""
    return np.concatenate([rotation, np.asarray(translation, dtype=float)[:, None]], axis=1)


def set_poses(set_transform, paths, poses, rows=None):
    """``set_transform(paths[i], X_i)`` for every i (or every i in ``rows``).

    ``poses`` ``(M, 3, 4)``: ``[R | p]`` per path, R a rotation matrix. They are passed with
    ``RigidTransform.MakeUnchecked`` (the one copy pydrake needs, no validation: every R here
    is built from angles or orthonormal axes), which costs less than half of
    ``RigidTransform(RotationMatrix(R), p)`` -- this loop is most of a full-geometry frame.
    """
    make = RigidTransform.MakeUnchecked
    if rows is None:
        for path, pose in zip(paths, poses):
            set_transform(path, make(pose))
    else:
        for k in rows.tolist():
            set_transform(paths[k], make(poses[k]))


def quad_edges(slot_edges, slot_of_quad):
    """Formation edges ``(E, 2)`` between slots -> the same edges between the quads that hold
    those slots (``slot_of_quad`` ``(N,)``: the FormationPlanner's ``slot_assignment``)."""
    quad_of_slot = np.empty(len(slot_of_quad), dtype=int)
    quad_of_slot[np.asarray(slot_of_quad, dtype=int)] = np.arange(len(slot_of_quad))
    return quad_of_slot[np.asarray(slot_edges, dtype=int).reshape(-1, 2)]


class CloudBuffer:
    """A reusable ``PointCloud`` of ``size`` points with colours (Meshcat sends xyz and rgb)."""

    def __init__(self, size):
        self.cloud = PointCloud(int(size), Fields(BaseField.kXYZs | BaseField.kRGBs))

    def fill(self, points, rgb):
        """``points`` ``(M, 3)`` (m) and ``rgb`` ``(M, 3)`` in [0, 1]; returns the cloud."""
        if self.cloud.size() != len(points):
            self.cloud.resize(len(points))
        self.cloud.mutable_xyzs()[:] = points.T
        self.cloud.mutable_rgbs()[:] = np.round(255.0 * rgb.T).astype(np.uint8)
        return self.cloud


class Gate:
    """Rate limit: ``ready(now)`` is True at most once per ``interval`` (s) of ``now`` (wall or
    simulated time). ``slack`` absorbs the jitter of the caller's own period: called every
    ``interval / k`` s, it opens every k-th call; called less often, at every call; after a
    stall it never opens more often than every ``interval - slack``."""

    def __init__(self, interval, slack):
        self.interval, self.slack = float(interval), float(slack)
        self.next = -math.inf

    def ready(self, now):
        if now < self.next:
            return False
        self.next = max(self.next + self.interval, now + self.interval - self.slack)
        return True


class ByteBucket:
    """Token bucket of ``rate`` bytes per second of ``now`` (at most one second saved up).
    ``spend(now, amount)`` succeeds while the balance is not negative, so one object larger
    than a second's budget still goes out, and the average stays within ``rate`` (plus one
    object)."""

    def __init__(self, rate):
        self.rate = float(rate)
        self.balance = self.rate
        self.last = None
        self.spent = 0.0

    def spend(self, now, amount):
        if self.last is not None:
            self.balance = min(self.rate, self.balance + self.rate * max(now - self.last, 0.0))
        self.last = now
        if self.balance < 0.0:
            return False
        self.balance -= amount
        self.spent += amount
        return True
