"""Scenario files: one YAML document describes a whole swarm run (see docs/scenarios.md).

The schema is data: the ``Scenario`` dataclass (and the parameter dataclasses of the stages),
loaded with Drake's ``yaml_load_typed`` as Drake's hardware_sim does; every key has a default
except ``num_quads`` and ``formations``. :func:`load_scenario` validates it and resolves it into
a :class:`LoadedScenario`: the data plus the objects it names (the formation library, the
quadrotor parameters, the obstacles, the plant kind). Errors name the file, the key and what
was expected (``ScenarioError``, a ``ValueError``).
"""

import dataclasses
import enum
import math
import pathlib

import numpy as np
from pydrake.common.yaml import yaml_load_typed
from pydrake.systems.analysis import SimulatorConfig

from drake_vrb.environment.config import EnvironmentConfig, resolve_environment
from drake_vrb.faults.config import MIN_ERROR, Fault, FaultDetection, check_faults
from drake_vrb.faults.detection import keep_out_rows
from drake_vrb.feasibility import check_flight, fit_formations, safety_notes
from drake_vrb.fields.fields import VectorFieldParams
from drake_vrb.formations.library import FormationLibrary
from drake_vrb.geometry.config import Obstacle, mover, obstacle_spec
from drake_vrb.geometry.flight_volume import FlightVolume
from drake_vrb.geometry.world import World
from drake_vrb.math.bounded_yaml import MAX_YAML_BYTES, InputFileError, load_yaml, read_text
from drake_vrb.math.rotations import rotation_from_rpy
from drake_vrb.math.schema import check_finite, check_keys, revalidated
from drake_vrb.monitoring.log import BASE_LOG_PERIOD, automatic_log_period
from drake_vrb.monitoring.view_plan import VisualizationConfig
from drake_vrb.operator_input.scripted import OperatorScript
from drake_vrb.operator_input.stick_filter import JoystickFilterParams
from drake_vrb.quadrotor.params import QuadrotorParams
from drake_vrb.quadrotor.se3 import ControllerGains
from drake_vrb.ranges import check_ranges
from drake_vrb.safety.filter import SafetyParams, safety_constants
from drake_vrb.safety.tube import Tube, tracking_tube
from drake_vrb.shipped import find_file, shipped_file
from drake_vrb.vrb.sources import VrbDynamicsParams
from drake_vrb.world_checks import check_start, check_volume


class PlantKind(enum.Enum):
    """The quadrotor plant of a run (the scenario key ``plant``)."""

    SWARM_RK4 = "swarm_rk4"
    """One vectorized plant stepped by RK4 every ``rates.controller``, fed by the controller
    evaluated at each step (the fast path, default)."""
    SWARM = "swarm"
    """The vectorized plant with continuous states, fixed-step RK3 at ``rates.controller``
    under a zero-order-hold controller."""
    DRAKE = "drake"
    """N of Drake's own ``QuadrotorPlant``s (a cross-check), integrated like ``SWARM``."""


PLANTS = tuple(kind.value for kind in PlantKind)


class ScenarioError(ValueError):
    """A scenario file is malformed; the message names the file and the key."""


@dataclasses.dataclass
class QuadrotorConfig:
    """``preset`` (``drake_default`` or ``crazyflie``) plus optional overrides of any
    ``QuadrotorParams`` scalar field (``mass``, ``arm_length``, ``force_constant``,
    ``moment_constant``, ``max_rotor_thrust``, ``gravity``) and ``inertia_diagonal``
    [Ixx, Iyy, Izz]."""

    preset: str = "drake_default"
    overrides: dict[str, float] = dataclasses.field(default_factory=dict)
    inertia_diagonal: list[float] = dataclasses.field(default_factory=list)

    def params(self):
        base = QuadrotorParams.preset(self.preset)
        changes = dict(self.overrides)
        unknown = set(changes) - {"mass", "arm_length", "force_constant", "moment_constant",
                                  "max_rotor_thrust", "gravity"}
        if unknown:
            raise ValueError(f"quadrotor.overrides: unknown keys {sorted(unknown)}")
        if self.inertia_diagonal:
            if len(self.inertia_diagonal) != 3:
                raise ValueError("quadrotor.inertia_diagonal: expected 3 numbers [Ixx, Iyy, Izz]")
            changes["inertia"] = np.diag(self.inertia_diagonal)
        return dataclasses.replace(base, **changes)


