"""Sweep files: a base scenario and the axes a study varies (see docs/sweeps.md).

A sweep file is one YAML document, loaded with Drake's ``yaml_load_typed`` into
:class:`SweepConfig`::

    scenario: ../paper_exp2_obstacles.yaml   # base scenario, relative to this file
    grid:                                    # every combination of these values runs
      vrb_dynamics.e1: [3.0, 4.5, 6.0]       # any scenario key by its dotted path,
      obstacles[1].radius: [0.3, 0.6]        # list elements by index
    sessions: {count: 10, first_seed: 0, full_stick: true}   # random sessions per grid point
    repetitions: 1
    outputs: {logs: false, plots: false, replays: false}     # what each run keeps
    families:                                # optional: several studies in one file, each the
      - {name: fifty, scenario: fifty.yaml}  # top level with its own keys merged over it
                                             # (null removes a key, e.g. an axis)

:func:`load_sweep` validates all of it (unknown keys, dotted paths the scenario does not have,
values of the wrong type, session settings out of range, base scenarios) and raises
:class:`SweepError` naming the sweep file and the key. Values the scenario itself rejects are
found when the runs are resolved (:mod:`drake_vrb.studies.plan`).
"""

import copy
import dataclasses
import pathlib
import re
import types
import typing

from pydrake.common.yaml import yaml_dump, yaml_dump_typed, yaml_load, yaml_load_typed

from drake_vrb.scenario import Scenario, ScenarioError, load_scenario
from drake_vrb.studies.sessions import SessionParams

AxisValue = float | int | bool | str
# Scenario keys that random sessions write themselves (so a grid must not also set them).
SESSION_KEYS = ("operator", "obstacles", "duration")


class SweepError(ValueError):
    """A sweep file is malformed; the message names the file and the key."""


@dataclasses.dataclass
class SessionsConfig:
    """Random operator sessions (``drake_vrb.studies.sessions.random_session``) run at every
    grid point with seeds ``first_seed .. first_seed + count - 1``; ``count: 0`` runs the base
    scenario's own operator instead. The other keys are :class:`SessionParams` fields (pairs
    as ``[min, max]``)."""

    count: int = 0
    first_seed: int = 0
    duration: float = SessionParams.duration
    stick_period: float = SessionParams.stick_period
    throttle: float = SessionParams.throttle
    interpolation: str = SessionParams.interpolation
    full_stick: bool = SessionParams.full_stick
    num_requests: list[int] = dataclasses.field(default_factory=lambda: list(SessionParams.num_requests))
    num_cylinders: list[int] = dataclasses.field(default_factory=lambda: list(SessionParams.num_cylinders))
    radius: list[float] = dataclasses.field(default_factory=lambda: list(SessionParams.radius))
    start_clearance: float = SessionParams.start_clearance
    earliest: float = SessionParams.earliest
    num_shapes: list[int] = dataclasses.field(default_factory=lambda: list(SessionParams.num_shapes))
    num_movers: list[int] = dataclasses.field(default_factory=lambda: list(SessionParams.num_movers))
    num_faults: list[int] = dataclasses.field(default_factory=lambda: list(SessionParams.num_faults))
    throttle_down: bool = SessionParams.throttle_down
    fenced: bool = SessionParams.fenced

    def params(self):
        """The :class:`SessionParams` of these settings."""
        names = {f.name for f in dataclasses.fields(SessionParams)}
        values = {name: getattr(self, name) for name in names}
        for name in ("num_requests", "num_cylinders", "radius", "num_shapes", "num_movers", "num_faults"):
            values[name] = tuple(values[name])
        return SessionParams(**values)

    @property
    def seeds(self):
        return list(range(self.first_seed, self.first_seed + self.count))


@dataclasses.dataclass
class OutputsConfig:
    """What each run keeps besides its ``summary.json`` and ``scenario.yaml``: ``logs``
    (``log.npz``), ``plots`` (the four PNGs of ``drake-vrb simulate``), ``replays``
    (``replay.html``, recorded headless)."""

    logs: bool = False
    plots: bool = False
    replays: bool = False


