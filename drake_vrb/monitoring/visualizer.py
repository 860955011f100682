"""Meshcat visualization of the swarm: the project's own quadrotor geometry, obstacles,
formation edges and the VRB frame, with recordings saved as self-contained HTML replays.

``pydrake.examples.QuadrotorGeometry`` downloads its model on first use (fails offline) and
shares one Meshcat path between instances, so the quadrotors here are built from Meshcat
primitives under a unique path per quad, ``{prefix}/quads/{i}``, and posed by one batched loop
of ``Meshcat.SetTransform`` calls per publish.

Everything that moves is animated in recordings: Meshcat records only ``SetTransform`` and
``SetProperty`` calls that carry ``time_in_recording`` (``SetLine`` is not animated), so each
formation edge is a unit-length box whose pose is set per publish and whose length is the
animated ``scale`` property of a child path (``{prefix}/edges/{k}/bar``); unused edges are
hidden with the animated ``visible`` property.

Frames: world, z up; the quad body frame is Drake's QuadrotorPlant body frame (+x nose, +y
left, +z up, rotors in the "+" layout on +-x and +-y at ``arm_length``).
"""

import base64
import pathlib
import re

import numpy as np
from matplotlib import colormaps
from pydrake.geometry import Box, Cylinder, Rgba, Sphere
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.systems.framework import LeafSystem

from drake_vrb.math.checks import as_obstacles, check_num_quads, check_positive
from drake_vrb.math.layouts import POSITION, RPY, STATE_SIZE, VRB_EULER, VRB_JET_SIZE, VRB_POSITION
from drake_vrb.math.rotations import cross_last, rotation_from_rpy

# Formation-edge bars: a length change below this (m) is not re-sent (invisible, and a rigid
# formation's edges keep their length, so most frames need no scale update).
EDGE_LENGTH_TOLERANCE = 1e-4


def quad_colors(num_quads):
    """``(N, 4)`` RGBA colours, distinct per quad: tab10 for N <= 10, else evenly spaced hues
    of matplotlib's ``hsv`` colormap."""
    if num_quads <= 10:
        return np.array([colormaps["tab10"](i) for i in range(num_quads)])
    return np.array(colormaps["hsv"](np.arange(num_quads) / num_quads))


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


def add_triad(meshcat, path, length=0.5, radius=0.01, opacity=1.0):
    """Frame triad under ``path``: x red, y green, z blue thin boxes of ``length`` (m)
    (pydrake 1.51's Meshcat has no SetTriad)."""
    axes = (("x", (1, 0, 0)), ("y", (0, 1, 0)), ("z", (0, 0, 1)))
    for name, axis in axes:
        size = np.full(3, 2.0 * radius)
        size[np.argmax(axis)] = length
        meshcat.SetObject(f"{path}/{name}", Box(*size), Rgba(*axis, opacity))
        meshcat.SetTransform(f"{path}/{name}", RigidTransform(0.5 * length * np.array(axis, float)))


def edge_poses(positions, edges, min_length=1e-6):
    """Poses of unit boxes along formation edges.

    Args:
        positions: ``(N, 3)`` world positions (m).
        edges: ``(E, 2)`` quad index pairs.

    Returns:
        ``midpoints (E, 3)``, ``rotations (E, 3, 3)`` whose x axis points from the first to the
        second quad, and ``lengths (E,)`` (at least ``min_length``, so the scale stays
        invertible when two quads coincide).
    """
    a = positions[edges[:, 0]]
    b = positions[edges[:, 1]]
    delta = b - a
    lengths = np.sqrt(np.einsum("ij,ij->i", delta, delta))
    x_axis = delta / np.maximum(lengths, min_length)[:, None]
    x_axis[lengths < min_length] = (1.0, 0.0, 0.0)
    # Any unit vector not parallel to x: world z unless the edge is (nearly) vertical.
    helper = np.where(np.abs(x_axis[:, 2:3]) < 0.9, [[0.0, 0.0, 1.0]], [[1.0, 0.0, 0.0]])
    y_axis = cross_last(helper, x_axis)
    y_axis /= np.sqrt(np.einsum("ij,ij->i", y_axis, y_axis))[:, None]
    z_axis = cross_last(x_axis, y_axis)
    rotations = np.stack([x_axis, y_axis, z_axis], axis=-1)  # columns
    return 0.5 * (a + b), rotations, np.maximum(lengths, min_length)


