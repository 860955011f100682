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
while the operator pushes on -- the case a safety layer must hold for.
"""

import dataclasses

import numpy as np
from pydrake.common.yaml import yaml_dump_typed
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import LogVectorOutput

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


def random_operator_script(rng, params, formation_names):
    """A random ``OperatorScript`` (sticks and formation requests) over ``params.duration``."""
    times = np.arange(0.0, params.duration, params.stick_period)
    sticks = rng.uniform(-1.0, 1.0, size=(len(times), 4))
    sticks[:, 3] *= params.throttle / 1.0
    if params.full_stick:
        sticks[:, 0] = 0.0  # straight ahead: no roll, no yaw
        sticks[:, 1] = 1.0
        sticks[:, 2] = 0.0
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
    return config


def write_scenario(config, path):
    """Write a ``Scenario`` as a YAML scenario file (pydrake's yaml_dump_typed)."""
    with open(path, "w") as f:
        f.write(yaml_dump_typed(config, schema=Scenario))
