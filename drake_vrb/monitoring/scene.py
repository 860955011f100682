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
from pydrake.math import RigidTransform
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


class MeshBuilder:
    """Accumulates boxes, prisms and octahedra with per-vertex colours into ONE triangle mesh
    (``Meshcat.SetTriangleColorMesh``): one message and one draw call where separate
    primitives would cost one of each per part (a software-rendered page slows with every
    object, and digests every message between two frames)."""

    def __init__(self):
        self.vertices, self.faces, self.colors = [], [], []
        self.count = 0

    def _add(self, vertices, faces, rgb):
        self.vertices.append(vertices)
        self.faces.append(np.asarray(faces) + self.count)
        self.colors.append(np.tile(np.asarray(rgb[:3], dtype=float), (len(vertices), 1)))
        self.count += len(vertices)

    def box(self, size, center=(0.0, 0.0, 0.0), yaw=0.0, rgb=(1.0, 1.0, 1.0)):
        """A box of ``size`` (3,) (m), rotated by ``yaw`` about z, at ``center``; four vertices
        per face, so that every face is shaded flat."""
        half = 0.5 * np.asarray(size, dtype=float)
        c, s = math.cos(yaw), math.sin(yaw)
        R = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        vertices, faces = [], []
        for axis in range(3):
            for sign in (-1.0, 1.0):
                u, v = (axis + 1) % 3, (axis + 2) % 3
                corners = []
                for a, b in ((-1, -1), (1, -1), (1, 1), (-1, 1)):
                    corner = np.zeros(3)
                    corner[axis], corner[u], corner[v] = sign * half[axis], a * half[u], b * half[v]
                    corners.append(corner)
                k = len(vertices)
                vertices.extend(corners)
                faces.extend([[k, k + 1, k + 2], [k, k + 2, k + 3]] if sign > 0 else
                             [[k, k + 2, k + 1], [k, k + 3, k + 2]])
        self._add(np.asarray(vertices) @ R.T + center, faces, rgb)

    def prism(self, radius, height, center, sides=12, rgb=(1.0, 1.0, 1.0)):
        """A vertical ``sides``-gon prism (a low-poly cylinder) at ``center``."""
        angles = 2.0 * np.pi * np.arange(sides) / sides
        ring = np.column_stack([radius * np.cos(angles), radius * np.sin(angles), np.zeros(sides)])
        bottom, top = ring - [0.0, 0.0, 0.5 * height], ring + [0.0, 0.0, 0.5 * height]
        vertices = np.concatenate([bottom, top, [[0.0, 0.0, -0.5 * height], [0.0, 0.0, 0.5 * height]]])
        k = np.arange(sides)
        n = (k + 1) % sides
        faces = np.concatenate([np.column_stack([k, n, sides + n]), np.column_stack([k, sides + n, sides + k]),
                                np.column_stack([np.full(sides, 2 * sides), n, k]),
                                np.column_stack([np.full(sides, 2 * sides + 1), sides + k, sides + n])])
        self._add(vertices + center, faces, rgb)

    def octahedron(self, radius, center, rgb=(1.0, 1.0, 1.0)):
        vertices = radius * np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1.0]])
        faces = [[0, 2, 4], [2, 1, 4], [1, 3, 4], [3, 0, 4], [2, 0, 5], [1, 2, 5], [3, 1, 5], [0, 3, 5]]
        self._add(vertices + center, faces, rgb)

    def send(self, meshcat, path):
        """``SetTriangleColorMesh(path, ...)`` of everything added."""
        meshcat.SetTriangleColorMesh(
            path, np.asfortranarray(np.concatenate(self.vertices).T),
            np.asfortranarray(np.concatenate(self.faces).T.astype(np.int32)),
            np.asfortranarray(np.concatenate(self.colors).T))


def add_quadrotor_geometry(meshcat, path, arm_length, rgba):
    """A quadrotor at ``path`` (its body frame) as one mesh, scaled by ``arm_length`` (m): body
    box, four arms along +-x and +-y, four rotor discs at the arm tips ("+" layout, rotor k at
    k * 90 deg as in Drake's QuadrotorPlant) and a white nose on +x so the heading shows.
    ``rgba`` colours the body and arms."""
    L = float(arm_length)
    mesh = MeshBuilder()
    mesh.box([0.55 * L, 0.55 * L, 0.22 * L], rgb=rgba)
    for k in range(4):
        angle = 0.5 * np.pi * k
        direction = np.array([np.cos(angle), np.sin(angle), 0.0])
        mesh.box([L, 0.09 * L, 0.06 * L], 0.5 * L * direction, yaw=angle, rgb=rgba)
        mesh.prism(0.42 * L, 0.03 * L, L * direction + [0.0, 0.0, 0.08 * L], rgb=(0.15, 0.15, 0.15))
    mesh.octahedron(0.14 * L, [0.42 * L, 0.0, 0.05 * L])
    mesh.send(meshcat, f"{path}/mesh")


def add_low_margin_mark(meshcat, path, arm_length):
    """A flat orange plate under a full-geometry quad at ``path``, hidden; shown while the
    quad's safety margin is low."""
    L = float(arm_length)
    mesh = MeshBuilder()
    mesh.box([2.6 * L, 2.6 * L, 0.04 * L], [0.0, 0.0, -0.25 * L], rgb=LOW_MARGIN_RGB)
    mesh.send(meshcat, path)
    meshcat.SetProperty(path, "visible", False)


def add_triad(meshcat, path, length=0.5, radius=0.01):
    """Frame triad at ``path`` as one mesh: x red, y green, z blue bars of ``length`` (m)
    (pydrake 1.51's Meshcat has no SetTriad)."""
    mesh = MeshBuilder()
    for axis in range(3):
        size = np.full(3, 2.0 * radius)
        size[axis] = length
        center = np.zeros(3)
        center[axis] = 0.5 * length
        mesh.box(size, center, rgb=np.eye(3)[axis])
    mesh.send(meshcat, path)


def add_arrow(meshcat, path, rgba):
    """A unit arrow along +x at ``path`` as one mesh (a shaft and a two-bar head, 1 m long,
    thickness 4 % of the length): scale ``path`` uniformly to set its length."""
    width = 0.04
    mesh = MeshBuilder()
    mesh.box([0.85, width, width], [0.425, 0.0, 0.0], rgb=rgba)
    for sign in (1.0, -1.0):
        angle = sign * 0.8 * np.pi
        mesh.box([0.25, width, width], [1.0 + 0.125 * math.cos(angle), 0.125 * math.sin(angle), 0.0],
                 yaw=angle, rgb=rgba)
    mesh.send(meshcat, path)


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


def set_poses(set_transform, paths, poses):
    """``set_transform(paths[i], X_i)`` for every i; ``poses`` ``(M, 3, 4)``: ``[R | p]`` per
    path, R a rotation matrix. They are passed with ``RigidTransform.MakeUnchecked`` (the one
    copy pydrake needs, no validation: every R here is built from angles or orthonormal axes),
    which costs less than half of ``RigidTransform(RotationMatrix(R), p)`` -- this loop is most
    of a full-geometry frame."""
    make = RigidTransform.MakeUnchecked
    for path, pose in zip(paths, poses):
        set_transform(path, make(pose))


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
