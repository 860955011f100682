"""Drawing one frame of the swarm into a Meshcat: live (to the browser) or into a recording
(the replay). The same :class:`SceneWriter` does both through a channel:

* :class:`LiveChannel` sends to ``Meshcat`` (``SetTransform``, ``SetProperty``, ``SetObject``);
  a cloud or an edge set is one object, replaced when it is re-sent;
* :class:`ReplayChannel` keys ``MeshcatAnimation`` (transforms and properties, which the replay
  animates and interpolates) and makes each re-sent cloud or edge set a snapshot object of its
  own ("chunk") that is visible only from its frame until the next one (the animated
  ``visible`` property): ``Meshcat.SetObject`` is not recorded, so re-sending one object would
  leave the replay with its last version, frozen.

Scene paths under ``prefix`` (default ``drake_vrb``): ``vrb`` is the VRB frame (posed every pose
update), with children in VRB coordinates: ``triad``, ``cloud`` (live) or
``cloud_snapshots/{k}`` (replay), ``edges`` or ``edge_snapshots/{k}``, ``ghost/{formation}``
(the slots of the formation being flown to), ``velocity`` and ``command`` (arrows); full
geometry at ``quads/{i}`` (with ``quads/{i}/low_margin``) in the full view, at
``highlight/{k}`` in the cloud view; ``obstacles/{k}``.
"""

import functools

import numpy as np
from pydrake.geometry import Cylinder, Meshcat, Rgba
from pydrake.math import RigidTransform

from drake_vrb.math.rotations import rotation_from_rpy
from drake_vrb.monitoring.operator_feedback import LOW, NONE, margin_classes
from drake_vrb.monitoring.scene import (
    COMMAND_RGBA,
    EDGE_RGBA,
    GHOST_RGBA,
    HIGHLIGHT_RGBA,
    LOW_MARGIN_RGB,
    NO_MARGIN_RGB,
    VELOCITY_RGBA,
    ByteBucket,
    CloudBuffer,
    Gate,
    add_arrow,
    add_low_margin_mark,
    add_quadrotor_geometry,
    add_triad,
    arrow_pose,
    cloud_colors,
    pose_matrix,
    quad_colors,
    set_poses,
)
from drake_vrb.monitoring.view_plan import HTML_EXPANSION, object_bytes

WHITE = Rgba(1.0, 1.0, 1.0, 1.0)
ARROW_TOLERANCE = 0.02  # relative change of an arrow (length or direction) worth re-sending


class Frame:
    """What one publish shows. ``positions``/``euler`` ``(N, 3)`` world; ``vrb``: ``(R_WV,
    p_WV)`` or None (world frame); velocities ``(3,)`` world (m/s) or None; ``edges`` ``(E, 2)``
    quad pairs with a hashable ``edges_key``; ``formation``, ``requested``, ``ghost``: formation
    indices or None; ``input_status`` ``(3,)`` or None; ``margins_fn()`` gives ``(N,)`` margins
    (m), evaluated only if needed; ``highlighted``: quads drawn in full geometry;
    ``obstacle_poses``: ``[(k, X_WG)]`` of the moving obstacles' drawings."""

    def __init__(self, time, positions, euler, *, vrb=None, vrb_velocity=None, command_velocity=None,
                 edges=None, edges_key=None, formation=None, requested=None, ghost=None,
                 input_status=None, margins_fn=None, low_margin=0.0, highlighted=(), obstacle_poses=()):
        self.time = float(time)
        self.obstacle_poses = obstacle_poses      # [(drawing index, X_WG)] of the moving obstacles
        self.positions = np.asarray(positions, dtype=float)
        self.euler = np.asarray(euler, dtype=float)
        # (a sum is finite iff every entry is, unless it overflows: then the exact test decides)
        if np.isfinite(self.positions.sum() + self.euler.sum()):
            self.finite = None
        else:
            self.finite = np.all(np.isfinite(self.positions), axis=1) & np.all(np.isfinite(self.euler), axis=1)
        self.vrb = vrb
        self.vrb_velocity = vrb_velocity
        self.command_velocity = command_velocity
        self.edges = np.zeros((0, 2), dtype=int) if edges is None else edges
        self.edges_key = edges_key
        self.formation, self.requested, self.ghost = formation, requested, ghost
        self.input_status = input_status
        self._margins_fn = margins_fn
        self.low_margin = low_margin
        self.highlighted = np.asarray(highlighted, dtype=int)

    @functools.cached_property
    def margins(self):
        if self._margins_fn is None:
            return np.full(len(self.positions), np.inf)
        return self._margins_fn()

    @functools.cached_property
    def classes(self):
        return margin_classes(self.margins, self.low_margin)

    @functools.cached_property
    def relative(self):
        """``(N, 3)`` p_VQ = R_WV^T (p_WQ - p_WV) (NaN rows where the state is not finite)."""
        if self.vrb is None:
            return self.positions.copy()
        R_WV, p_WV = self.vrb
        return (self.positions - p_WV) @ R_WV

    def to_vrb(self, vector):
        return vector if self.vrb is None else self.vrb[0].T @ vector


