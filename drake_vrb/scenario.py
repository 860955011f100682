"""Scenario files: one YAML document describes a whole swarm run (see docs/scenarios.md).

Loaded with Drake's ``yaml_load_typed`` into the ``Scenario`` dataclass, as Drake's
hardware_sim does; every key has a default except ``num_quads`` and ``formations``. Errors name
the file, the key and what was expected (``ScenarioError``, a ``ValueError``).
"""

import dataclasses
import math
import pathlib
import typing

import numpy as np
from pydrake.common.yaml import yaml_load, yaml_load_typed

from drake_vrb.control import ControllerGains
from drake_vrb.joystick import JoystickFilterParams
from drake_vrb.operator import OperatorScript
from drake_vrb.params import QuadrotorParams
from drake_vrb.plant import rotation_from_rpy
from drake_vrb.vector_fields import VectorFieldParams
from drake_vrb.vrb_sources import VrbDynamicsParams

_PACKAGE = pathlib.Path(__file__).resolve().parent


def shipped_file(relative):
    """A file of the project's ``diagrams/`` or ``formations/`` (e.g.
    ``"diagrams/paper_200_msl.yaml"``): in a source checkout, else in the installed package
    (the wheel carries them as ``drake_vrb/_data/...``)."""
    for root in (_PACKAGE.parent, _PACKAGE / "_data"):
        if (root / relative).exists():
            return root / relative
    return _PACKAGE.parent / relative


PLANTS = ("swarm_rk4", "swarm", "drake")


class ScenarioError(ValueError):
    """A scenario file is malformed; the message names the file and the key."""


@dataclasses.dataclass
class QuadrotorConfig:
    """``preset`` (``drake_default`` or ``crazyflie``) plus optional overrides of any
    ``QuadrotorParams`` scalar field (``mass``, ``arm_length``, ``force_constant``,
    ``moment_constant``, ``max_rotor_thrust``) and ``inertia_diagonal`` [Ixx, Iyy, Izz]."""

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
class Obstacle:
    """A vertical cylinder: ``center`` [x, y] (world, m) and ``radius`` (m)."""

    center: list[float] = dataclasses.field(default_factory=lambda: [0.0, 0.0])
    radius: float = 1.0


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
class VisualizationConfig:
    """Meshcat drawing and the replay: ``period`` (s) between frames; ``edges``: draw the
    formation's neighbour edges (the paper's magenta lines; one Meshcat object per edge, so
    large swarms may prefer false); ``trails``: the flown path of every quad."""

    period: float = 1.0 / 32.0
    edges: bool = True
    trails: bool = False


@dataclasses.dataclass
class Scenario:
    """A swarm run. See docs/scenarios.md for every key."""

    num_quads: int = 0
    formations: str = ""
    initial_formation: str = ""
    transformation_duration: float = 0.0  # s; 0 = the formation library's own duration
    quadrotor: QuadrotorConfig = dataclasses.field(default_factory=QuadrotorConfig)
    initial_vrb: VrbPose = dataclasses.field(default_factory=VrbPose)
    obstacles: list[Obstacle] = dataclasses.field(default_factory=list)
    operator: OperatorScript = dataclasses.field(default_factory=OperatorScript)
    duration: float = 10.0
    # "swarm_rk4": one vectorized plant stepped by RK4 every rates.controller, fed by the
    #   controller evaluated at each step (the fast path, default);
    # "swarm": the vectorized plant with continuous states; "drake": N pydrake QuadrotorPlants.
    #   Both integrate with fixed-step RK3 at rates.controller under a zero-order-hold controller.
    plant: str = "swarm_rk4"
    rates: Rates = dataclasses.field(default_factory=Rates)
    visualization: VisualizationConfig = dataclasses.field(default_factory=VisualizationConfig)
    joystick: JoystickFilterParams = dataclasses.field(default_factory=JoystickFilterParams)
    vrb_dynamics: VrbDynamicsParams = dataclasses.field(default_factory=VrbDynamicsParams)
    fields: VectorFieldParams = dataclasses.field(default_factory=VectorFieldParams)
    controller: ControllerGains = dataclasses.field(default_factory=ControllerGains)
    # Set by load_scenario, not YAML keys: the file, its folder and the loaded FormationLibrary.
    source: typing.ClassVar[str] = "<string>"
    base_dir: typing.ClassVar[str] = "."
    library: typing.ClassVar[object] = None