@dataclasses.dataclass
class FamilyConfig:
    """One study: a base ``scenario`` (relative to the sweep file), ``grid`` axes (dotted path
    -> values), random ``sessions`` and ``repetitions`` of every run."""

    name: str = ""
    scenario: str = ""
    grid: dict[str, list[AxisValue]] = dataclasses.field(default_factory=dict)
    sessions: SessionsConfig = dataclasses.field(default_factory=SessionsConfig)
    repetitions: int = 1


@dataclasses.dataclass
class SweepConfig(FamilyConfig):
    """A sweep file: the keys of :class:`FamilyConfig` (one study), optional ``families`` (each
    the top level with its own keys merged over it: mappings key by key, other values
    replaced, null removes a key) and ``outputs``."""

    families: list[FamilyConfig] = dataclasses.field(default_factory=list)
    outputs: OutputsConfig = dataclasses.field(default_factory=OutputsConfig)


@dataclasses.dataclass(frozen=True)
class Axis:
    """A grid axis: the scenario key ``path`` (``steps``: field names and list indices) and its
    ``values`` (converted to the key's type)."""

    path: str
    steps: tuple
    values: tuple


@dataclasses.dataclass(frozen=True)
class Family:
    """A validated study: its ``base`` ``LoadedScenario`` and ``axes``."""

    name: str
    base: typing.Any
    axes: tuple
    sessions: SessionsConfig
    repetitions: int


@dataclasses.dataclass(frozen=True)
class Sweep:
    """A validated sweep file (:func:`load_sweep`)."""

    source: pathlib.Path
    families: tuple
    outputs: OutputsConfig


_STEP = re.compile(r"([A-Za-z_]\w*)((?:\[\d+\])*)$")


def parse_path(path):
    """``"obstacles[1].radius"`` -> ``("obstacles", 1, "radius")``; None if malformed."""
    steps = []
    for part in path.split("."):
        match = _STEP.match(part)
        if match is None:
            return None
        steps.append(match.group(1))
        steps.extend(int(i) for i in re.findall(r"\[(\d+)\]", match.group(2)))
    return tuple(steps)


def _unoptional(schema):
    """``X`` of an optional key ``X | None`` (an unset figure of the environment), else
    ``schema``."""
    return typing.get_args(schema)[0] if isinstance(schema, types.UnionType) else schema


def path_type(steps, data, where):
    """The schema type of the scenario key ``steps`` (a scalar type), checked against the
    ``Scenario`` schema and against ``data`` (the base scenario as a plain dict, for list
    lengths); raises SweepError saying what is wrong at which step."""
    schema, name = Scenario, ""
    for step in steps:
        schema = _unoptional(schema)
        origin = typing.get_origin(schema)
        if isinstance(step, int):
            if origin is not list:
                raise SweepError(f"{where}: '{name}' is not a list")
            if not isinstance(data, list) or step >= len(data):
                length = len(data) if isinstance(data, list) else 0
                raise SweepError(f"{where}: '{name}[{step}]': the base scenario's '{name}' has {length} "
                                 f"entries")
            schema, data, name = typing.get_args(schema)[0], data[step], f"{name}[{step}]"
            continue
        label = f"{name}.{step}" if name else step
        if dataclasses.is_dataclass(schema):
            hints = typing.get_type_hints(schema)
            if step not in hints:
                raise SweepError(f"{where}: unknown scenario key '{label}'; expected one of {sorted(hints)}"
                                 + (f" under '{name}'" if name else ""))
            schema = hints[step]
        elif origin is dict:
            schema = typing.get_args(schema)[1]
        else:
            raise SweepError(f"{where}: '{name}' is a value, it has no key '{step}'")
        data = data.get(step) if isinstance(data, dict) else None
        name = label
    schema = _unoptional(schema)
    if dataclasses.is_dataclass(schema) or typing.get_origin(schema) is dict:
        raise SweepError(f"{where}: '{name}' is a group of keys; sweep one of them (e.g. '{name}.<key>')")
    if typing.get_origin(schema) is list:
        raise SweepError(f"{where}: '{name}' is a list; sweep one element (e.g. '{name}[0]')")
    return schema


