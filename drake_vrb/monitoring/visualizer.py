"""Meshcat view of the swarm, live and as a self-contained HTML replay, with the operator's
feedback drawn in the same view.

The representation is chosen by swarm size (:mod:`drake_vrb.monitoring.view_plan`): full quad
geometry for small swarms, one point cloud in the VRB frame for large ones (with a few quads
in full geometry), formation edges as one line-segments object; the live stream keeps within
message and byte budgets the page can take, and the replay within a byte budget per simulated
second (:mod:`drake_vrb.monitoring.scene_writer`). The live view and the replay are drawn
separately: the live one into the given Meshcat, the replay into a private, loopback-only
Meshcat that nobody connects to, so that replay snapshots never reach a browser and live-only
objects never reach the replay.

Operator feedback (:mod:`drake_vrb.monitoring.operator_feedback`): the VRB frame (triad) with
its velocity (cyan arrow) and the operator's commanded velocity (yellow arrow); the slots of
the formation being flown to (grey points); quads whose safety margin is low (orange) or
negative (red); status lines in Meshcat's control panel (formation, requested formation,
input, safety margin, real-time factor, speed) and a red background while the input is
stale or the simulation falls behind real time.
"""

import dataclasses
import math
import time

import numpy as np
from pydrake.geometry import Rgba
from pydrake.systems.framework import LeafSystem

from drake_vrb.geometry.movers import MOTION_SIZE, frame_pose
from drake_vrb.geometry.scene import illustrated
from drake_vrb.geometry.world import as_world
from drake_vrb.math.checks import check_num_quads
from drake_vrb.math.layouts import (
    FILTERED_COMMAND_SIZE,
    FORMATION_REQUEST_SIZE,
    POSITION,
    REQUEST_ID,
    REQUESTED_FORMATION,
    RPY,
    STATE_SIZE,
    VRB_JET_SIZE,
    VRB_POSITION,
)
from drake_vrb.math.ports import vector_view
from drake_vrb.monitoring.operator_feedback import LiveStatus, lowest_margin_quads, quad_margins
from drake_vrb.monitoring.scene import quad_colors, quad_edges, vrb_pose
from drake_vrb.monitoring.scene_writer import Frame, LiveChannel, ReplayChannel, SceneWriter
from drake_vrb.monitoring.static_html import (
    private_meshcat,
    static_html_commands,
    static_html_paths,
    write_static_html,
)
from drake_vrb.monitoring.view_plan import FEEDBACK_RATE, VisualizationConfig, choose_view
from drake_vrb.vrb.sources import stick_velocity_command

__all__ = ["SwarmVisualizer", "private_meshcat", "quad_colors", "quad_edges", "static_html_commands",
           "static_html_paths", "write_static_html"]

HIGHLIGHT_PERIOD = 1.0  # s between re-choices of the lowest-margin quads drawn in full geometry
TRAIL_PERIOD, TRAIL_REDRAW = 0.125, 1.0  # s between trail samples, and between live redraws


