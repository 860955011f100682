"""Seeded random operator sessions: random sticks, random formation requests and cylinders placed
on the path the VRB actually flies -- inputs nobody tuned for, to measure safety on.

:func:`random_session` turns a base ``Scenario`` (data) and a seed into a new ``Scenario``:

1. a joystick script of random stick samples (each in [-1, 1]; ``full_stick`` sessions hold
   the pitch stick fully forward), held or ramped between samples;
2. formation requests of random formations at random times;
3. a dry run of the VRB alone (stick filter and virtual dynamics, no obstacles) gives the path
   the operator's input flies; cylinders of random radii are placed ON that path (their axes
   within the formation's half-width of it), where the swarm will arrive after the start, and
   never where the initial formation stands.

The obstacles then change the flight (V1 slows and steers the VRB), so the swarm meets them
while the operator pushes on -- the case a safety layer must hold for. Beyond the paper's
cylinders a session may also place random boxes and spheres on the path, send movers across it
(a person walking or another aircraft, with the bounds they keep declared), fail random quads at
random times, hold the throttle fully down, or fence the path in (a fence and a ceiling the
sticks push into).
"""

import dataclasses

import numpy as np
from pydrake.common.yaml import yaml_dump_typed
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import LogVectorOutput

from drake_vrb.faults.config import KINDS as FAULT_KINDS
from drake_vrb.faults.config import Fault
from drake_vrb.geometry.config import obstacle_spec
from drake_vrb.geometry.flight_volume import FenceZone, FlightVolume
from drake_vrb.geometry.movers import MotionKeyframe, Mover, ObstacleMotion, keyframe_trajectory, peak_speed
from drake_vrb.math.layouts import VRB_POSITION
from drake_vrb.operator_input.scripted import FormationRequest, OperatorScript, ScriptedOperator
from drake_vrb.operator_input.stick_filter import JoystickFilter
from drake_vrb.scenario import Obstacle, Scenario, resolve_path
from drake_vrb.vrb.sources import VrbTeleopSource


@dataclasses.dataclass
class SessionParams:
    """How random a session is.

    Attributes:
        duration: s simulated.
        stick_period: s between random stick samples.
        throttle: largest |throttle| (the altitude changes slowly; 0 flies level).
        interpolation: ``hold`` (steps, as a live session records) or ``linear``.
        full_stick: hold pitch at +1 (full stick forward) for the whole session; the cylinders
            are then straight ahead.
        num_requests: (min, max) formation requests.
        num_cylinders: (min, max) cylinders placed on the flown path.
        radius: (min, max) cylinder radius, m.
        start_clearance: m, no cylinder within this distance of the initial formation.
        earliest: s, cylinders sit where the dry-run VRB is after this time.
        num_shapes: (min, max) random boxes and spheres placed on the path like the cylinders.
        num_movers: (min, max) movers crossing the path (a person or another aircraft).
        num_faults: (min, max) quads failing at random times with random kinds.
        throttle_down: hold the throttle fully down (the swarm presses on the ground).
        fenced: fence the flown path in (an inclusion rectangle the path reaches past, a
            ceiling 1 m above the start's highest slot, a throttle that climbs).
    """

    duration: float = 30.0
    stick_period: float = 1.5
    throttle: float = 0.3
    interpolation: str = "hold"
    full_stick: bool = False
    num_requests: tuple = (1, 3)
    num_cylinders: tuple = (2, 4)
    radius: tuple = (0.3, 1.5)
    start_clearance: float = 1.5
    earliest: float = 3.0
    num_shapes: tuple = (0, 0)
    num_movers: tuple = (0, 0)
    num_faults: tuple = (0, 0)
    throttle_down: bool = False
    fenced: bool = False


def random_operator_script(rng, params, formation_names):
    """A random ``OperatorScript`` (sticks and formation requests) over ``params.duration``."""
    times = np.arange(0.0, params.duration, params.stick_period)
    sticks = rng.uniform(-1.0, 1.0, size=(len(times), 4))
    sticks[:, 3] *= params.throttle / 1.0
    if params.full_stick:
        sticks[:, 0] = 0.0  # straight ahead: no roll, no yaw
        sticks[:, 1] = 1.0
        sticks[:, 2] = 0.0
    if params.throttle_down:
        sticks[:, 3] = -1.0
    elif params.fenced:
        sticks[:, 3] = np.abs(sticks[:, 3]) + 0.3
    sticks[0] = 0.0  # start at rest
    joystick = [[float(t), *map(float, row)] for t, row in zip(times, sticks)]
    count = int(rng.integers(params.num_requests[0], params.num_requests[1] + 1))
    request_times = np.sort(rng.uniform(0.5, params.duration - 1.0, size=count))
    requests = [FormationRequest(time=float(t), formation=str(rng.choice(formation_names)))
                for t in request_times]
    return OperatorScript(joystick=joystick, interpolation=params.interpolation,
                          formation_requests=requests)