@dataclasses.dataclass
class VrbPose:
    """Initial VRB pose: ``position`` [x, y, z] (world, m) and ``yaw`` (rad)."""

    position: list[float] = dataclasses.field(default_factory=lambda: [0.0, 0.0, 1.5])
    yaw: float = 0.0


@dataclasses.dataclass
class Rates:
    """Periods in seconds; exact binary fractions keep every event on one time grid.

    ``controller``: the control period: the RK4 step of the ``swarm_rk4`` plant, or the
    FlatnessController's zero-order hold and the fixed integration step of continuous plants;
    ``planning``: joystick filter, VRB source, formation planner and vector fields.

    Keep them equal (the default): the planning stages hold their jets between updates, so a
    controller running faster than they do would see a reference up to one planning period
    old (measured: 5 mm RMS apparent tracking error at 1.6 m/s with 1/128 vs 1/64). The
    planning period must be a whole multiple of the controller period.
    """

    controller: float = 1.0 / 128.0
    planning: float = 1.0 / 128.0


@dataclasses.dataclass
class LogConfig:
    """``period`` (s) of the log (``log.npz``), a whole multiple of ``rates.planning``; 0 (the
    default) chooses it by swarm size (``monitoring.log.automatic_log_period``: 1/32 s up to
    about 1100 quads, then longer so that the log stays within 3 MB per simulated second). The
    clearance monitor's running collision counts sample every ``min(period, 1/32 s)``."""

    period: float = 0.0


@dataclasses.dataclass
class Scenario:
    """A swarm run, as data. See docs/scenarios.md for every key."""

    num_quads: int = 0
    formations: str = ""
    initial_formation: str = ""
    transformation_duration: float = 0.0  # s; 0 = the formation library's own duration
    max_tracking_error: float = 0.0  # m; 0 = the formation library's safety diameter
    formation_scale: float = 0.0  # 0 = as the tracking tube needs (1 in the ideal world)
    quadrotor: QuadrotorConfig = dataclasses.field(default_factory=QuadrotorConfig)
    initial_vrb: VrbPose = dataclasses.field(default_factory=VrbPose)
    obstacles: list[Obstacle] = dataclasses.field(default_factory=list)
    flight_volume: FlightVolume = dataclasses.field(default_factory=FlightVolume)
    faults: list[Fault] = dataclasses.field(default_factory=list)
    fault_detection: FaultDetection = dataclasses.field(default_factory=FaultDetection)
    operator: OperatorScript = dataclasses.field(default_factory=OperatorScript)
    duration: float = 10.0
    plant: str = PlantKind.SWARM_RK4.value  # a PlantKind value
    rates: Rates = dataclasses.field(default_factory=Rates)
    visualization: VisualizationConfig = dataclasses.field(default_factory=VisualizationConfig)
    log: LogConfig = dataclasses.field(default_factory=LogConfig)
    joystick: JoystickFilterParams = dataclasses.field(default_factory=JoystickFilterParams)
    vrb_dynamics: VrbDynamicsParams = dataclasses.field(default_factory=VrbDynamicsParams)
    fields: VectorFieldParams = dataclasses.field(default_factory=VectorFieldParams)
    safety: SafetyParams = dataclasses.field(default_factory=SafetyParams)
    controller: ControllerGains = dataclasses.field(default_factory=ControllerGains)
    environment: EnvironmentConfig = dataclasses.field(default_factory=EnvironmentConfig)