def convert_value(value, schema, where):
    """``value`` as the scenario key's type ``schema`` (ints become floats for float keys)."""
    if schema is float and isinstance(value, (int, float)) and not isinstance(value, bool):
        return float(value)
    if schema is int and isinstance(value, int) and not isinstance(value, bool):
        return value
    if schema in (bool, str) and type(value) is schema:
        return value
    expected = {float: "a number", int: "an integer", bool: "true or false", str: "a string"}[schema]
    raise SweepError(f"{where}: expected {expected}, got {value!r}")


def scenario_data(config):
    """A ``Scenario`` as plain YAML data (every key, defaults included)."""
    return yaml_load(data=yaml_dump_typed(config, schema=Scenario))


def check_keys(data, schema, where, prefix=""):
    """Unknown keys and values of the wrong type in the sweep file, named with their full key
    (the grid's values are checked against the scenario's schema later)."""
    if not isinstance(data, dict):
        raise SweepError(f"{where}: '{prefix.rstrip('.') or 'sweep'}': expected a mapping, got {data!r}")
    hints = typing.get_type_hints(schema)
    for key, value in data.items():
        if key not in hints:
            raise SweepError(f"{where}: unknown key '{prefix}{key}'; expected one of {sorted(hints)}")
        hint, name = _unoptional(hints[key]), f"{prefix}{key}"
        if dataclasses.is_dataclass(hint):
            check_keys(value, hint, where, f"{name}.")
        elif typing.get_origin(hint) is list:
            if not isinstance(value, list):
                raise SweepError(f"{where}: '{name}': expected a list, got {value!r}")
            item = typing.get_args(hint)[0]
            for i, entry in enumerate(value):
                if dataclasses.is_dataclass(item):
                    check_keys(entry, item, where, f"{name}[{i}].")
                else:
                    convert_value(entry, item, f"{where}: '{name}[{i}]'")
        elif hint in (float, int, bool, str) and value is not None:
            convert_value(value, hint, f"{where}: '{name}'")


def check_grid(grid, where):
    """Grid axes are lists of numbers, strings or booleans (a vector is swept by element)."""
    if not isinstance(grid, dict):
        raise SweepError(f"{where}: grid: expected a mapping of scenario keys to lists of values, got {grid!r}")
    for path, values in grid.items():
        if not isinstance(values, list):
            raise SweepError(f"{where}: grid: '{path}': expected a list of values, got {values!r}")
        for i, value in enumerate(values):
            if not isinstance(value, (bool, int, float, str)):
                raise SweepError(f"{where}: grid: '{path}'[{i}]: expected a number, string or boolean, got "
                                 f"{value!r} (sweep a list-valued key element by element, e.g. '{path}[0]')")


def merged(base, override):
    """``override`` over ``base``: mappings merge key by key, other values replace, null removes
    the key (e.g. a grid axis a family does not sweep)."""
    out = copy.deepcopy(base)
    for key, value in override.items():
        if value is None:
            out.pop(key, None)
        elif isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = merged(out[key], value)
        else:
            out[key] = copy.deepcopy(value)
    return out


def typed(data, schema, where):
    try:
        return yaml_load_typed(schema=schema, data=yaml_dump(data))
    except (RuntimeError, ValueError, TypeError) as error:
        raise SweepError(f"{where}: {error}") from None


