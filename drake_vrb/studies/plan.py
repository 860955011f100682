"""A sweep's runs: every grid point x seed x repetition of every family, each resolved into the
scenario ``drake-vrb simulate`` would run, before anything is launched.

A grid point sets its values in the base scenario's data (as a scenario file with those values
would), random sessions are drawn on that point's scenario (so the cylinders sit on the path it
flies), and every run's scenario is resolved with ``resolve_scenario``; a value the scenario
rejects (or that a system of its diagram rejects: each grid point's diagram is built once)
raises :class:`~drake_vrb.studies.sweep_file.SweepError` naming the sweep file, the family and
the grid point. Each run is keyed by a hash of its resolved scenario
(:func:`scenario_key`).
"""

import dataclasses
import hashlib
import itertools
import typing

from pydrake.common.yaml import yaml_dump, yaml_dump_typed, yaml_load_typed

from drake_vrb.diagram import build_swarm_diagram
from drake_vrb.scenario import Scenario, ScenarioError, resolve_path, resolve_scenario
from drake_vrb.studies.sessions import random_session
from drake_vrb.studies.sweep_file import SweepError, scenario_data


@dataclasses.dataclass(frozen=True)
class Run:
    """One run of a sweep.

    Attributes:
        key: hash of the resolved scenario (and the repetition); names the run's folder.
        family: name of its family.
        params: ``{dotted path: value}`` of its grid point.
        seed: the random session's seed, or None (the base scenario's operator).
        repetition: 0, 1, ... (runs that differ only in it fly identically).
        scenario: the resolved ``LoadedScenario``.
        session: ``{"cylinders", "formation_requests"}`` a random session drew, else empty.
    """

    key: str
    family: str
    params: dict
    seed: int | None
    repetition: int
    scenario: typing.Any
    session: dict


def set_value(data, steps, value):
    """Set the scenario key ``steps`` (from ``sweep_file.parse_path``) in plain data ``data``."""
    for step in steps[:-1]:
        data = data.setdefault(step, {}) if isinstance(step, str) else data[step]
    data[steps[-1]] = value


def library_digest(library):
    """Hash of a formation library's content (names, points, edges, safety diameter and
    transformation duration), so that run keys follow the formations, not where their file is."""
    digest = hashlib.sha256(repr((library.transformation_duration, library.safety_diameter)).encode())
    for formation in library:
        digest.update(formation.name.encode())
        digest.update(formation.positions.tobytes())
        digest.update(repr(formation.safety_diameter).encode())
        if formation.edges is not None:
            digest.update(formation.edges.tobytes())
    return digest.hexdigest()


def scenario_key(scenario, repetition=0):
    """16 hex digits of the SHA-256 of the resolved scenario: its YAML with the formation
    library's content in place of its file name, plus the repetition when it is not 0."""
    config = dataclasses.replace(scenario.config, formations="")
    text = yaml_dump_typed(config, schema=Scenario) + library_digest(scenario.library)
    if repetition:
        text += f"\nrepetition {repetition}"
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def describe_point(params):
    return ", ".join(f"{path} = {value!r}" for path, value in params.items()) or "base scenario"


def point_scenario(family, params, where):
    """The resolved scenario of one grid point of ``family``."""
    data = scenario_data(family.base.config)
    data["formations"] = str(resolve_path(family.base.base_dir, family.base.config.formations).resolve())
    for axis in family.axes:
        set_value(data, axis.steps, params[axis.path])
    config = yaml_load_typed(schema=Scenario, data=yaml_dump(data))
    try:
        loaded = resolve_scenario(config, where, family.base.base_dir)
    except ScenarioError as error:
        raise SweepError(str(error)) from None
    try:  # the systems check their parameters too (e.g. V1 must stay below the top speed)
        build_swarm_diagram(loaded)
    except (ValueError, RuntimeError) as error:
        raise SweepError(f"{where}: {error}") from None
    return loaded


def session_scenario(point, seed, sessions, where):
    """The resolved scenario of the random session ``seed`` at a grid point (``point``, its
    resolved scenario) and what the session drew."""
    try:
        config = random_session(point, seed, sessions.params())
        scenario = resolve_scenario(config, f"{where}, seed {seed}", point.base_dir)
    except ScenarioError as error:
        raise SweepError(str(error)) from None
    except ValueError as error:
        raise SweepError(f"{where}, seed {seed}: {error}") from None
    return scenario, {"cylinders": len(config.obstacles), "formation_requests": len(config.operator.formation_requests)}


def expand(sweep, progress=lambda done, total: None):
    """Every :class:`Run` of ``sweep`` (a ``sweep_file.Sweep``), in order: family, grid point
    (the last axis fastest), seed, repetition. Runs with equal keys are listed once.
    ``progress(done, total)`` is called after each scenario (grid point or session) is made."""
    runs, seen = [], set()
    points = [(family, dict(zip([a.path for a in family.axes], values)))
              for family in sweep.families
              for values in itertools.product(*[axis.values for axis in family.axes])]
    total, done = sum(max(1, family.sessions.count) for family, _ in points), 0
    for family, params in points:
        where = f"{sweep.source}: family '{family.name}', grid point {describe_point(params)}"
        point = point_scenario(family, params, where)
        for seed in family.sessions.seeds or [None]:
            scenario, drawn = (point, {}) if seed is None else session_scenario(point, seed, family.sessions, where)
            for repetition in range(family.repetitions):
                key = scenario_key(scenario, repetition)
                if key not in seen:
                    seen.add(key)
                    runs.append(Run(key, family.name, dict(params), seed, repetition, scenario, drawn))
            done += 1
            progress(done, total)
    return runs