def set_poses(meshcat, paths, poses, time=None, rows=None):
    """``Meshcat.SetTransform(paths[i], poses[i], time)`` for every i (or every i in ``rows``).

    ``poses`` ``(M, 3, 4)``: ``[R | p]`` per path, R a rotation matrix. They are passed with
    ``RigidTransform.MakeUnchecked`` (the one copy pydrake needs, no validation: every R
    here is built from angles or orthonormal axes), which costs less than half of
    ``RigidTransform(RotationMatrix(R), p)`` -- this loop is most of a frame's cost.
    """
    make = RigidTransform.MakeUnchecked
    set_transform = meshcat.SetTransform
    if rows is None:
        for path, pose in zip(paths, poses):
            set_transform(path, make(pose), time)
    else:
        for k in rows.tolist():
            set_transform(paths[k], make(poses[k]), time)


def quad_edges(slot_edges, slot_of_quad):
    """Formation edges ``(E, 2)`` between slots -> the same edges between the quads that hold
    those slots (``slot_of_quad`` ``(N,)``: the FormationPlanner's ``slot_assignment``)."""
    quad_of_slot = np.empty(len(slot_of_quad), dtype=int)
    quad_of_slot[np.asarray(slot_of_quad, dtype=int)] = np.arange(len(slot_of_quad))
    return quad_of_slot[np.asarray(slot_edges, dtype=int).reshape(-1, 2)]