class LiveChannel:
    """Sends to a live Meshcat; counts messages and object bytes."""

    keyframes = False
    expansion = 1.0  # bytes counted per byte of an object

    def __init__(self, meshcat):
        self.meshcat = meshcat
        self.messages = 0
        self.bytes = 0.0

    def begin(self, time):
        pass

    def pose(self, path, X):
        self.meshcat.SetTransform(path, X)
        self.messages += 1

    def prop(self, path, name, value):
        self.meshcat.SetProperty(path, name, value)
        self.messages += 1

    def create(self, path, make, visible):
        make(self.meshcat, path)
        self.meshcat.SetProperty(path, "visible", visible)
        self.messages += 2

    def shape(self, path, make, size):
        """Replace the object at ``path`` (``make(meshcat, path)``, about ``size`` bytes)."""
        make(self.meshcat, path)
        self.messages += 1
        self.bytes += size


class ReplayChannel:
    """Keys the recording of ``recorder`` (after ``StartRecording``) at its frames of
    ``period`` s; shapes become snapshots ``{path}_snapshots/{k}``."""

    keyframes = True
    expansion = HTML_EXPANSION  # an object is base64 text in the replay

    def __init__(self, recorder, period):
        self.recorder = recorder
        self.animation = recorder.get_mutable_recording()
        self.period = float(period)
        self.frame = 0
        self.snapshots = {}  # path -> number of snapshots so far
        self.bytes = 0.0

    def begin(self, time):
        self.frame = int(round(time / self.period))

    def pose(self, path, X):
        self.animation.SetTransform(self.frame, path, X)

    def prop(self, path, name, value):
        self.animation.SetProperty(self.frame, path, name, value)

    def create(self, path, make, visible):
        make(self.recorder, path)
        self.recorder.SetProperty(path, "visible", False)
        if self.frame > 0:
            self.animation.SetProperty(0, path, "visible", False)
        self.animation.SetProperty(self.frame, path, "visible", bool(visible))

    def shape(self, path, make, size):
        k = self.snapshots.get(path, 0)
        self.snapshots[path] = k + 1
        chunk = f"{path}_snapshots/{k}"
        make(self.recorder, chunk)
        if self.frame > 0:
            self.animation.SetProperty(0, chunk, "visible", False)
        self.animation.SetProperty(self.frame, chunk, "visible", True)
        if k > 0:
            previous = f"{path}_snapshots/{k - 1}"
            self.animation.SetProperty(self.frame, previous, "visible", False)
            self.recorder.SetProperty(previous, "visible", False)  # the page's state without playing
        self.bytes += size * self.expansion