@dataclasses.dataclass(frozen=True)
class LoadedScenario:
    """A validated scenario and the objects it names.

    Attributes:
        config: the ``Scenario`` data (with ``initial_formation`` filled in).
        source: the file it was loaded from (``"<string>"`` for YAML text).
        base_dir: folder that relative file names in it are resolved against.
        library: the ``FormationLibrary`` of ``config.formations``.
        params: the ``QuadrotorParams`` of ``config.quadrotor``.
        obstacles: ``(K, 3)`` rows ``[x, y, radius]`` (world, m) of the vertical cylinders.
        plant: the ``PlantKind``.
        world: the ``geometry.world.World``: the cylinders, every other obstacle shape and
            the flight volume.
        start_clearance: m, the smallest distance from a quad of the initial formation to an
            obstacle or a boundary of the flight volume (inf without any).
        notes: lines a run prints and records in its summary (``notes``): ``log.period`` chosen
            automatically longer than 1/32 s, transformations faster than the safety layer
            can brake from.
        environment: ``config.environment`` over its preset, every figure filled in;
            ``ideal``: True if it adds nothing (``environment.config.resolve_environment``).
        tube: the safety layer's tracking tube in this environment (``safety.tube.Tube``).
        formation_scale: the factor the library's formations were scaled by (1: as loaded).
    """

    config: Scenario
    source: str
    base_dir: pathlib.Path
    library: FormationLibrary
    params: QuadrotorParams
    obstacles: np.ndarray
    plant: PlantKind
    world: World = None
    start_clearance: float = math.inf
    notes: tuple = ()
    environment: EnvironmentConfig = dataclasses.field(default_factory=EnvironmentConfig)
    ideal: bool = True
    tube: Tube = None
    formation_scale: float = 1.0
    fault_detection: FaultDetection = None   # config.fault_detection with its automatic error resolved

    @property
    def num_quads(self):
        return self.config.num_quads

    @property
    def monitor_period(self):
        """s, sample period of the clearance monitor's running counts: ``log.period``, at most
        1/32 s (or ``rates.planning`` if that is longer), so that a decimated log does not
        thin out the collision checks."""
        return min(self.config.log.period, max(BASE_LOG_PERIOD, self.config.rates.planning))

    @property
    def transformation_duration(self):
        """s, or None for the formation library's own duration."""
        return self.config.transformation_duration or None

    @property
    def max_tracking_error(self):
        """m: a quad farther than this from its reference ends the run as failed."""
        return self.config.max_tracking_error or self.library.safety_diameter

    @property
    def allowances(self):
        """``(pair, obstacle)`` m: how far a flown quad may be from its reference before two
        quads could touch (half the layer's separation less a body radius) or one could touch
        an obstacle (the layer's margin less a body radius)."""
        constants = self.safety_constants()
        return 0.5 * constants.separation - self.params.radius, constants.margin - self.params.radius

    def initial_vrb_pose(self):
        """``(position (3,), euler (3,))`` of the VRB at t = 0: the first keyframe of a
        choreographed VRB, else ``initial_vrb``."""
        return initial_pose(self.config)

    @property
    def safety_margin(self):
        """m kept between a reference and an obstacle: the quad's body radius plus the larger of
        ``safety.obstacle_margin`` and the tracking tube to obstacles, or less when the initial
        formation starts closer (then the margin is the start's clearance, and the notes say
        so)."""
        return min(self.tube.margin if self.tube_applies else self.params.radius + self.config.safety.obstacle_margin,
                   self.start_clearance)

    @property
    def tube_applies(self):
        """True if the layer keeps the tracking tube (``safety.tube``) beyond the formations'
        safety diameter and ``safety.obstacle_margin``."""
        return self.config.safety.tube and self.tube is not None

    def safety_constants(self):
        """The safety layer's constants for this scenario (``safety.filter.safety_constants``):
        the separation is the smallest safety diameter of the library's formations (at least the
        tube's)."""
        separation = min(formation.safety_diameter for formation in self.library)
        if self.tube_applies:
            separation = max(separation, self.tube.separation)
        return safety_constants(self.config.safety, self.params, separation, self.config.rates.planning,
                                margin=self.safety_margin)

    def simulator_config(self, realtime=False):
        """Drake ``SimulatorConfig`` of a run: continuous plants integrate with fixed-step RK3 at
        the control period (discrete plants ignore the integrator); real time or as fast as
        possible."""
        return SimulatorConfig(integration_scheme="runge_kutta3",
                               max_step_size=self.config.rates.controller, use_error_control=False,
                               target_realtime_rate=1.0 if realtime else 0.0)


def initial_pose(config):
    """``(position (3,), euler (3,))`` of a ``Scenario``'s VRB at t = 0."""
    if config.operator.keyframes:
        frame = config.operator.keyframes[0]
        return np.asarray(frame.position, dtype=float), np.asarray(frame.euler, dtype=float)
    return np.asarray(config.initial_vrb.position, dtype=float), np.array([0.0, 0.0, config.initial_vrb.yaw])


def resolve_path(scenario_dir, name):
    """A file named in a scenario: relative to the scenario's folder, else one of the project's
    shipped files (``formations/five_quads.yaml``); if neither exists, the first (what an error
    then names)."""
    candidate = pathlib.Path(scenario_dir) / name
    shipped = shipped_file(name)
    return shipped if not candidate.exists() and ".." not in pathlib.Path(name).parts and shipped.exists() \
        else candidate