class SwarmVisualizer(LeafSystem):
    """Draws N quadrotors (and optionally obstacles, formation edges, the VRB frame) in Meshcat.

    .. pydrake_system::

        name: SwarmVisualizer
        input_ports:
        - state
        - vrb_jet (optional)
        - formation_index (with formation_edges)
        - slot_assignment (with formation_edges)

    Args:
        meshcat: a ``pydrake.geometry.Meshcat`` (e.g. ``Meshcat(port=0)`` or ``StartMeshcat()``).
        num_quads: N.
        params: ``QuadrotorParams`` (its ``arm_length`` scales the quad geometry).
        obstacles: ``(K, 3)`` rows ``[x, y, radius]`` (m), vertical cylinders drawn
            ``obstacle_height`` tall from z = 0; or None.
        edges: ``(E, 2)`` quad index pairs drawn as magenta bars (the paper's formation
            edges); change them at any time with :meth:`set_edges`.
        formation_edges: optional list, per formation index, of ``(E, 2)`` SLOT pairs; then the
            inputs ``formation_index`` (1) and ``slot_assignment`` (N) (the FormationPlanner's
            outputs) choose the edges drawn in each frame, mapped to quads (:func:`quad_edges`).
        period: publish period (s); an exact binary fraction keeps events aligned.
        show_vrb: declare the ``vrb_jet`` input and draw the VRB frame as a triad.
        prefix: Meshcat path prefix; quad i is at ``{prefix}/quads/{i}``.
        edge_width: edge bar thickness (m).
        triad_length: VRB triad axis length (m).
        obstacle_height: drawn height of the obstacle cylinders (m).
        trails: draw each quad's flown path as a line in its colour, sampled at about 8 Hz
            and redrawn once per second of simulated time and at :meth:`finish_recording`.
            Meshcat cannot animate lines, so a replay shows the complete final trails from
            its first frame.

    Input ports:
        ``state`` (12N): Drake QuadrotorPlant states, quad-major (world frame).
        ``vrb_jet`` (30, only if ``show_vrb``; optional -- may stay unconnected).
        ``formation_index`` (1) and ``slot_assignment`` (N), only with ``formation_edges``.

    Quads whose state is not finite are not moved; ``num_skipped_poses`` counts them.

    Cost per publish measured on the 2-core development machine (no browser connected, median):
    N = 5 with 4 edges about 0.2 ms; N = 200 with 199 edges about 2.2 ms recording only, 3.3 ms
    recording and sending live (3.7 / 5.5 ms before the poses went through
    ``RigidTransform.MakeUnchecked``, :func:`set_poses`), i.e. 7 % of real time at 32 Hz; half
    of it is ``Meshcat.SetTransform`` itself. A recorded replay grows by about 2 MB per second
    for N = 200 with edges at 32 frames per second.
    """

    def __init__(self, meshcat, num_quads, params, obstacles=None, edges=None, period=1 / 32,
                 show_vrb=True, prefix="drake_vrb", edge_width=None, triad_length=0.5,
                 obstacle_height=3.0, trails=False, formation_edges=None):
        super().__init__()
        self.num_quads = check_num_quads(num_quads, "SwarmVisualizer")
        self.period = check_positive(period, "SwarmVisualizer.period")
        self.meshcat = meshcat
        self.prefix = prefix.strip("/")
        self.num_skipped_poses = 0
        self.num_publishes = 0
        self._recording = False
        self._edge_width = float(edge_width) if edge_width is not None else 0.12 * params.arm_length
        self._num_edge_objects = 0
        self._edges = np.zeros((0, 2), dtype=int)
        self._edges_visible = np.zeros(0, dtype=bool)  # what Meshcat currently shows
        self._force_visibility = True  # re-send every edge's visibility at the next draw
        self._edge_paths = []
        self._edge_bar_paths = []
        self._sent_lengths = np.zeros(0)  # bar length last sent to Meshcat (NaN: never)
        self._sent_times = np.zeros(0)  # its time in the recording
        self._previous_time = None  # time of the previous recorded frame

        self._state_port = self.DeclareVectorInputPort("state", STATE_SIZE * self.num_quads)
        self._vrb_port = (self.DeclareVectorInputPort("vrb_jet", VRB_JET_SIZE) if show_vrb else None)
        # Edges that follow the FormationPlanner: its formation index and slot assignment.
        self._formation_edges = None if formation_edges is None else list(formation_edges)
        self._shown_formation = None
        self._formation_port = self._assignment_port = None
        if self._formation_edges is not None:
            self._formation_port = self.DeclareVectorInputPort("formation_index", 1)
            self._assignment_port = self.DeclareVectorInputPort("slot_assignment", self.num_quads)
        self.DeclarePeriodicPublishEvent(self.period, 0.0, self._publish)
        self.DeclareForcedPublishEvent(self._publish)

        self.quad_paths = [f"{self.prefix}/quads/{i}" for i in range(self.num_quads)]
        self.colors = quad_colors(self.num_quads)
        self.trails = bool(trails)
        self._trail_points = []  # (N, 3) samples
        self._trail_stride = max(1, int(round(0.125 / self.period)))
        self._trail_redraw = max(1, int(round(1.0 / self.period)))
        for path, rgba in zip(self.quad_paths, self.colors):
            add_quadrotor_geometry(meshcat, path, params.arm_length, rgba)
        self.obstacles = as_obstacles(obstacles)
        for k, (x, y, radius) in enumerate(self.obstacles):
            path = f"{self.prefix}/obstacles/{k}"
            meshcat.SetObject(path, Cylinder(radius, obstacle_height), Rgba(0.55, 0.55, 0.6, 0.6))
            meshcat.SetTransform(path, RigidTransform([x, y, 0.5 * obstacle_height]))
        if show_vrb:
            add_triad(meshcat, f"{self.prefix}/vrb", length=triad_length,
                      radius=0.015 * triad_length / 0.5)
        if edges is not None:
            self.set_edges(edges)

    # ---- configuration --------------------------------------------------------------------

    def get_state_input_port(self):
        return self._state_port

    def get_vrb_jet_input_port(self):
        return self._vrb_port

    def get_formation_index_input_port(self):
        return self._formation_port

    def get_slot_assignment_input_port(self):
        return self._assignment_port

    def set_edges(self, edges):
        """Replace the formation edges ``(E, 2)`` (quad index pairs); takes effect at the next
        publish (and is animated in recordings)."""
        edges = np.asarray(edges, dtype=int).reshape(-1, 2) if np.size(edges) else np.zeros((0, 2), int)
        if np.size(edges) and (edges.min() < 0 or edges.max() >= self.num_quads):
            raise ValueError(f"edges: quad indices must be in [0, {self.num_quads - 1}], "
                             f"got range [{edges.min()}, {edges.max()}]")
        if np.any(edges[:, 0] == edges[:, 1]):
            raise ValueError("edges: an edge joins a quad to itself")
        # Edge objects are created on demand and never deleted (Meshcat animations cannot
        # create objects); surplus ones are hidden at the next publish.
        w = self._edge_width
        for k in range(self._num_edge_objects, len(edges)):
            self._edge_paths.append(f"{self.prefix}/edges/{k}")
            self._edge_bar_paths.append(f"{self.prefix}/edges/{k}/bar")
            self.meshcat.SetObject(self._edge_bar_paths[k], Box(1.0, w, w), Rgba(1.0, 0.0, 1.0, 0.8))
        if len(edges) > self._num_edge_objects:
            added = len(edges) - self._num_edge_objects
            # New Meshcat objects are visible; nothing sent yet.
            self._edges_visible = np.concatenate([self._edges_visible, np.ones(added, bool)])
            self._sent_lengths = np.concatenate([self._sent_lengths, np.full(added, np.nan)])
            self._sent_times = np.concatenate([self._sent_times, np.full(added, -np.inf)])
            self._num_edge_objects = len(edges)
        self._edges = edges

    @property
    def edges(self):
        """Current ``(E, 2)`` edges (copy)."""
        return self._edges.copy()

    # ---- publishing -----------------------------------------------------------------------

    def _publish(self, context):
        if self._formation_edges is not None:
            index = int(round(self._formation_port.Eval(context)[0]))
            assignment = self._assignment_port.Eval(context).round().astype(int)
            key = (index, assignment.tobytes())
            if key != self._shown_formation:  # drawn in this very frame, not the next one
                self.set_edges(quad_edges(self._formation_edges[index], assignment))
                self._shown_formation = key
        time = context.get_time() if self._recording else None
        state = self._state_port.Eval(context).reshape(self.num_quads, STATE_SIZE)
        self.draw(state[:, POSITION], state[:, RPY], time,
                  vrb=self._vrb_port.Eval(context) if (self._vrb_port is not None
                                                      and self._vrb_port.HasValue(context)) else None)

    def draw(self, positions, euler, time=None, vrb=None):
        """Set every transform for one frame.

        Args:
            positions: ``(N, 3)`` world positions (m).
            euler: ``(N, 3)`` ZYX Euler angles ``[roll, pitch, yaw]`` (rad).
            time: time in the recording (s), or None when not recording.
            vrb: optional 30-vector / ``(2, 5, 3)`` VRB jet; its pose moves the triad.
        """
        self.num_publishes += 1
        meshcat = self.meshcat
        positions = np.asarray(positions, dtype=float)
        euler = np.asarray(euler, dtype=float)
        poses = np.empty((self.num_quads, 3, 4))  # [R | p] per quad
        poses[:, :, 3] = positions
        # (a sum is finite iff every entry is, unless it overflows: then the exact test decides)
        if np.isfinite(positions.sum() + euler.sum()):
            finite = np.ones(self.num_quads, dtype=bool)
            rotation_from_rpy(np.asarray(euler, dtype=float), out=poses[:, :, :3])
            set_poses(meshcat, self.quad_paths, poses, time)
        else:
            finite = np.all(np.isfinite(positions), axis=1) & np.all(np.isfinite(euler), axis=1)
            self.num_skipped_poses += int(np.count_nonzero(~finite))
            rotation_from_rpy(np.where(finite[:, None], euler, 0.0), out=poses[:, :, :3])
            set_poses(meshcat, self.quad_paths, poses, time, rows=np.flatnonzero(finite))
        if vrb is not None:
            vrb = np.asarray(vrb, dtype=float).reshape(2, 5, 3)
            if np.all(np.isfinite(vrb[:, 0])):
                meshcat.SetTransform(f"{self.prefix}/vrb", RigidTransform(
                    RollPitchYaw(vrb[VRB_EULER, 0]), vrb[VRB_POSITION, 0]), time)
        self._draw_edges(positions, finite, time)
        if self.trails:
            if self.num_publishes % self._trail_stride == 1 or self._trail_stride == 1:
                self._trail_points.append(np.where(finite[:, None], positions, np.nan))
            if self.num_publishes % self._trail_redraw == 0:
                self.draw_trails()

    def draw_trails(self):
        """(Re)draw every quad's trail from the samples so far (a static Meshcat line)."""
        if len(self._trail_points) < 2:
            return
        points = np.array(self._trail_points)  # (M, N, 3)
        for i in range(self.num_quads):
            trail = points[:, i][np.all(np.isfinite(points[:, i]), axis=1)]
            if len(trail) >= 2:
                self.meshcat.SetLine(f"{self.prefix}/trails/{i}", trail.T, 1.5, Rgba(*self.colors[i]))

    def clear_trails(self):
        """Forget the trail samples and delete the drawn trails."""
        self._trail_points = []
        self.meshcat.Delete(f"{self.prefix}/trails")

    def _draw_edges(self, positions, finite, time):
        meshcat = self.meshcat
        edges = self._edges
        if len(edges):
            midpoints, rotations, lengths = edge_poses(positions, edges)
            drawable = finite[edges[:, 0]] & finite[edges[:, 1]]
            # A bar's length changes only during transformations (a formation is rigid), so
            # the scale is sent only when it moved by more than EDGE_LENGTH_TOLERANCE; before
            # the first change after a pause, the held length is re-keyed at the previous frame
            # so the replay's interpolation stays exact.
            sent = self._sent_lengths[:len(edges)]
            resend = drawable & ~(np.abs(lengths - sent) <= EDGE_LENGTH_TOLERANCE)
            poses = np.concatenate([rotations, midpoints[:, :, None]], axis=2)  # (E, 3, 4)
            set_poses(meshcat, self._edge_paths, poses, time,
                      rows=None if drawable.all() else np.flatnonzero(drawable))
            for k in np.nonzero(resend)[0]:
                if (time is not None and self._previous_time is not None and np.isfinite(sent[k])
                        and self._sent_times[k] < self._previous_time):
                    meshcat.SetProperty(self._edge_bar_paths[k], "scale", [float(sent[k]), 1.0, 1.0],
                                        self._previous_time)
                meshcat.SetProperty(self._edge_bar_paths[k], "scale", [float(lengths[k]), 1.0, 1.0],
                                    time)
                sent[k] = lengths[k]
                self._sent_times[k] = -np.inf if time is None else time
        self._previous_time = time
        # Visibility: show the current edges, hide leftover edge objects. Set only on change
        # (and at the first recorded frame, so the replay starts in the right state).
        wanted = np.arange(self._num_edge_objects) < len(edges)
        changed = np.nonzero((wanted != self._edges_visible) | self._force_visibility)[0]
        for k in changed:
            meshcat.SetProperty(self._edge_paths[k], "visible", bool(wanted[k]), time)
        self._edges_visible = wanted
        self._force_visibility = False

    # ---- recording ------------------------------------------------------------------------

    def start_recording(self, frames_per_second=None, live=True, reset=True):
        """Start a Meshcat recording; publishes from now on are saved at their context time.

        Args:
            frames_per_second: defaults to ``1 / period`` (one frame per publish).
            live: also send each frame to browsers while recording (default). False records
                only -- about 40 % cheaper per publish for headless runs, but a browser opened
                meanwhile shows nothing until :meth:`finish_recording`.
            reset: discard frames recorded earlier on this Meshcat (``DeleteRecording``);
                False appends to them.
        """
        fps = 1.0 / self.period if frames_per_second is None else float(frames_per_second)
        if reset:
            self.meshcat.DeleteRecording()
        self.meshcat.StartRecording(frames_per_second=fps, set_visualizations_while_recording=bool(live))
        self._recording = True
        self._force_visibility = True
        self._sent_lengths[:] = np.nan  # key every bar length at the first recorded frame
        self._previous_time = None

    def finish_recording(self, html_path=None):
        """Stop recording, publish the animation to Meshcat, and (if ``html_path``) write the
        self-contained replay ``Meshcat.StaticHtml()``. Returns the path written or None."""
        self.meshcat.StopRecording()
        self.meshcat.PublishRecording()
        self._recording = False
        if self.trails:
            self.draw_trails()
        if html_path is None:
            return None
        return write_static_html(self.meshcat, html_path)


