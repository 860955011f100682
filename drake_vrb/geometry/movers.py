"""Moving obstacles: a person walking across the room, a gate that swings, another aircraft.

A moving obstacle is one of the shapes (:mod:`drake_vrb.geometry.config`) whose frame M follows
scripted keyframes (a C2 cubic through them, at rest at both ends) or a live feed (e.g. another
aircraft over MAVLink, :mod:`drake_vrb.mavlink.obstacle_feed`), with a declared bound on the
speed and on the acceleration of any of its points. :class:`MovingObstacles` samples every mover
each tick; the fields and the safety layer read its ``obstacle_motion`` and hold each mover's
table row at the swept set of everything it can reach within the safety layer's horizon
(:func:`drake_vrb.geometry.shapes.set_motion`). A mover that moves faster than its declared
bound, or a live one that goes silent, is counted (``obstacle_status``): the layer goes on with
what it has, never silently.
"""

import dataclasses

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.geometry import FramePoseVector
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.systems.framework import LeafSystem
from pydrake.trajectories import PiecewisePolynomial

from drake_vrb.geometry.shapes import ORIGIN, ROTATION, set_motion
from drake_vrb.math.checks import check_positive
from drake_vrb.math.ports import vector_view
from drake_vrb.math.rotations import rotation_from_rpy

MOTION_SIZE = 12        # per mover: p_WM (3), rpy (3), velocity (3), acceleration (3)
STATUS_SIZE = 4         # per mover: seen (1/0), seconds since its pose, bound violations so far, extra reach (m)
PARKED = 1.0e7          # m: where a mover not seen yet is held (beyond every reach)
POSITION, RPY, VELOCITY, ACCELERATION = slice(0, 3), slice(3, 6), slice(6, 9), slice(9, 12)
SEEN, AGE, VIOLATIONS, EXTRA_REACH = range(STATUS_SIZE)
LIVE_MESSAGES = ("GLOBAL_POSITION_INT", "ADSB_VEHICLE", "LOCAL_POSITION_NED")


@dataclasses.dataclass
class MotionKeyframe:
    """A pose of the mover's frame: ``time`` (s), ``position`` [x, y, z] (world, m) and ``rpy``
    [roll, pitch, yaw] (rad, ZYX; default level)."""

    time: float = 0.0
    position: list[float] = dataclasses.field(default_factory=list)
    rpy: list[float] = dataclasses.field(default_factory=list)


@dataclasses.dataclass
class LiveFeed:
    """A mover fed live over MAVLink: ``endpoint`` (a connection string, loopback unless you
    name another host, e.g. ``udpin:127.0.0.1:14650``), the sender's ``system_id``, the
    ``message`` (``GLOBAL_POSITION_INT``, ``ADSB_VEHICLE`` or ``LOCAL_POSITION_NED``), the
    ``origin`` [lat, lon, alt] of the world frame for geodetic messages, and ``timeout`` (s)
    after which a silent feed is counted as stale."""

    endpoint: str = ""
    system_id: int = 0
    message: str = "GLOBAL_POSITION_INT"
    origin: list[float] = dataclasses.field(default_factory=list)
    timeout: float = 1.0


@dataclasses.dataclass
class ObstacleMotion:
    """How an obstacle moves (``obstacles[].motion``): scripted ``keyframes`` or a ``live``
    feed, and the declared bounds ``max_speed`` (m/s) and ``max_acceleration`` (m/s^2) of any of
    its points, which the safety layer's guarantee rests on; ``planar``: it moves only
    horizontally (a person, a ground vehicle), so it reaches no higher than it is."""

    keyframes: list[MotionKeyframe] = dataclasses.field(default_factory=list)
    live: LiveFeed = dataclasses.field(default_factory=LiveFeed)
    max_speed: float = 0.0
    max_acceleration: float = 0.0
    planar: bool = False

    @property
    def given(self):
        return bool(self.keyframes) or bool(self.live.endpoint)