def _check_keys(data, schema, where, prefix=""):
    """Unknown keys and values of the wrong type, named with their full path (Drake's own
    messages omit the path)."""
    if dataclasses.is_dataclass(schema):
        if not isinstance(data, dict):
            raise ScenarioError(f"{where}: '{prefix.rstrip('.') or 'scenario'}': expected a mapping "
                                f"of {sorted(f.name for f in dataclasses.fields(schema))}, got {data!r}")
        hints = typing.get_type_hints(schema)
        known = sorted(f.name for f in dataclasses.fields(schema))
        for key, value in data.items():
            if key not in known:
                raise ScenarioError(f"{where}: unknown key '{prefix}{key}'; expected one of {known}")
            _check_keys(value, hints[key], where, f"{prefix}{key}.")
        return
    path = prefix.rstrip(".")
    origin = typing.get_origin(schema)
    if origin is list:
        if not isinstance(data, list):
            raise ScenarioError(f"{where}: '{path}': expected a list, got {data!r}")
        item = (typing.get_args(schema) or (None,))[0]
        for i, entry in enumerate(data):
            _check_keys(entry, item, where, f"{path}[{i}].")
    elif origin is dict:
        if not isinstance(data, dict):
            raise ScenarioError(f"{where}: '{path}': expected a mapping, got {data!r}")
        value_type = typing.get_args(schema)[1]
        for key, entry in data.items():
            _check_keys(entry, value_type, where, f"{path}.{key}.")
    elif schema is float and (isinstance(data, bool) or not isinstance(data, (int, float))):
        raise ScenarioError(f"{where}: '{path}': expected a number, got {data!r}")
    elif schema is int and (isinstance(data, bool) or not isinstance(data, int)):
        raise ScenarioError(f"{where}: '{path}': expected an integer, got {data!r}")
    elif schema is str and not isinstance(data, str):
        raise ScenarioError(f"{where}: '{path}': expected a string, got {data!r}")


def revalidated(value):
    """A copy of a (nested) parameter dataclass built through its constructor again, so that
    its ``__post_init__`` checks values that yaml_load_typed assigned field by field."""
    if not dataclasses.is_dataclass(value):
        return value
    nested = {f.name: revalidated(getattr(value, f.name)) for f in dataclasses.fields(value)
              if dataclasses.is_dataclass(getattr(value, f.name))}
    return dataclasses.replace(value, **nested)


def _check_finite(value, where, path=""):
    if dataclasses.is_dataclass(value):
        for f in dataclasses.fields(value):
            _check_finite(getattr(value, f.name), where, f"{path}.{f.name}" if path else f.name)
    elif isinstance(value, dict):
        for key, entry in value.items():
            _check_finite(entry, where, f"{path}.{key}")
    elif isinstance(value, (list, tuple)):
        for i, entry in enumerate(value):
            _check_finite(entry, where, f"{path}[{i}]")
    elif isinstance(value, float) and not math.isfinite(value):
        raise ScenarioError(f"{where}: {path}: expected a finite number, got {value}")


def resolve_path(scenario_dir, name):
    """A file named in a scenario: relative to the scenario's folder, else one of the project's
    shipped files (``formations/five_quads.yaml``)."""
    candidate = pathlib.Path(scenario_dir) / name
    if candidate.exists():
        return candidate
    return shipped_file(name)


def load_scenario(path=None, *, data=None):
    """Load and validate a scenario from a YAML file (or a YAML string ``data``).

    Raises ScenarioError naming the file and the key for: unknown keys, missing or
    inconsistent values (N that does not match the formation file, unknown formation names),
    non-finite numbers, and an initial formation that intersects an obstacle.
    """
    where = str(path) if path is not None else "<string>"
    try:
        raw = yaml_load(filename=str(path)) if data is None else yaml_load(data=data)
    except Exception as error:  # noqa: BLE001 -- OSError, or any YAML parser error
        raise ScenarioError(f"{where}: cannot read YAML: {error}") from None
    if not isinstance(raw, dict):
        raise ScenarioError(f"{where}: expected a mapping of scenario keys at the top level")
    _check_keys(raw, Scenario, where)
    try:
        scenario = (yaml_load_typed(schema=Scenario, filename=str(path)) if data is None
                    else yaml_load_typed(schema=Scenario, data=data))
    except (RuntimeError, ValueError, TypeError) as error:
        raise ScenarioError(f"{where}: {error}") from None
    scenario.source = where
    scenario.base_dir = str(pathlib.Path(path).parent) if path is not None else "."
    validate_scenario(scenario, where)
    return scenario


def initial_vrb_pose(scenario):
    """``(position (3,), euler (3,))`` of the VRB at t = 0: the first keyframe of a
    choreographed VRB, else ``initial_vrb``."""
    if scenario.operator.keyframes:
        frame = scenario.operator.keyframes[0]
        return np.asarray(frame.position, dtype=float), np.asarray(frame.euler, dtype=float)
    return (np.asarray(scenario.initial_vrb.position, dtype=float),
            np.array([0.0, 0.0, scenario.initial_vrb.yaw]))