class SceneWriter:
    """Draws frames into one channel within the rates and budgets of a ``ViewPlan``.

    Args:
        plan: ``view_plan.ViewPlan``.
        channel: :class:`LiveChannel` or :class:`ReplayChannel`.
        arm_length: m, scales the quad geometry; the cloud's points are 2.5 arm lengths wide.
        formations: per formation index its ``(N, 3)`` slot positions (VRB frame), for the
            ghost of the formation being flown to.
        arrow_scale: m of arrow per m/s.
        triad_length: m.
        show_vrb: draw the VRB frame's triad and the velocity arrows.
    """

    def __init__(self, plan, channel, arm_length, formations=(), arrow_scale=1.0, triad_length=0.5,
                 prefix="drake_vrb", show_vrb=True):
        self.plan, self.channel = plan, channel
        n = plan.num_quads
        self.vrb_path = f"{prefix}/vrb"
        self.cloud_path, self.edges_path = f"{self.vrb_path}/cloud", f"{self.vrb_path}/edges"
        self.show_vrb = bool(show_vrb)
        self.arrow_paths = ({"velocity": f"{self.vrb_path}/velocity", "command": f"{self.vrb_path}/command"}
                            if self.show_vrb else {})
        self.arm_length = float(arm_length)
        self.point_size = 2.5 * self.arm_length
        self.formations = list(formations)
        self.arrow_scale = float(arrow_scale)
        self.triad_length = float(triad_length)
        self.quad_paths = [f"{prefix}/quads/{i}" for i in range(n)] if plan.full else []
        self.mark_paths = [f"{path}/low_margin" for path in self.quad_paths]
        self.highlight_paths = [f"{prefix}/highlight/{k}" for k in range(plan.num_highlighted)]
        self.obstacles_path = f"{prefix}/obstacles"
        self.colors = cloud_colors(n)
        self.buffer = CloudBuffer(n)
        period = plan.period
        every = plan.replay_pose_every if channel.keyframes else plan.live_pose_every
        self.pose_gate = Gate(every * period, 0.5 * period)
        self.shape_gate = Gate(plan.shape_every * period, 0.5 * period)
        self.feedback_gate = Gate(plan.feedback_every * period, 0.5 * period)
        if channel.keyframes:
            rates = plan.replay_cloud_bytes_per_s, plan.replay_edge_bytes_per_s
        else:
            rates = plan.live_cloud_bytes_per_s, plan.live_edge_bytes_per_s
        self.cloud_bucket, self.edge_bucket = ByteBucket(rates[0]), ByteBucket(rates[1])
        self.frames = 0
        self.skipped_poses = 0
        self.sends = {"cloud": 0, "edges": 0}
        self.deferred = {"cloud": 0, "edges": 0}
        self._sent_relative = None
        self._sent_classes = None
        self._edges_key = None
        self._edges_relative = None
        self._edges_hidden = True
        self._arrows = {}
        self._ghosts = set()  # formation indices whose ghost object exists
        self._ghost = None
        self._marks = None  # low-margin marks shown (full view), None before the first frame
        self._vrb_posed = False

    # ---- the static scene --------------------------------------------------------------

    def build(self, meshcat, obstacles, obstacle_height, camera=None, drawings=None):
        """Create the objects that do not change: obstacles (``drawings``, the illustrated
        geometries of the SceneGraph that holds them, ``geometry.scene.illustrated``; else the
        cylinders ``obstacles``), the triad, the arrows, the full-geometry quads; frame the
        camera (far plane beyond the whole scene)."""
        if drawings is not None:
            for k, (_, shape, pose, _, rgba) in enumerate(drawings):
                path = f"{self.obstacles_path}/{k}"
                meshcat.SetObject(path, shape, rgba)
                meshcat.SetTransform(path, pose)
        else:
            for k, (x, y, radius) in enumerate(obstacles):
                path = f"{self.obstacles_path}/{k}"
                meshcat.SetObject(path, Cylinder(radius, obstacle_height), Rgba(0.55, 0.55, 0.6, 0.6))
                meshcat.SetTransform(path, RigidTransform([x, y, 0.5 * obstacle_height]))
        if self.show_vrb:
            add_triad(meshcat, f"{self.vrb_path}/triad", length=self.triad_length,
                      radius=0.015 * self.triad_length / 0.5)
        for name, path in self.arrow_paths.items():
            add_arrow(meshcat, f"{path}/arrow", VELOCITY_RGBA if name == "velocity" else COMMAND_RGBA)
            meshcat.SetProperty(path, "visible", False)  # until the arrow has a length
        for path, rgba in zip(self.quad_paths, quad_colors(len(self.quad_paths))):
            add_quadrotor_geometry(meshcat, path, self.arm_length, rgba)
        for path in self.mark_paths:
            add_low_margin_mark(meshcat, path, self.arm_length)
        for path in self.highlight_paths:
            add_quadrotor_geometry(meshcat, path, self.arm_length, HIGHLIGHT_RGBA)
        if camera is not None:
            eye, target = camera
            far = max(1000.0, 4.0 * float(np.linalg.norm(np.subtract(eye, target))))
            meshcat.SetCamera(Meshcat.PerspectiveCamera(fov=75.0, aspect=1.0, near=0.01, far=far))
            meshcat.SetCameraPose(eye, target)

    # ---- one frame -----------------------------------------------------------------------

    def draw(self, frame, now):
        """Draw ``frame``; ``now`` is the clock of the rate limits (wall time live, the frame's
        simulated time in a replay)."""
        self.channel.begin(frame.time)
        self.frames += 1
        if self.pose_gate.ready(now):
            self._poses(frame)
        if self.shape_gate.ready(now):
            self._shapes(frame, now)
        if self.feedback_gate.ready(now):
            self._feedback(frame)

    def _poses(self, frame):
        channel = self.channel
        for k, pose in frame.obstacle_poses:
            channel.pose(f"{self.obstacles_path}/{k}", pose)
        if frame.vrb is not None:
            channel.pose(self.vrb_path, RigidTransform.MakeUnchecked(pose_matrix(*frame.vrb)))
            self._vrb_posed = True
        elif not self._vrb_posed:
            channel.pose(self.vrb_path, RigidTransform())
            self._vrb_posed = True
        if self.quad_paths:
            rows, paths = np.arange(len(self.quad_paths)), self.quad_paths
        else:
            rows, paths = frame.highlighted[:len(self.highlight_paths)], self.highlight_paths
        if frame.finite is not None:
            good = frame.finite[rows]
            self.skipped_poses += int(np.count_nonzero(~good))
            paths = [path for path, ok in zip(paths, good) if ok]
            rows = rows[good]
        poses = np.empty((len(rows), 3, 4))
        poses[:, :, 3] = frame.positions[rows]
        rotation_from_rpy(frame.euler[rows], out=poses[:, :, :3])
        set_poses(channel.pose, paths, poses)

    def _relative(self, frame):
        relative = frame.relative
        if frame.finite is not None:  # hold a quad whose state is not finite where it was drawn
            relative = relative.copy()
            held = self._sent_relative if self._sent_relative is not None else np.zeros_like(relative)
            relative[~frame.finite] = held[~frame.finite]
        return relative

    @staticmethod
    def _moved(a, b):
        delta = a - b
        return float(np.sqrt(np.einsum("ij,ij->i", delta, delta).max())) if len(a) else 0.0

    def _shapes(self, frame, now):
        tolerance = self.plan.shape_tolerance
        relative = None
        if not self.plan.full:
            relative = self._relative(frame)
            classes = frame.classes
            if (self._sent_relative is None or self._moved(relative, self._sent_relative) > tolerance
                    or not np.array_equal(classes, self._sent_classes)):
                size = object_bytes(len(relative))
                if self.cloud_bucket.spend(now, size * self.channel.expansion):
                    colors = self.colors.copy()
                    colors[classes == LOW] = LOW_MARGIN_RGB
                    colors[classes == NONE] = NO_MARGIN_RGB
                    cloud = self.buffer.fill(relative, colors)
                    self.channel.shape(self.cloud_path, lambda meshcat, path: meshcat.SetObject(
                        path, cloud, self.point_size, WHITE), size)
                    self._sent_relative, self._sent_classes = relative, classes
                    self.sends["cloud"] += 1
                else:
                    self.deferred["cloud"] += 1
        edges = frame.edges
        if not len(edges):
            if not self._edges_hidden:
                self._hide_edges()
            return
        relative = self._relative(frame) if relative is None else relative
        if (frame.edges_key != self._edges_key or self._edges_hidden
                or self._moved(relative, self._edges_relative) > tolerance):
            size = object_bytes(len(edges))
            if self.edge_bucket.spend(now, size * self.channel.expansion):
                start = np.asfortranarray(relative[edges[:, 0]].T)
                end = np.asfortranarray(relative[edges[:, 1]].T)
                width = 2.0
                self.channel.shape(self.edges_path, lambda meshcat, path: meshcat.SetLineSegments(
                    path, start, end, width, Rgba(*EDGE_RGBA)), size)
                if self._edges_hidden and not self.channel.keyframes:
                    self.channel.prop(self.edges_path, "visible", True)
                self._edges_key, self._edges_relative, self._edges_hidden = frame.edges_key, relative, False
                self.sends["edges"] += 1
            else:
                self.deferred["edges"] += 1

    def _hide_edges(self):
        channel = self.channel
        if channel.keyframes:
            k = channel.snapshots.get(self.edges_path, 0)
            if k:
                channel.prop(f"{self.edges_path}_snapshots/{k - 1}", "visible", False)
        else:
            channel.prop(self.edges_path, "visible", False)
        self._edges_hidden = True
        self._edges_key = None

    def _feedback(self, frame):
        channel = self.channel
        for name, vector in (("velocity", frame.vrb_velocity), ("command", frame.command_velocity)):
            if vector is None:
                continue
            pose, scale = arrow_pose(frame.to_vrb(vector), self.arrow_scale)
            last = self._arrows.get(name)
            if (not channel.keyframes and last is not None and abs(scale - last[1]) <= ARROW_TOLERANCE * max(scale, 0.1)
                    and np.abs(pose[:, 0] - last[0][:, 0]).max() <= ARROW_TOLERANCE):
                continue
            path = self.arrow_paths[name]
            visible = scale > 1e-3
            if last is None or visible != (last[1] > 1e-3) or channel.keyframes:
                channel.prop(path, "visible", visible)
            if visible:
                channel.pose(path, RigidTransform.MakeUnchecked(pose))
                channel.prop(f"{path}/arrow", "scale", [scale] * 3)
            self._arrows[name] = (pose, scale)
        self._draw_ghost(frame.ghost)
        if self.mark_paths:
            marks = frame.classes != 0
            changed = np.arange(len(marks)) if self._marks is None else np.flatnonzero(marks != self._marks)
            for k in changed:
                channel.prop(self.mark_paths[k], "visible", bool(marks[k]))
            self._marks = marks

    def _draw_ghost(self, target):
        if target == self._ghost:
            return
        channel = self.channel
        if self._ghost is not None:
            channel.prop(f"{self.vrb_path}/ghost/{self._ghost}", "visible", False)
        if target is not None and 0 <= target < len(self.formations):
            path = f"{self.vrb_path}/ghost/{target}"
            if target in self._ghosts:
                channel.prop(path, "visible", True)
            else:
                slots = np.asarray(self.formations[target], dtype=float)
                cloud = CloudBuffer(len(slots)).fill(slots, np.tile(GHOST_RGBA[:3], (len(slots), 1)))
                size = 0.5 * self.point_size
                channel.create(path, lambda meshcat, p: meshcat.SetObject(p, cloud, size, WHITE), True)
                self._ghosts.add(target)
        self._ghost = target

    def stats(self):
        """Counts so far: frames, shape updates sent and deferred by the byte budget, and the
        poses skipped because a quad's state was not finite."""
        return {"frames": self.frames, "cloud_updates": self.sends["cloud"],
                "edge_updates": self.sends["edges"], "cloud_updates_deferred": self.deferred["cloud"],
                "edge_updates_deferred": self.deferred["edges"], "skipped_poses": self.skipped_poses}