def load_scenario(path=None, *, data=None):
    """Load, validate and resolve a scenario from a YAML file (or a YAML string ``data``). A
    ``path`` that does not exist may name a shipped scenario (:func:`find_file`: the README's
    ``diagrams/paper_exp2_obstacles.yaml`` from any folder, or ``paper_exp2_obstacles``); the
    result's ``notes`` then say which file was used.

    Raises ScenarioError naming the file and the key for: a file that is not a small regular
    UTF-8 file, malformed YAML (duplicate keys, alias bombs), unknown keys, values of the wrong
    type or outside their range (``feasibility``), inconsistent values (N that does not match
    the formation file, unknown formation names), an initial formation that intersects an
    obstacle, and a flight the quadrotors cannot follow.
    """
    notes = []
    where = str(path) if path is not None else "<string>"
    try:  # bounded: size, regular file, UTF-8, aliases, duplicate keys
        if data is None:
            path, note = find_file(path)
            notes += [note] if note else []
            where = str(path)
        text = read_text(path, MAX_YAML_BYTES, "scenario file") if data is None else data
        raw = load_yaml(data=text, source=where)
    except InputFileError as error:
        raise ScenarioError(str(error)) from None
    if not isinstance(raw, dict):
        raise ScenarioError(f"{where}: expected a mapping of scenario keys at the top level")
    check_keys(raw, Scenario, where, ScenarioError)
    try:
        config = yaml_load_typed(schema=Scenario, data=text)
    except (RuntimeError, ValueError, TypeError) as error:
        raise ScenarioError(f"{where}: {error}") from None
    base_dir = pathlib.Path(path).parent if path is not None else pathlib.Path(".")
    return resolve_scenario(config, where, base_dir, notes)