def keyframe_trajectory(keyframes, where):
    """``(position, rpy)`` PiecewisePolynomials (C2 cubics through the keyframes, zero velocity
    at both ends) of a mover's keyframes; ValueError naming ``where``."""
    times = np.array([k.time for k in keyframes], float)
    if len(times) < 2 or np.any(np.diff(times) <= 0):
        raise ValueError(f"{where}.keyframes: expected at least 2 keyframes at increasing times")
    positions, angles = [], []
    for i, k in enumerate(keyframes):
        if len(k.position) != 3:
            raise ValueError(f"{where}.keyframes[{i}].position: expected [x, y, z], got {k.position}")
        if k.rpy and len(k.rpy) != 3:
            raise ValueError(f"{where}.keyframes[{i}].rpy: expected [roll, pitch, yaw], got {k.rpy}")
        positions.append(k.position)
        angles.append(k.rpy or [0.0, 0.0, 0.0])
    zero = np.zeros(3)
    return tuple(PiecewisePolynomial.CubicWithContinuousSecondDerivatives(times, np.array(v, float).T, zero, zero)
                 for v in (positions, angles))


def angular_velocity(rpy, rpy_dot):
    """World angular velocity of ZYX Euler angles ``rpy`` with rates ``rpy_dot``."""
    roll, pitch, yaw = rpy
    return np.array([np.cos(yaw) * np.cos(pitch) * rpy_dot[0] - np.sin(yaw) * rpy_dot[1],
                     np.sin(yaw) * np.cos(pitch) * rpy_dot[0] + np.cos(yaw) * rpy_dot[1],
                     -np.sin(pitch) * rpy_dot[0] + rpy_dot[2]])


@dataclasses.dataclass(frozen=True)
class MovingRow:
    """How a moving table row is held from its ``obstacle_motion``: the shape's orientation in
    its moving frame ``R_MO`` ``(3, 3)``; whether its measured acceleration is its nominal one
    (``measured_acceleration``; else it is taken as 0); ``acceleration_error`` (m/s^2), the most
    its acceleration departs from that over the horizon; ``max_speed`` (m/s, inf: none), the
    most any of its points moves; ``planar``: it moves only horizontally."""

    R_MO: np.ndarray
    measured_acceleration: bool
    acceleration_error: float
    max_speed: float = np.inf
    planar: bool = False


@dataclasses.dataclass(frozen=True)
class Mover:
    """One moving obstacle, resolved: its ``spec`` (the shape, ``R_WO`` its orientation in the
    mover's frame M), its ``motion``, the scripted ``trajectory`` ``(position, rpy)`` or None, and
    a live ``feed`` (an object with ``poll(now) -> (position, rpy, velocity) or None``) or None."""

    spec: object
    motion: ObstacleMotion
    trajectory: tuple = None
    feed: object = None

    def __reduce__(self):
        # Drake's PiecewisePolynomial does not pickle (a sweep ships scenarios to its workers):
        # a scripted trajectory is rebuilt from the keyframes, which determine it.
        scripted = self.trajectory is not None
        return _unpickled_mover, (self.spec, self.motion, scripted, self.feed)

    def moving_row(self):
        return MovingRow(np.asarray(self.spec.R_WO, float), False, self.motion.max_acceleration, self.motion.max_speed,
                         self.motion.planar)

    def scripted_motion(self, t):
        """``(MOTION_SIZE,)`` at time t from the keyframes (held at the ends)."""
        position, rpy = self.trajectory
        t = min(max(t, position.start_time()), position.end_time())
        out = np.empty(MOTION_SIZE)
        out[POSITION], out[RPY] = position.value(t)[:, 0], rpy.value(t)[:, 0]
        out[VELOCITY] = position.EvalDerivative(t, 1)[:, 0]
        out[ACCELERATION] = position.EvalDerivative(t, 2)[:, 0]
        return out


def _unpickled_mover(spec, motion, scripted, feed):
    return Mover(spec, motion, keyframe_trajectory(motion.keyframes, "obstacles[]") if scripted else None, feed)


def peak_speed(mover, radius, samples=400):
    """m/s: the fastest any point of a scripted mover moves over its keyframes."""
    position, rpy = mover.trajectory
    times = np.linspace(position.start_time(), position.end_time(), samples)
    return max(float(np.linalg.norm(position.EvalDerivative(t, 1)[:, 0])
                     + radius * np.linalg.norm(angular_velocity(rpy.value(t)[:, 0], rpy.EvalDerivative(t, 1)[:, 0])))
               for t in times)


