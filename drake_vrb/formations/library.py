"""Formation library (the paper's Def. 5): M formations of N quads and their transformations.

``FormationLibrary.load(path)``; ``.names``, ``[name or index]``, ``.transformation(a, b,
duration=None)`` (cached; ``.transformations()`` builds all M(M-1)). A cached transformation
starts from formation ``a`` at rest with quad k at slot k of ``a``; after it, quad k is at
slot ``assignment[k]`` of ``b``. A caller that tracks the real swarm (whose quads are permuted
after each transformation) should plan from the current local jets instead.

YAML schema (one library per file; parsed as Drake's ``pydrake.common.yaml.yaml_load`` does, with
bounded cost: ``drake_vrb.math.bounded_yaml``)::

    num_quads: 5                 # N, every formation must have exactly N points
    safety_diameter: 0.6         # m, minimum distance between any two quads
    transformation_duration: 4.0 # s, default T for library.transformation (optional, 5.0)
    planning_latency: 2.0        # s from a request to its transformation's start, planned
                                 # meanwhile off the simulation loop (optional; default by
                                 # size: 0 below 1000 quads, 0.4 ms per quad above)
    formations:
      - name: Trapezoid          # unique
        positions: [[x, y, z], ...]   # OR generator: {...} OR points_file: file.csv
        recenter: true           # optional (default false): subtract the centroid
        edges: [[0, 1], ...]     # optional neighbour edges (drawing only)
      - name: Line
        generator: {kind: line, spacing: 1.2}   # kind: text|line|polygon|circle|grid|pyramid|sphere
                                                 # other keys: that generator's parameters

``points_file`` is a CSV (x,y,z per line; '#' comments; an optional header line) or a YAML list
of [x, y, z], relative to the library file. Unknown keys, wrong N, points closer than the safety
diameter, non-finite values, coordinates beyond +-1e4 m, duplicate names and duplicate keys raise
``FormationError`` naming the file, the formation and the problem.
"""

import inspect
import os

import numpy as np

from drake_vrb.formations.formation import (
    Formation,
    FormationError,
    circle,
    from_text,
    grid,
    line,
    load_points,
    polygon,
    pyramid,
    sphere,
)
from drake_vrb.formations.transformation import plan_transformation
from drake_vrb.math.bounded_yaml import InputFileError, load_yaml
from drake_vrb.math.checks import COORDINATE_LIMIT, MAX_QUADS, TIME_LIMIT, check_coordinates

DEFAULT_TRANSFORMATION_DURATION = 5.0  # s, when a library file does not set one


_GENERATORS = {
    "text": from_text,
    "line": line,
    "polygon": polygon,
    "circle": circle,
    "grid": grid,
    "pyramid": pyramid,
    "sphere": sphere,
}
_LIBRARY_KEYS = {"num_quads", "safety_diameter", "transformation_duration", "planning_latency", "formations"}
_FORMATION_KEYS = {"name", "positions", "generator", "points_file", "edges", "recenter"}