def check_sessions(sessions, where):
    s = sessions
    checks = [
        (s.count >= 0, "count", "a number of sessions >= 0"),
        (s.first_seed >= 0, "first_seed", "a seed >= 0"),
        (s.duration > 0, "duration", "seconds > 0"),
        (s.stick_period > 0, "stick_period", "seconds > 0"),
        (0 <= s.throttle <= 1, "throttle", "a stick value in [0, 1]"),
        (s.start_clearance >= 0, "start_clearance", "metres >= 0"),
        (0 <= s.earliest < s.duration, "earliest", "seconds in [0, duration)"),
    ]
    for name, low in (("num_requests", 0), ("num_cylinders", 0), ("radius", 1e-9), ("num_shapes", 0), ("num_movers", 0),
                      ("num_faults", 0)):
        pair = getattr(s, name)
        checks.append((len(pair) == 2 and low <= pair[0] <= pair[1], name, f"[min, max] with {low:g} <= min <= max"))
    for ok, name, expected in checks:
        if not ok:
            raise SweepError(f"{where}: sessions.{name}: expected {expected}, got {getattr(s, name)!r}")


def load_family(config, axis_order, sweep_dir, where):
    """Validate one study and load its base scenario; its axes in ``axis_order`` (the file's)."""
    if not config.scenario:
        raise SweepError(f"{where}: scenario: expected the path of the base scenario file")
    path = sweep_dir / config.scenario
    if not path.exists():
        raise SweepError(f"{where}: scenario: no such file {path}")
    try:
        base = load_scenario(path)
    except ScenarioError as error:
        raise SweepError(f"{where}: scenario: {error}") from None
    if config.repetitions < 1:
        raise SweepError(f"{where}: repetitions: expected a positive integer, got {config.repetitions}")
    check_sessions(config.sessions, where)
    data = scenario_data(base.config)
    axes = []
    for path_text in axis_order:
        values = config.grid[path_text]
        key = f"{where}: grid: '{path_text}'"
        steps = parse_path(path_text)
        if not steps:
            raise SweepError(f"{key}: expected a dotted scenario key such as 'vrb_dynamics.e1' or "
                             f"'obstacles[0].radius'")
        if config.sessions.count and steps[0] in SESSION_KEYS:
            raise SweepError(f"{key}: random sessions set '{steps[0]}' themselves (see the sessions "
                             f"keys); remove this axis or set sessions.count: 0")
        schema = path_type(steps, data, key)
        if not values:
            raise SweepError(f"{key}: expected a non-empty list of values")
        converted = tuple(convert_value(v, schema, f"{key}[{i}]") for i, v in enumerate(values))
        if len(set(converted)) != len(converted):
            raise SweepError(f"{key}: a value is listed twice in {list(values)}")
        axes.append(Axis(path_text, steps, converted))
    return Family(config.name or path.stem, base, tuple(axes), config.sessions, config.repetitions)


def load_sweep(path):
    """Load and validate the sweep file ``path``; returns a :class:`Sweep`. Raises SweepError
    naming the file and the key."""
    path = pathlib.Path(path)
    where = str(path)
    try:
        raw = yaml_load(filename=where)
    except Exception as error:  # noqa: BLE001 -- OSError, or any YAML parser error
        raise SweepError(f"{where}: cannot read YAML: {error}") from None
    check_keys(raw, SweepConfig, where)
    outputs = typed(raw.get("outputs", {}), OutputsConfig, f"{where}: outputs")
    top = {key: value for key, value in raw.items() if key not in ("families", "outputs")}
    entries = [(f"{where}: families[{i}]", merged(top, family)) for i, family in enumerate(raw.get("families", []))]
    families = []
    for key, data in entries or [(where, top)]:
        check_grid(data.get("grid", {}), key)
        families.append(load_family(typed(data, FamilyConfig, key), list(data.get("grid", {})), path.parent, key))
    names = [family.name for family in families]
    for i, name in enumerate(names):
        if name in names[:i]:
            raise SweepError(f"{where}: families[{i}].name: {name!r} is used twice; give each family its own name")
    return Sweep(path, tuple(families), outputs)