class MovingObstacles(LeafSystem):
    """Samples the moving obstacles every ``period`` (module docstring).

    .. pydrake_system::

        name: MovingObstacles
        output_ports:
        - obstacle_motion
        - obstacle_status
        - geometry_pose

    ``obstacle_motion`` (12 M): per mover its frame's position (world, m), ZYX angles (rad),
    velocity (m/s) and acceleration (m/s^2) at the last tick; a mover not seen yet is parked at
    ``PARKED`` m. ``obstacle_status`` (4 M): per mover seen (1/0), seconds since its last pose,
    the ticks so far at which it moved faster than its declared ``max_speed``, and an extra
    reach (m) its source knows of beyond its bounds (0 here; a failed quad's keep-out uses it).
    ``geometry_pose``: the movers' frames for SceneGraph (``frame_ids``, one per mover, from
    ``geometry.scene.register_movers``; empty without them).

    Args:
        movers: the :class:`Mover` list.
        period: s, the tick (the safety layer's).
        radii: ``(M,)`` m, each shape's bounding radius (for the speed of its points).
        frame_ids: SceneGraph frame ids of the movers, or None.
    """

    def __init__(self, movers, period, radii, frame_ids=None):
        super().__init__()
        self.movers = list(movers)
        self.period = check_positive(period, "MovingObstacles period")
        self.radii = np.asarray(radii, float)
        self.frame_ids = list(frame_ids or [])
        M = len(self.movers)
        initial = np.zeros((M, MOTION_SIZE))
        status = np.zeros((M, STATUS_SIZE))
        for k, mover in enumerate(self.movers):
            if mover.trajectory is not None:
                initial[k] = mover.scripted_motion(0.0)
                status[k, SEEN] = 1.0
            else:
                initial[k, POSITION] = PARKED
        self._motion_index = self.DeclareDiscreteState(initial.reshape(-1))
        self._status_index = self.DeclareDiscreteState(status.reshape(-1))
        self.DeclarePeriodicDiscreteUpdateEvent(self.period, 0.0, self._update)
        self._motion_port = self.DeclareStateOutputPort("obstacle_motion", self._motion_index)
        self._status_port = self.DeclareStateOutputPort("obstacle_status", self._status_index)
        self._pose_port = self.DeclareAbstractOutputPort(
            "geometry_pose", lambda: AbstractValue.Make(FramePoseVector()), self._calc_poses,
            prerequisites_of_calc={self.discrete_state_ticket(self._motion_index)})

    def get_obstacle_motion_output_port(self):
        return self._motion_port

    def get_obstacle_status_output_port(self):
        return self._status_port

    def get_geometry_pose_output_port(self):
        return self._pose_port

    def _update(self, context, discrete_state):
        t = context.get_time()
        M = len(self.movers)
        motion = context.get_discrete_state(self._motion_index).get_value().reshape(M, MOTION_SIZE).copy()
        status = context.get_discrete_state(self._status_index).get_value().reshape(M, STATUS_SIZE).copy()
        for k, mover in enumerate(self.movers):
            before = motion[k].copy()
            if mover.trajectory is not None:
                motion[k] = mover.scripted_motion(t)
                status[k, AGE] = 0.0
            else:
                fresh = mover.feed.poll(t)
                if fresh is None:
                    status[k, AGE] += self.period if status[k, SEEN] else 0.0
                    continue
                position, rpy, velocity = fresh
                motion[k, POSITION], motion[k, RPY], motion[k, VELOCITY] = position, rpy, velocity
                motion[k, ACCELERATION] = 0.0
                if not status[k, SEEN]:
                    status[k, SEEN], status[k, AGE] = 1.0, 0.0
                    continue
                status[k, AGE] = 0.0
            moved = np.linalg.norm(motion[k, POSITION] - before[POSITION])
            turned = np.linalg.norm(np.angle(np.exp(1j * (motion[k, RPY] - before[RPY]))))
            # (1 % and 1 mm of slack: the keyframes' own speed is checked exactly at load)
            if moved + self.radii[k] * turned > 1.01 * mover.motion.max_speed * self.period + 1e-3:
                status[k, VIOLATIONS] += 1.0
        discrete_state.get_mutable_vector(self._motion_index).set_value(motion.reshape(-1))
        discrete_state.get_mutable_vector(self._status_index).set_value(status.reshape(-1))

    def _calc_poses(self, context, output):
        motion = context.get_discrete_state(self._motion_index).get_value().reshape(-1, MOTION_SIZE)
        poses = FramePoseVector()
        for frame, m in zip(self.frame_ids, motion):
            poses.set_value(frame, frame_pose(m))
        output.set_value(poses)