class FormationLibrary:
    """A formation library (Def. 5): M formations of N quads and their M(M-1) transformations.

    Args:
        formations: list of ``Formation`` with the same N and unique names.
        transformation_duration: default T (s) for ``transformation``.
        source: where it came from (file path), for messages.
        planning_latency: s, or None (the planner's default by size); see
            ``planner.FormationPlanner``.

    ``names`` (list, library order; ``formation_index`` on the planner's port indexes it),
    ``library[name]`` or ``library[index]``, ``len``, iteration over formations,
    ``num_quads``, ``safety_diameter`` (the largest of the formations'),
    ``transformation(a, b, duration=None)`` (cached), ``transformations(duration=None)``.
    """

    def __init__(self, formations, transformation_duration=DEFAULT_TRANSFORMATION_DURATION, source="<memory>",
                 planning_latency=None):
        formations = list(formations)
        if not formations:
            raise FormationError(f"{source}: a formation library needs at least one formation")
        seen = {}
        for k, f in enumerate(formations):
            if not isinstance(f, Formation):
                raise FormationError(f"{source}: formations[{k}] is not a Formation")
            if f.name in seen:
                raise FormationError(f"{source}: duplicate formation name {f.name!r} "
                                     f"(formations {seen[f.name]} and {k})")
            seen[f.name] = k
            if f.num_quads != formations[0].num_quads:
                raise FormationError(f"{source}: formation {f.name!r} has {f.num_quads} points, "
                                     f"{formations[0].name!r} has {formations[0].num_quads}")
        duration = float(transformation_duration)
        if not np.isfinite(duration) or duration <= 0:
            raise FormationError(f"{source}: transformation_duration must be positive, got {transformation_duration!r}")
        if planning_latency is not None and not (
                isinstance(planning_latency, (int, float)) and not isinstance(planning_latency, bool)
                and np.isfinite(planning_latency) and planning_latency >= 0):
            raise FormationError(f"{source}: planning_latency must be a number of seconds >= 0, "
                                 f"got {planning_latency!r}")
        self.planning_latency = None if planning_latency is None else float(planning_latency)
        self._formations = formations
        self._index = seen
        self.transformation_duration = duration
        self.source = source
        self._cache = {}

    @property
    def names(self):
        return [f.name for f in self._formations]

    @property
    def num_quads(self):
        return self._formations[0].num_quads

    @property
    def safety_diameter(self):
        return max(f.safety_diameter for f in self._formations)

    def __len__(self):
        return len(self._formations)

    def __iter__(self):
        return iter(self._formations)

    def __getitem__(self, key):
        if isinstance(key, (int, np.integer)) and not isinstance(key, bool):
            if not -len(self) <= key < len(self):
                raise IndexError(f"formation index {key} out of range for {len(self)} formations")
            return self._formations[key]
        if key not in self._index:
            raise KeyError(f"no formation {key!r} in {self.source}; have {self.names}")
        return self._formations[self._index[key]]

    def index(self, name):
        """Position of formation ``name`` in ``names``."""
        return self._index[self[name].name]

    def scaled(self, factor):
        """This library with every formation ``factor`` (> 0) times as large: slots and safety
        diameters scaled, edges and the durations kept (transformations are planned anew)."""
        if not (np.isfinite(factor) and factor > 0):
            raise FormationError(f"{self.source}: scale factor must be positive, got {factor!r}")
        formations = [Formation(f.name, f.positions * factor, f.safety_diameter * factor, edges=f.edges)
                      for f in self._formations]
        return FormationLibrary(formations, self.transformation_duration, self.source, self.planning_latency)

    def transformation(self, a, b, duration=None):
        """Cached ``plan_transformation(self[a], self[b], duration or the library default)``."""
        fa, fb = self[a], self[b]
        duration = self.transformation_duration if duration is None else float(duration)
        key = (fa.name, fb.name, duration)
        if key not in self._cache:
            self._cache[key] = plan_transformation(fa, fb, duration)
        return self._cache[key]

    def transformations(self, duration=None):
        """All M(M-1) transformations as a dict ``{(a, b): Transformation}``."""
        return {(a, b): self.transformation(a, b, duration)
                for a in self.names for b in self.names if a != b}

    @classmethod
    def load(cls, path):
        """Load a library file (schema in the module docstring); raises FormationError."""
        path = os.fspath(path)
        try:
            data = load_yaml(path, what="formation library file")
        except InputFileError as e:
            raise FormationError(str(e)) from None
        return cls.from_dict(data, source=path)

    @classmethod
    def from_dict(cls, data, source="<dict>"):
        """Build from the parsed YAML structure (see the module docstring)."""
        if not isinstance(data, dict):
            raise FormationError(f"{source}: expected a mapping with keys {sorted(_LIBRARY_KEYS)}")
        unknown = set(data) - _LIBRARY_KEYS
        if unknown:
            raise FormationError(f"{source}: unknown key(s) {sorted(unknown)}; expected {sorted(_LIBRARY_KEYS)}")
        for key in ("num_quads", "safety_diameter", "formations"):
            if key not in data:
                raise FormationError(f"{source}: missing key {key!r}")
        num_quads = data["num_quads"]
        if isinstance(num_quads, bool) or not isinstance(num_quads, int) or not 1 <= num_quads <= MAX_QUADS:
            raise FormationError(f"{source}: num_quads must be an integer in 1..{MAX_QUADS}, got {num_quads!r}")
        safety = _number(data["safety_diameter"], f"{source}: safety_diameter", COORDINATE_LIMIT)
        duration = _number(data.get("transformation_duration", DEFAULT_TRANSFORMATION_DURATION),
                           f"{source}: transformation_duration", TIME_LIMIT)
        entries = data["formations"]
        if not isinstance(entries, list) or not entries:
            raise FormationError(f"{source}: formations must be a non-empty list")
        base_dir = os.path.dirname(os.path.abspath(source)) if os.path.exists(source) else os.getcwd()
        formations, names = [], {}
        for k, entry in enumerate(entries):
            where = f"{source}: formations[{k}]"
            if not isinstance(entry, dict):
                raise FormationError(f"{where}: expected a mapping with keys {sorted(_FORMATION_KEYS)}")
            name = entry.get("name")
            if not isinstance(name, str) or not name.strip():
                raise FormationError(f"{where}: 'name' must be a non-empty string, got {name!r}")
            where = f"{source}: formation {name!r}"
            if name in names:
                raise FormationError(f"{source}: duplicate formation name {name!r} (formations {names[name]} and {k})")
            names[name] = k
            unknown = set(entry) - _FORMATION_KEYS
            if unknown:
                raise FormationError(f"{where}: unknown key(s) {sorted(unknown)}; expected {sorted(_FORMATION_KEYS)}")
            sources = [key for key in ("positions", "generator", "points_file") if key in entry]
            if len(sources) != 1:
                raise FormationError(f"{where}: give exactly one of 'positions', 'generator', 'points_file' "
                                     f"(got {sources or 'none'})")
            recenter = entry.get("recenter", False)
            if not isinstance(recenter, bool):
                raise FormationError(f"{where}: recenter must be true or false, got {recenter!r}")
            try:
                if "generator" in entry:
                    positions = _generate(entry["generator"], num_quads, safety)
                    recenter = True  # generators return centred points up to round-off
                elif "points_file" in entry:
                    positions = load_points(os.path.join(base_dir, entry["points_file"]))
                else:
                    positions = entry["positions"]
                positions = np.array(positions, dtype=float) if not isinstance(positions, np.ndarray) else positions
            except (TypeError, ValueError) as e:
                raise FormationError(f"{where}: {e}") from None
            if positions.ndim != 2 or positions.shape[1] != 3:
                raise FormationError(f"{where}: positions must be a list of [x, y, z], got shape {positions.shape}")
            if len(positions) != num_quads:
                raise FormationError(f"{where}: has {len(positions)} points, but num_quads is {num_quads}")
            try:
                check_coordinates(positions, "positions")
            except ValueError as e:
                raise FormationError(f"{where}: {e}") from None
            try:
                formations.append(Formation(name, positions, safety, edges=entry.get("edges"), recenter=recenter))
            except FormationError as e:
                raise FormationError(f"{source}: {e}") from None
        return cls(formations, duration, source, planning_latency=data.get("planning_latency"))