def resolve_scenario(config, source="<scenario>", base_dir=".", notes=()):
    """Validate a ``Scenario`` and resolve it into a :class:`LoadedScenario` (see
    :func:`load_scenario`); ``source`` names it in messages, ``base_dir`` is where its relative
    file names start; ``notes`` come first in the result's notes."""
    where = source
    config = dataclasses.replace(config)
    check_finite(config, where, ScenarioError)
    try:
        check_ranges(config)
    except ValueError as error:
        raise ScenarioError(f"{where}: {error}") from None
    if config.plant not in PLANTS:
        raise ScenarioError(f"{where}: plant: expected one of {PLANTS}, got {config.plant!r}")
    notes = list(notes)
    if config.log.period == 0:
        config.log = dataclasses.replace(config.log, period=automatic_log_period(
            config.num_quads, config.rates.planning))
        if config.log.period > BASE_LOG_PERIOD:
            notes.append(f"log: one sample every {config.log.period:g} s (log.period chosen for "
                         f"{config.num_quads} quads; set log.period to override)")
    for name in ("joystick", "vrb_dynamics", "fields", "controller", "safety", "visualization"):
        try:
            setattr(config, name, revalidated(getattr(config, name)))
        except ValueError as error:
            raise ScenarioError(f"{where}: {name}: {error}") from None
    try:
        config.visualization.check_quads(config.num_quads)
    except ValueError as error:
        raise ScenarioError(f"{where}: visualization: {error}") from None
    # Every periodic event on one time grid: planning and visualization are whole multiples of
    # the control period, the log of the planning period.
    for name, period, base, base_name in (
            ("rates.planning", config.rates.planning, config.rates.controller, "rates.controller"),
            ("visualization.period", config.visualization.period, config.rates.controller, "rates.controller"),
            ("log.period", config.log.period, config.rates.planning, "rates.planning")):
        ratio = period / base
        if abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
            raise ScenarioError(f"{where}: {name} ({period} s) must be a whole multiple of {base_name} "
                                f"({base} s); binary fractions such as 1/128 s line up")
    try:
        params = config.quadrotor.params()
    except ValueError as error:
        raise ScenarioError(f"{where}: quadrotor: {error}") from None
    plant = PlantKind(config.plant)
    if plant is PlantKind.DRAKE and params.gravity != 9.81:
        raise ScenarioError(f"{where}: quadrotor.overrides.gravity: Drake's QuadrotorPlant (plant: drake) "
                            f"has g = 9.81 built in; got {params.gravity}")
    frames = config.operator.keyframes
    if frames and len(frames) < 2:
        raise ScenarioError(f"{where}: operator.keyframes: a choreographed VRB needs at least 2 keyframes")
    if frames and config.operator.joystick:
        raise ScenarioError(f"{where}: operator: give either joystick samples (teleoperated VRB) or "
                            f"keyframes (choreographed VRB), not both")
    if len(config.initial_vrb.position) != 3:
        raise ScenarioError(f"{where}: initial_vrb.position: expected [x, y, z]")
    try:
        specs, movers = [], []
        for i, obstacle in enumerate(config.obstacles):
            spec = obstacle_spec(obstacle, f"obstacles[{i}]", base_dir)
            moving = mover(obstacle, spec, f"obstacles[{i}]", notes)
            (specs if moving is None else movers).append(spec if moving is None else moving)
        config.flight_volume = revalidated(config.flight_volume)
        still = [spec for spec in specs if spec.kind != "vertical_cylinder"]
        obstacles = np.array([[*spec.p_WO[:2], spec.size[0]] for spec in specs if spec.kind == "vertical_cylinder"],
                             dtype=float).reshape(-1, 3)
        check_faults(config.faults, config.fault_detection, config.num_quads, config.duration)
        keep_outs = keep_out_rows(config.fault_detection.rows(config.faults), params.radius,
                                  config.fault_detection.acceleration_error)
        world = World.make(obstacles, still, config.flight_volume, movers, keep_outs)
    except ValueError as error:
        raise ScenarioError(f"{where}: {error}") from None
    if not config.formations:
        raise ScenarioError(f"{where}: formations: expected the path of a formation library file")
    library_path = resolve_path(base_dir, config.formations)
    try:
        library = FormationLibrary.load(library_path)
    except (OSError, ValueError, RuntimeError) as error:
        raise ScenarioError(f"{where}: formations: {error}") from None
    if library.num_quads != config.num_quads:
        raise ScenarioError(
            f"{where}: num_quads: {config.num_quads} does not match the formation file "
            f"{library_path} ({library.num_quads} quads per formation)")
    if config.initial_formation == "":
        config.initial_formation = library.names[0]
    if config.initial_formation not in library.names:
        raise ScenarioError(f"{where}: initial_formation: {config.initial_formation!r} is not in "
                            f"{library_path}; expected one of {library.names}")
    try:
        config.operator.validate(library.names)
    except ValueError as error:
        raise ScenarioError(f"{where}: operator: {error}") from None
    position, euler = initial_pose(config)
    try:
        check_flight(config, params, library)
        environment, ideal = resolve_environment(config.environment, config.quadrotor.preset, params, position[2],
                                                 config.rates.controller, config.num_quads)
        if not ideal and plant is not PlantKind.SWARM_RK4:
            raise ValueError(f"plant: the environment ({config.environment.preset} with its figures) is "
                             f"modelled by the swarm_rk4 plant only, got {plant.value!r}")
        tube = tracking_tube(environment, config.controller, config.safety, params, config.rates.controller,
                             min(formation.safety_diameter for formation in library))
        library, scale = fit_formations(config, library, tube, notes)
        if scale != 1.0:
            check_flight(config, params, library)
        following = tube.terms["disturbance"] + tube.terms["noise"]   # how far an estimate trails its reference
        # (resolved beside the config, which keeps 0 = automatic: a sweep re-resolves it per environment)
        detection = config.fault_detection
        if not detection.error:
            detection = dataclasses.replace(detection, error=max(MIN_ERROR, following))
        elif config.fault_detection.error < following:
            notes.append(f"fault_detection.error: {config.fault_detection.error:g} m is within the "
                         f"{following:.3g} m a healthy quad's estimate may trail its reference in this environment "
                         f"(the tracking tube's disturbance and noise): healthy quads may be taken for failed")
    except ValueError as error:
        raise ScenarioError(f"{where}: {error}") from None
    # The initial formation, placed at the initial VRB pose, must clear every obstacle.
    p_WQ = position + library[config.initial_formation].positions @ rotation_from_rpy(np.asarray(euler)[None])[0].T
    try:
        margin = tube.margin if config.safety.tube else None
        start_clearance = check_start(config, params, library, world, p_WQ, margin)
        check_volume(config, params, library, world)
    except ValueError as error:
        raise ScenarioError(f"{where}: {error}") from None
    return LoadedScenario(config=config, source=where, base_dir=pathlib.Path(base_dir), library=library,
                          params=params, obstacles=obstacles, plant=plant, world=world,
                          start_clearance=start_clearance, notes=tuple(notes + safety_notes(config, params, library)),
                          environment=environment, ideal=ideal, tube=tube, formation_scale=scale,
                          fault_detection=detection)