def validate_scenario(scenario, where="<scenario>"):
    """Semantic checks of a loaded Scenario (see load_scenario)."""
    from drake_vrb.formations import FormationLibrary

    _check_finite(scenario, where)
    if scenario.num_quads < 1:
        raise ScenarioError(f"{where}: num_quads: expected a positive integer, got {scenario.num_quads}")
    if scenario.plant not in PLANTS:
        raise ScenarioError(f"{where}: plant: expected one of {PLANTS}, got {scenario.plant!r}")
    if scenario.duration <= 0:
        raise ScenarioError(f"{where}: duration: expected a positive number of seconds")
    if scenario.transformation_duration < 0:
        raise ScenarioError(f"{where}: transformation_duration: expected seconds > 0 (or 0 for "
                            f"the formation library's own), got {scenario.transformation_duration}")
    for name, period in (("rates.controller", scenario.rates.controller),
                         ("rates.planning", scenario.rates.planning),
                         ("visualization.period", scenario.visualization.period)):
        if period <= 0:
            raise ScenarioError(f"{where}: {name}: expected a positive period in seconds")
    for name in ("joystick", "vrb_dynamics", "fields", "controller"):
        try:
            setattr(scenario, name, revalidated(getattr(scenario, name)))
        except ValueError as error:
            raise ScenarioError(f"{where}: {name}: {error}") from None
    # Every periodic event on one time grid: planning, visualization and the log (LOG_PERIOD)
    # are whole multiples of the control period, the log of the planning period.
    from drake_vrb.simulate import LOG_PERIOD
    for name, period, base, base_name in (
            ("rates.planning", scenario.rates.planning, scenario.rates.controller, "rates.controller"),
            ("visualization.period", scenario.visualization.period, scenario.rates.controller, "rates.controller"),
            ("the log period", LOG_PERIOD, scenario.rates.planning, "rates.planning")):
        ratio = period / base
        if abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
            raise ScenarioError(f"{where}: {name} ({period} s) must be a whole multiple of {base_name} "
                                f"({base} s); binary fractions such as 1/128 s line up")
    try:
        params = scenario.quadrotor.params()
    except ValueError as error:
        raise ScenarioError(f"{where}: quadrotor: {error}") from None
    if scenario.plant == "drake" and params.gravity != 9.81:
        raise ScenarioError(f"{where}: quadrotor.overrides.gravity: Drake's QuadrotorPlant (plant: drake) "
                            f"has g = 9.81 built in; got {params.gravity}")
    frames = scenario.operator.keyframes
    if frames and len(frames) < 2:
        raise ScenarioError(f"{where}: operator.keyframes: a choreographed VRB needs at least 2 keyframes")
    if frames and scenario.operator.joystick:
        raise ScenarioError(f"{where}: operator: give either joystick samples (teleoperated VRB) or "
                            f"keyframes (choreographed VRB), not both")
    if len(scenario.initial_vrb.position) != 3:
        raise ScenarioError(f"{where}: initial_vrb.position: expected [x, y, z]")
    for i, obstacle in enumerate(scenario.obstacles):
        if len(obstacle.center) != 2 or obstacle.radius <= 0:
            raise ScenarioError(f"{where}: obstacles[{i}]: expected center [x, y] and a positive radius")
    if not scenario.formations:
        raise ScenarioError(f"{where}: formations: expected the path of a formation library file")
    library_path = resolve_path(scenario.base_dir, scenario.formations)
    try:
        library = FormationLibrary.load(library_path)
    except (OSError, ValueError, RuntimeError) as error:
        raise ScenarioError(f"{where}: formations: {error}") from None
    scenario.library = library
    first = library[library.names[0]]
    if first.num_quads != scenario.num_quads:
        raise ScenarioError(
            f"{where}: num_quads: {scenario.num_quads} does not match the formation file "
            f"{library_path} ({first.num_quads} quads per formation)")
    if scenario.initial_formation == "":
        scenario.initial_formation = library.names[0]
    if scenario.initial_formation not in library.names:
        raise ScenarioError(f"{where}: initial_formation: {scenario.initial_formation!r} is not in "
                            f"{library_path}; expected one of {library.names}")
    try:
        scenario.operator.validate(library.names)
    except ValueError as error:
        raise ScenarioError(f"{where}: operator: {error}") from None
    # The initial formation, placed at the initial VRB pose, must clear every obstacle.
    position, euler = initial_vrb_pose(scenario)
    rotation = rotation_from_rpy(np.asarray(euler)[None])[0]
    world = position + library[scenario.initial_formation].positions @ rotation.T
    for k, obstacle in enumerate(scenario.obstacles):
        clearance = np.linalg.norm(world[:, :2] - obstacle.center, axis=1) - obstacle.radius - params.radius
        i = int(np.argmin(clearance))
        if clearance[i] < 0:
            raise ScenarioError(
                f"{where}: obstacles[{k}]: the initial formation {scenario.initial_formation!r} at "
                f"initial_vrb intersects this obstacle (quad {i} is {-clearance[i]:.3f} m inside it)")
    return scenario