def dry_run_vrb_path(config, script, formation_names, period=1.0 / 32.0):
    """``(t (T,), p_WV (T, 3))``: where the VRB flies under ``script`` with no obstacles (the stick
    filter and the VRB's virtual dynamics of ``config``, nothing else)."""
    builder = DiagramBuilder()
    operator = builder.AddSystem(ScriptedOperator(script, formation_names))
    planning = config.rates.planning
    stick_filter = builder.AddSystem(JoystickFilter(planning, config.joystick.time_constant,
                                                    initial_yaw=config.initial_vrb.yaw))
    source = builder.AddSystem(VrbTeleopSource(planning, config.vrb_dynamics, None,
                                               config.initial_vrb.position, config.initial_vrb.yaw))
    builder.Connect(operator.get_operator_command_output_port(), stick_filter.get_operator_command_input_port())
    builder.Connect(stick_filter.get_filtered_command_output_port(), source.get_filtered_command_input_port())
    logger = LogVectorOutput(source.get_vrb_jet_output_port(), builder, period)
    simulator = Simulator(builder.Build())
    simulator.AdvanceTo(config.duration)
    log = logger.FindLog(simulator.get_context())
    jets = log.data().T.reshape(-1, 2, 5, 3)
    return log.sample_times(), jets[:, VRB_POSITION, 0]


def place_cylinders(rng, t, path, params, formation_radius, initial_points):
    """Cylinders ``(K, 3)`` rows ``[x, y, radius]`` on the flown ``path`` (``(T, 3)`` at times ``t``),
    their axes within ``formation_radius`` of it, none within ``params.start_clearance`` of the
    ``initial_points`` ``(N, 3)`` nor overlapping each other."""
    count = int(rng.integers(params.num_cylinders[0], params.num_cylinders[1] + 1))
    later = np.flatnonzero(t >= min(params.earliest, t[-1]))
    cylinders = []
    for _ in range(50 * count):
        if len(cylinders) == count:
            break
        k = int(rng.choice(later))
        radius = float(rng.uniform(*params.radius))
        lateral = rng.uniform(-1.0, 1.0, size=2) * (0.0 if params.full_stick else formation_radius)
        centre = path[k, :2] + lateral
        start_gap = np.hypot(*(initial_points[:, :2] - centre).T).min() - radius
        apart = all(np.hypot(*(centre - c[:2])) > radius + c[2] + 0.5 for c in cylinders)
        if start_gap >= params.start_clearance and apart:
            cylinders.append((float(centre[0]), float(centre[1]), radius))
    return np.array(cylinders, dtype=float).reshape(-1, 3)


def random_session(base, seed, params=None):
    """A ``Scenario`` like ``base`` (a ``LoadedScenario``) with a random operator session and
    cylinders on its path, deterministic in ``seed``; its formation library is named by absolute
    path, so the scenario can be written anywhere (:func:`write_scenario`)."""
    params = SessionParams() if params is None else params
    rng = np.random.default_rng(seed)
    library = base.library
    formations = str(resolve_path(base.base_dir, base.config.formations).resolve())
    config = dataclasses.replace(base.config, duration=float(params.duration), obstacles=[],
                                 formations=formations)
    script = random_operator_script(rng, params, library.names)
    config.operator = script
    t, path = dry_run_vrb_path(config, script, library.names)
    initial = library[config.initial_formation or library.names[0]].positions
    start = np.asarray(config.initial_vrb.position, dtype=float)
    yaw = config.initial_vrb.yaw
    rotation = np.array([[np.cos(yaw), -np.sin(yaw), 0.0], [np.sin(yaw), np.cos(yaw), 0.0], [0.0, 0.0, 1.0]])
    formation_radius = max(float(np.hypot(*f.positions[:, :2].T).max()) for f in library)
    cylinders = place_cylinders(rng, t, path, params, formation_radius, start + initial @ rotation.T)
    config.obstacles = [Obstacle(center=[x, y], radius=r) for x, y, r in cylinders]
    config.obstacles += place_shapes(rng, t, path, params, formation_radius, start + initial @ rotation.T)
    config.obstacles += crossing_movers(rng, t, path, params, formation_radius)
    config.faults = random_faults(rng, params, library.num_quads)
    if params.fenced:
        config.flight_volume = fence_round(path, start + initial @ rotation.T, library, config.fields.boundary_cutoff)
    return config


def place_shapes(rng, t, path, params, formation_radius, initial_points):
    """Random boxes (posed) and spheres on the flown path, at the altitude it flies at, none
    within ``start_clearance`` of the initial formation."""
    count = int(rng.integers(params.num_shapes[0], params.num_shapes[1] + 1))
    later = np.flatnonzero(t >= min(params.earliest, t[-1]))
    shapes = []
    for _ in range(50 * count):
        if len(shapes) == count:
            break
        k = int(rng.choice(later))
        centre = path[k] + np.r_[rng.uniform(-1.0, 1.0, 2) * formation_radius, rng.uniform(-0.5, 0.5)]
        size = rng.uniform(0.3, 1.6, 3)
        if np.linalg.norm(initial_points - centre, axis=1).min() - 0.5 * np.linalg.norm(size) < params.start_clearance:
            continue
        if centre[2] - 0.5 * np.linalg.norm(size) < 0.0:    # (above the ground)
            centre[2] = 0.5 * np.linalg.norm(size) + 0.05
        if rng.random() < 0.5:
            shapes.append(Obstacle(shape="box", position=centre.tolist(), size=size.tolist(),
                                   rpy=rng.uniform(-np.pi, np.pi, 3).tolist()))
        else:
            shapes.append(Obstacle(shape="sphere", position=centre.tolist(), radius=float(0.5 * size[0])))
    return shapes