def frame_pose(motion):
    """X_WM (RigidTransform) of one mover's ``obstacle_motion`` entry ``(12,)``."""
    return RigidTransform(RotationMatrix(rotation_from_rpy(np.asarray(motion[RPY], float)[None])[0]), motion[POSITION])


def place_moving_rows(rows, first, moving, motion, status, horizon, period, swept=True):
    """Write the moving rows of a table (``first`` onwards; ``moving`` their MovingRows) for
    ``motion`` ``(M, 12)`` and ``status`` ``(M, 4)``: each shape at its frame's pose and, if
    ``swept``, its motion over ``horizon`` plus what it may have done since its last pose (its
    age) and until the tick's end: its velocity, its nominal acceleration with the error bound
    and the status' extra reach, every point within ``max_speed`` of where it is. Rows not seen
    yet stay parked."""
    for k, row_kind in enumerate(moving):
        row, m = first + k, motion[k]
        if not status[k, SEEN]:
            rows[row, ORIGIN:ORIGIN + 3] = PARKED
            continue
        R_WM = rotation_from_rpy(m[RPY][None])[0]
        rows[row, ORIGIN:ORIGIN + 3] = m[POSITION]
        rows[row, ROTATION:ROTATION + 9] = (R_WM @ row_kind.R_MO).reshape(9)
        if swept:
            T = horizon + status[k, AGE] + period
            nominal = m[ACCELERATION] if row_kind.measured_acceleration else np.zeros(3)
            spread = 0.5 * row_kind.acceleration_error * T * T + status[k, EXTRA_REACH]
            set_motion(rows, row, m[VELOCITY], nominal, T, spread=spread,
                       cap=row_kind.max_speed * T + status[k, EXTRA_REACH], planar=row_kind.planar)
    return rows


class MovingRowInputs:
    """The ``obstacle_motion`` (12 M) and ``obstacle_status`` (4 M) input ports a system
    declares to hold the moving rows of its ``table`` (from row ``first``; ``moving`` their
    MovingRows): :meth:`table` gives the table of the context's inputs (swept over
    ``horizon`` + ``period`` if ``swept``). ``motion_port`` and ``status_port`` are None without
    moving rows (nothing is declared)."""

    def __init__(self, system, table, moving, first, horizon=0.0, period=0.0, swept=True):
        self.base, self.moving, self.first = table, list(moving), first
        self.horizon, self.period, self.swept = horizon, period, swept
        self.motion_port = self.status_port = None
        self._placed = (None, None)   # (the inputs, the table placed from them): inputs rarely change
        if self.moving:
            M = len(self.moving)
            self.motion_port = system.DeclareVectorInputPort("obstacle_motion", MOTION_SIZE * M)
            self.status_port = system.DeclareVectorInputPort("obstacle_status", STATUS_SIZE * M)

    def tickets(self):
        return {self.motion_port.ticket(), self.status_port.ticket()} if self.moving else set()

    def arrays(self, context):
        """``(motion (M, 12), status (M, 3))`` of the context's inputs (read-only views)."""
        M = len(self.moving)
        return (vector_view(self.motion_port, context).reshape(M, MOTION_SIZE),
                vector_view(self.status_port, context).reshape(M, STATUS_SIZE))

    def table(self, context):
        if not self.moving:
            return self.base
        motion, status = self.arrays(context)
        key = motion.tobytes() + status.tobytes()
        if key != self._placed[0]:
            rows = place_moving_rows(self.base.rows.copy(), self.first, self.moving, motion, status, self.horizon,
                                     self.period, self.swept)
            self._placed = (key, self.base.with_rows(rows))
        return self._placed[1]