def write_static_html(meshcat, html_path):
    """Write ``meshcat.StaticHtml()`` to ``html_path`` (parent directories created); returns the
    path. Drake inlines the viewer JavaScript and the scene, so the file replays offline."""
    path = pathlib.Path(html_path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(meshcat.StaticHtml(), encoding="utf-8")
    return path


def static_html_commands(html):
    """The Meshcat commands embedded in a ``Meshcat.StaticHtml()`` page, decoded.

    Drake embeds each scene command as a base64 msgpack ``data:`` URL, so paths such as
    ``quads/3`` never appear in the page as plain text; this returns them as dicts (``type``,
    ``path`` -- prefixed ``/drake/`` --, ``object``, ``matrix``, ``animations``, ...), e.g. to
    check a replay in a test. Needs ``msgpack`` (a test dependency, so imported here).
    """
    import msgpack
    blobs = re.findall(r"data:application/octet-binary;base64,([A-Za-z0-9+/=]+)", html)
    return [msgpack.unpackb(base64.b64decode(blob), raw=False, strict_map_key=False) for blob in blobs]


def static_html_paths(html):
    """``(object_paths, animated_paths)``: sets of Meshcat paths with an object, and with an
    animation track, in a StaticHtml page (see :func:`static_html_commands`)."""
    commands = static_html_commands(html)
    objects = {c["path"] for c in commands if c.get("type") == "set_object"}
    animated = {entry["path"] for c in commands if c.get("type") == "set_animation"
                for entry in c["animations"]}
    return objects, animated