def crossing_movers(rng, t, path, params, formation_radius):
    """Movers that cross the flown path where the VRB will be: a person walking (a capsule on the
    ground, planar) or another aircraft (a sphere at the path's altitude), at 0.6-1.6 m/s on a C2
    cubic, with max_speed and max_acceleration declared at 1.1 x the peaks of their own path (so
    the bounds hold)."""
    count = int(rng.integers(params.num_movers[0], params.num_movers[1] + 1))
    later = np.flatnonzero((t >= min(params.earliest + 2.0, t[-1])) & (t <= t[-1] - 2.0))
    movers = []
    for _ in range(count):
        if not later.size:
            break
        k = int(rng.choice(later))
        heading = (path[min(k + 1, len(path) - 1)] - path[max(k - 1, 0)])[:2]
        heading = heading / np.hypot(*heading) if np.hypot(*heading) > 1e-9 else np.array([1.0, 0.0])
        across = np.r_[-heading[1], heading[0], 0.0] * rng.choice([-1.0, 1.0])
        speed, reach = rng.uniform(0.6, 1.6), formation_radius + 4.0
        person = rng.random() < 0.5
        z = 0.9 if person else float(path[k, 2])
        centre = np.r_[path[k, :2] + rng.uniform(-1.0, 1.0) * formation_radius * heading, z]
        crossing = reach / speed
        frames = [MotionKeyframe(time=float(t[k] + dt), position=(centre + side * reach * across).tolist())
                  for dt, side in ((-max(crossing, 1.0), -1.0), (0.0, 0.0), (crossing, 1.0))]
        motion = ObstacleMotion(keyframes=frames, max_speed=1.0, max_acceleration=1.0, planar=person)
        obstacle = (Obstacle(shape="capsule", radius=0.25, length=1.3, motion=motion, name="person") if person
                    else Obstacle(shape="sphere", radius=float(rng.uniform(0.3, 0.6)), motion=motion, name="aircraft"))
        mover = Mover(obstacle_spec(obstacle, "obstacles[]"), motion, keyframe_trajectory(frames, "obstacles[]"))
        motion.max_speed = 1.1 * peak_speed(mover, 1.0)
        motion.max_acceleration = 1.1 * peak_acceleration(mover)
        movers.append(obstacle)
    return movers


def random_faults(rng, params, num_quads):
    """Random quads failing at random times, each of a random kind."""
    count = min(int(rng.integers(params.num_faults[0], params.num_faults[1] + 1)), num_quads)
    quads = rng.choice(num_quads, size=count, replace=False)
    return [Fault(quad=int(q), time=float(rng.uniform(params.earliest, params.duration - 3.0)),
                  kind=str(rng.choice(FAULT_KINDS))) for q in quads]


def fence_round(path, initial_points, library, standoff):
    """A flight volume round the flown path that the path reaches past: an inclusion rectangle
    whose far side cuts the path's last third, and a ceiling just above the start's highest
    slot (a teleoperated VRB must start ``standoff`` inside it)."""
    extent = max(float(np.hypot(*f.positions[:, :2].T).max()) for f in library) + standoff + 0.5
    top = max(float(np.max(f.positions[:, 2])) for f in library) + standoff + 0.5
    lo = np.minimum(initial_points[:, :2].min(axis=0), path[0, :2]) - extent
    hi = np.maximum(initial_points[:, :2].max(axis=0), path[0, :2]) + extent
    travel = path[-1, :2] - path[0, :2]
    lo, hi = np.minimum(lo, path[0, :2] + 0.6 * travel - extent), np.maximum(hi, path[0, :2] + 0.6 * travel + extent)
    return FlightVolume(ceiling=float(path[0, 2] + top),
                        inclusion=FenceZone(polygon=[[lo[0], lo[1]], [hi[0], lo[1]], [hi[0], hi[1]], [lo[0], hi[1]]]))


def peak_acceleration(mover, samples=400):
    """m/s^2: the largest acceleration of a scripted mover's frame over its keyframes."""
    position, _ = mover.trajectory
    times = np.linspace(position.start_time(), position.end_time(), samples)
    return max(float(np.linalg.norm(position.EvalDerivative(t, 2)[:, 0])) for t in times)


def write_scenario(config, path):
    """Write a ``Scenario`` as a YAML scenario file (pydrake's yaml_dump_typed)."""
    with open(path, "w") as f:
        f.write(yaml_dump_typed(config, schema=Scenario))