class SwarmVisualizer(LeafSystem):
    """Draws N quadrotors, the obstacles, formation edges and the operator's feedback in
    Meshcat, and records the replay.

    .. pydrake_system::

        name: SwarmVisualizer
        input_ports:
        - state
        - vrb_jet (optional)
        - formation_index (optional)
        - slot_assignment (optional)
        - formation_request (optional)
        - filtered_command (optional)
        - input_status (optional)
        - safety_margin (optional)
        - obstacle_motion (with moving obstacles)

    Input ports (all but ``state`` may stay unconnected):

    * ``state`` (12N): Drake QuadrotorPlant states, quad-major (world frame);
    * ``vrb_jet`` (30): the VRB jet; poses the VRB frame (everything in VRB coordinates);
    * ``formation_index`` (1) and ``slot_assignment`` (N): the FormationPlanner's outputs; with
      ``library`` they choose the edges drawn (formation edges join slots) and the status;
    * ``formation_request`` (2): the operator's ``[request_id, formation_index]``;
    * ``filtered_command`` (8): the stick filter's output; with ``vrb_dynamics`` it gives the
      commanded velocity (``vrb.sources.stick_velocity_command``);
    * ``input_status`` (3): a live source's ``[fresh, seconds since valid input, rejected]``;
    * ``safety_margin`` (N): per-quad margins (m) from a safety layer; unconnected, the margin
      is computed from the state and the obstacles (``operator_feedback.quad_margins``).

    Args:
        meshcat: the live ``pydrake.geometry.Meshcat`` (or a private one for headless runs).
        num_quads: N.
        params: ``QuadrotorParams`` (``arm_length`` scales the geometry, ``radius`` the margins).
        obstacles: a World (``geometry.world``), or ``(K, 3)`` rows ``[x, y, radius]`` (m) of
            vertical cylinders drawn ``obstacle_height`` tall from z = 0; or None.
        scene_graph, moving_frames: the SceneGraph that holds the obstacles and the flight volume
            (its illustration is drawn) and the frame ids of the movers, posed from the
            ``obstacle_motion`` input (``geometry.scene``); or None.
        config: ``view_plan.VisualizationConfig`` (the scenario's ``visualization``);
            ``period`` and ``trails`` override its fields when given.
        library: the ``FormationLibrary`` flown (names, slots and edges), or None.
        edges: fixed ``(E, 2)`` quad pairs to draw when there is no library (:meth:`set_edges`).
        transformation_duration: s a transformation takes (status line), or None.
        vrb_dynamics: ``VrbDynamicsParams`` (the commanded velocity), or None.
        camera: ``(camera_in_world, target_in_world)`` set on the live view and the replay.
        show_vrb: draw the VRB triad and the velocity arrows.
        prefix: Meshcat path prefix.
        triad_length: m (default: 15 % of the largest formation's extent, at least 0.5).

    Cost on the simulation side, live view and replay together (``benchmarks/bench_live_view.py``
    on the 2-core development machine): 10-20 ms of Python per simulated second for N = 5 to
    1000, 50-75 ms at N = 5000 (mostly the margins' KD-tree and the cloud snapshots).
    """

    def __init__(self, meshcat, num_quads, params, obstacles=None, *, config=None, library=None,
                 edges=None, transformation_duration=None, vrb_dynamics=None, camera=None,
                 show_vrb=True, prefix="drake_vrb", triad_length=None, obstacle_height=3.0,
                 period=None, trails=None, scene_graph=None, moving_frames=None):
        super().__init__()
        n = self.num_quads = check_num_quads(num_quads, "SwarmVisualizer")
        config = VisualizationConfig() if config is None else config
        overrides = {k: v for k, v in (("period", period), ("trails", trails)) if v is not None}
        self.config = dataclasses.replace(config, **overrides)
        self.period = self.config.period
        self.meshcat = meshcat
        self.params = params
        self.prefix = prefix.strip("/")
        world = as_world(obstacles)
        self.obstacles = world.cylinders
        self._shapes = world.general_table if len(world.general_table) else None
        self._drawings = None if scene_graph is None else illustrated(scene_graph.model_inspector())
        frames = list(moving_frames or [])
        self._moving_drawings = [(k, frames.index(frame), pose) for k, (_, _, pose, frame, _) in
                                 enumerate(self._drawings or []) if frame in frames]
        self.library = library
        self.vrb_dynamics = vrb_dynamics
        self.show_vrb = bool(show_vrb)
        self.transformation_duration = transformation_duration
        self._obstacle_height = float(obstacle_height)
        self._camera = camera
        self._fixed_edges = np.zeros((0, 2), dtype=int)
        if edges is not None:
            self.set_edges(edges)
        draw_edges = self.config.edges and library is not None
        max_edges = max((len(library[name].edges) for name in library.names), default=0) if draw_edges \
            else len(self._fixed_edges)
        self.plan = choose_view(self.config, n, max_edges, params.arm_length)
        self._draw_edges = draw_edges
        extent = max((float(np.abs(library[name].positions).max()) for name in library.names), default=1.0) \
            if library is not None else 1.0
        max_speed = vrb_dynamics.max_speed if vrb_dynamics is not None and vrb_dynamics.max_speed > 0 else 1.0
        self._arrow_scale = max(1.0, 0.5 * extent) / max_speed  # full stick: half the formation's size
        self._triad_length = max(0.5, 0.15 * extent) if triad_length is None else float(triad_length)

        self._state_port = self.DeclareVectorInputPort("state", STATE_SIZE * n)
        self._vrb_port = self.DeclareVectorInputPort("vrb_jet", VRB_JET_SIZE)
        self._formation_port = self.DeclareVectorInputPort("formation_index", 1)
        self._assignment_port = self.DeclareVectorInputPort("slot_assignment", n)
        self._request_port = self.DeclareVectorInputPort("formation_request", FORMATION_REQUEST_SIZE)
        self._command_port = self.DeclareVectorInputPort("filtered_command", FILTERED_COMMAND_SIZE)
        self._input_status_port = self.DeclareVectorInputPort("input_status", 3)
        self._margin_port = self.DeclareVectorInputPort("safety_margin", n)
        self._obstacle_port = (self.DeclareVectorInputPort("obstacle_motion", MOTION_SIZE * len(frames))
                               if frames else None)
        self.DeclarePeriodicPublishEvent(self.period, 0.0, self._publish)
        self.DeclareForcedPublishEvent(self._publish)

        self.clock = time.monotonic
        self.num_publishes = 0
        self._recorder = None  # the Meshcat the replay is drawn into, while recording
        self._private_recorder = None
        self._replay = None
        self._live_enabled = True
        self.replay_stats = None
        self._edges_cache = (None, self._fixed_edges)
        self._formation_change = (None, None, -math.inf)  # (formation, previous, time of change)
        self._margins = (-math.inf, None)
        self._highlight = (-math.inf, np.asarray(self.config.highlight[:self.plan.num_highlighted], dtype=int))
        self.trail_quads = (np.arange(n) if self.plan.full else np.asarray(self.config.highlight, dtype=int)) \
            if self.config.trails else np.zeros(0, dtype=int)
        self._trail_points = []
        self._trail_next = (-math.inf, -math.inf)
        self._live = self._writer(LiveChannel(meshcat))
        self._live.build(meshcat, self.obstacles, self._obstacle_height, camera, self._drawings)
        names = library.names if library is not None else []
        self._status = LiveStatus(meshcat, names, transformation_duration, self.config.low_margin,
                                  f"View: {self.plan.representation}, {n} quads")

    def _writer(self, channel):
        formations = [self.library[name].positions for name in self.library.names] if self.library else []
        return SceneWriter(self.plan, channel, self.params.arm_length, formations, self._arrow_scale,
                           self._triad_length, self.prefix, self.show_vrb)

    def get_state_input_port(self):
        return self._state_port

    def get_vrb_jet_input_port(self):
        return self._vrb_port

    def get_formation_index_input_port(self):
        return self._formation_port

    def get_slot_assignment_input_port(self):
        return self._assignment_port

    def get_formation_request_input_port(self):
        return self._request_port

    def get_filtered_command_input_port(self):
        return self._command_port

    def get_input_status_input_port(self):
        return self._input_status_port

    def get_obstacle_motion_input_port(self):
        return self._obstacle_port

    def get_safety_margin_input_port(self):
        return self._margin_port

    def set_edges(self, edges):
        """Fixed formation edges ``(E, 2)`` (quad index pairs), drawn when no library is given."""
        edges = np.asarray(edges, dtype=int).reshape(-1, 2) if np.size(edges) else np.zeros((0, 2), int)
        if np.size(edges) and (edges.min() < 0 or edges.max() >= self.num_quads):
            raise ValueError(f"edges: quad indices must be in [0, {self.num_quads - 1}], "
                             f"got range [{edges.min()}, {edges.max()}]")
        if np.any(edges[:, 0] == edges[:, 1]):
            raise ValueError("edges: an edge joins a quad to itself")
        self._fixed_edges = edges
        self._edges_cache = (("fixed", edges.tobytes()), edges)

    def set_target_realtime_rate(self, rate):
        """The simulator's target real-time rate (0: as fast as possible); below 95 % of it
        the live view warns that the simulation falls behind."""
        self._status.target_rate = float(rate)

    def describe(self):
        """The representation and its rates, one paragraph (printed by ``drake-vrb``)."""
        return self.plan.describe()

    # ---- publishing ------------------------------------------------------------------------

    def _optional(self, port, context):
        return port.Eval(context) if port.HasValue(context) else None

    def _publish(self, context):
        state = vector_view(self._state_port, context).reshape(self.num_quads, STATE_SIZE).copy()  # (frames keep it)
        formation = self._optional(self._formation_port, context)
        self.draw(state[:, POSITION], state[:, RPY], context.get_time(),
                  vrb=self._optional(self._vrb_port, context) if self.show_vrb else None,
                  formation=None if formation is None else int(round(formation[0])),
                  assignment=self._optional(self._assignment_port, context),
                  request=self._optional(self._request_port, context),
                  filtered_command=self._optional(self._command_port, context),
                  input_status=self._optional(self._input_status_port, context),
                  margins=self._optional(self._margin_port, context),
                  obstacle_motion=None if self._obstacle_port is None else self._optional(self._obstacle_port, context))

    def draw(self, positions, euler, time, *, vrb=None, formation=None, assignment=None, request=None,
             filtered_command=None, input_status=None, margins=None, obstacle_motion=None):
        """Draw one frame at simulated ``time`` (s): live, and into the replay while recording.

        Args:
            positions, euler: ``(N, 3)`` world positions (m) and ZYX ``[roll, pitch, yaw]``.
            vrb: 30-vector / ``(2, 5, 3)`` VRB jet, or None.
            formation, assignment: the planner's formation index and ``(N,)`` slot of each quad.
            request: ``[request_id, formation_index]``; filtered_command: ``(8,)``;
            input_status: ``(3,)``; margins: ``(N,)`` m; obstacle_motion: the moving
            obstacles' ``(12 M,)`` -- each optional (see the ports).
        """
        self.num_publishes += 1
        frame = self._frame(positions, euler, float(time), vrb, formation, assignment, request,
                            filtered_command, input_status, margins)
        if self._moving_drawings and obstacle_motion is not None:
            motion = np.asarray(obstacle_motion, float).reshape(-1, MOTION_SIZE)
            frame.obstacle_poses = [(k, frame_pose(motion[m]).multiply(pose)) for k, m, pose in self._moving_drawings]
        if self._replay is not None:
            self._replay.draw(frame, frame.time)
        if self._live_enabled:
            now = self.clock()
            self._live.draw(frame, now)
            self._status.update(frame, now)
        if len(self.trail_quads):
            self._sample_trails(frame)

    def _frame(self, positions, euler, t, vrb, formation, assignment, request, filtered_command,
               input_status, margins):
        pose = vrb_pose(vrb)
        vrb_velocity = command = None
        if pose is not None:
            jet = np.asarray(vrb, dtype=float).reshape(2, 5, 3)
            vrb_velocity = jet[VRB_POSITION, 1].copy()
            if filtered_command is not None and self.vrb_dynamics is not None:
                yaw = math.atan2(pose[0][1, 0], pose[0][0, 0])
                command = stick_velocity_command(filtered_command, yaw, self.vrb_dynamics)[:3]
        edges_key, edges = self._edges_cache
        if self._draw_edges and formation is not None and assignment is not None:
            key = (formation, np.asarray(assignment).round().astype(int).tobytes())
            if key != edges_key and 0 <= formation < len(self.library):
                edges = quad_edges(self.library[formation].edges, np.frombuffer(key[1], dtype=int))
                self._edges_cache = (key, edges)
                edges_key = key
        requested = None
        if request is not None and np.all(np.isfinite(request)) and request[REQUEST_ID] > 0:
            requested = int(round(request[REQUESTED_FORMATION]))
        ghost = self._ghost(formation, requested, t)
        positions = np.asarray(positions, dtype=float)
        frame = Frame(t, positions, euler, vrb=pose, vrb_velocity=vrb_velocity, command_velocity=command,
                      edges=edges, edges_key=edges_key, formation=formation, requested=requested,
                      ghost=ghost, input_status=None if input_status is None else np.asarray(input_status),
                      margins_fn=lambda: self._margins_at(t, positions, margins),
                      low_margin=self.config.low_margin)
        frame.highlighted = self._highlighted(frame)
        return frame

    def _ghost(self, formation, requested, t):
        """The formation whose slots are drawn: a requested one not yet accepted, else the one
        being transformed into (for ``transformation_duration`` after the planner switched, if
        that is known)."""
        current, previous, since = self._formation_change
        if formation != current:
            self._formation_change = (formation, current, t)
            current, previous, since = self._formation_change
        if requested is not None and requested != formation:
            return requested
        if (previous is not None and formation is not None and self.transformation_duration is not None
                and t - since < self.transformation_duration):
            return formation
        return None

    def _margins_at(self, t, positions, given):
        """Per-quad margins: the input if connected, else computed at most at FEEDBACK_RATE
        (a KD-tree query, about 2 ms at N = 5000) and reused in between."""
        if given is not None:
            return np.asarray(given, dtype=float)
        last, margins = self._margins
        if margins is None or t - last >= 1.0 / FEEDBACK_RATE - 1e-9 or t < last:
            margins = quad_margins(positions, self.obstacles, self.params.radius, self._shapes)
            self._margins = (t, margins)
        return margins

    def _highlighted(self, frame):
        last, quads = self._highlight
        if self.plan.full or self.config.highlight or not self.plan.num_highlighted:
            return quads
        if frame.time - last >= HIGHLIGHT_PERIOD - 1e-9 or frame.time < last:
            quads = lowest_margin_quads(frame.margins, self.plan.num_highlighted)
            self._highlight = (frame.time, quads)
        return quads

    def _sample_trails(self, frame):
        next_sample, next_redraw = self._trail_next
        if frame.time >= next_sample - 1e-9:
            self._trail_points.append(frame.positions[self.trail_quads].copy())
            next_sample = frame.time + TRAIL_PERIOD
        if self._live_enabled and frame.time >= next_redraw - 1e-9:
            self.draw_trails(self.meshcat)
            next_redraw = frame.time + TRAIL_REDRAW
        self._trail_next = (next_sample, next_redraw)

    def draw_trails(self, meshcat=None):
        """(Re)draw the trails of the full-geometry quads from the samples so far (static
        lines: Meshcat cannot animate lines, so a replay shows the complete trails)."""
        meshcat = self.meshcat if meshcat is None else meshcat
        if len(self._trail_points) < 2:
            return
        points = np.array(self._trail_points)  # (M, T, 3)
        colors = quad_colors(self.num_quads)
        for column, i in enumerate(self.trail_quads):
            trail = points[:, column][np.all(np.isfinite(points[:, column]), axis=1)]
            if len(trail) >= 2:
                meshcat.SetLine(f"{self.prefix}/trails/{i}", trail.T, 1.5, Rgba(*colors[i]))

    def clear_trails(self):
        """Forget the trail samples and delete the drawn trails."""
        self._trail_points = []
        self.meshcat.Delete(f"{self.prefix}/trails")

    @property
    def num_skipped_poses(self):
        """Poses not drawn live because a quad's state was not finite."""
        return self._live.skipped_poses

    def live_stats(self):
        """Counts of the live view: frames, shape updates sent and deferred, messages and
        object bytes sent (estimated), status-line updates and warning tints."""
        stats = self._live.stats()
        stats.update(messages=self._live.channel.messages, bytes=self._live.channel.bytes,
                     status_updates=self._status.panel.updates, warning_tints=self._status.tints)
        return stats

    # ---- recording -------------------------------------------------------------------------

    def start_recording(self, frames_per_second=None, live=True, reset=True):
        """Start recording the replay; frames drawn from now on are keyed at their simulated
        time.

        Args:
            frames_per_second: the replay's frame grid (default ``1 / period``).
            live: keep drawing the live view meanwhile (into a private Meshcat the replay is
                recorded in). False records into ``meshcat`` itself and stops live drawing
                (headless runs: cheaper).
            reset: discard what was recorded before.
        """
        fps = 1.0 / self.period if frames_per_second is None else float(frames_per_second)
        if live:
            if self._private_recorder is None:
                self._private_recorder = private_meshcat()
            recorder = self._private_recorder
        else:
            recorder = self.meshcat
            for path in (self._live.cloud_path, self._live.edges_path):
                recorder.Delete(path)  # live-only objects must not show in the replay
        if reset or self._replay is None:
            recorder.DeleteRecording()
            if recorder is not self.meshcat:
                recorder.Delete(self.prefix)
            recorder.StartRecording(frames_per_second=fps, set_visualizations_while_recording=False)
            self._replay = self._writer(ReplayChannel(recorder, 1.0 / fps))
            self._replay.build(recorder, self.obstacles, self._obstacle_height, self._camera, self._drawings)
        else:
            recorder.StartRecording(frames_per_second=fps, set_visualizations_while_recording=False)
        self._recorder = recorder
        self._live_enabled = bool(live)

    def finish_recording(self, html_path=None):
        """Stop recording and (if ``html_path``) write the self-contained replay. Returns the
        path written or None; ``replay_stats`` then holds the replay's counters and size."""
        if self._recorder is None:
            raise RuntimeError("SwarmVisualizer.finish_recording: no recording was started")
        recorder, replay = self._recorder, self._replay
        recorder.StopRecording()
        recorder.PublishRecording()
        if len(self.trail_quads):
            self.draw_trails(recorder)
            self.draw_trails(self.meshcat)
        self.replay_stats = dict(replay.stats(), plan=self.plan.representation,
                                 estimated_shape_bytes=replay.channel.bytes)
        self._recorder, self._replay, self._live_enabled = None, None, True
        if html_path is None:
            return None
        path = write_static_html(recorder, html_path)
        self.replay_stats["html_bytes"] = path.stat().st_size
        return path