def _number(value, where, limit):
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not np.isfinite(value) \
            or not 0 < value <= limit:
        raise FormationError(f"{where}: expected a positive number up to {limit:g}, got {value!r}")
    return float(value)


def _generate(spec, num_quads, safety):
    if not isinstance(spec, dict) or "kind" not in spec:
        raise FormationError(f"generator must be a mapping with 'kind' "
                             f"(one of {sorted(_GENERATORS)}) and that generator's parameters")
    kind = spec["kind"]
    if kind not in _GENERATORS:
        raise FormationError(f"unknown generator kind {kind!r}; expected one of {sorted(_GENERATORS)}")
    function = _GENERATORS[kind]
    allowed = [p for p in inspect.signature(function).parameters
               if p not in ("num_quads", "safety_diameter", "name", "return_outline")]
    params = {k: v for k, v in spec.items() if k != "kind"}
    unknown = set(params) - set(allowed)
    if unknown:
        raise FormationError(f"unknown key(s) {sorted(unknown)} for generator {kind!r}; "
                             f"expected {allowed}")
    if "spacing" in allowed and "spacing" not in params and kind != "circle":
        params["spacing"] = safety
    try:
        formation = function(num_quads=num_quads, safety_diameter=safety, **params)
    except (TypeError, ValueError) as e:
        raise FormationError(f"generator {kind!r}: {e}") from None
    return formation.positions
