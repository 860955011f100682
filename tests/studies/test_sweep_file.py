"""Sweep files: families merge over the top level, axes follow the scenario schema, and every
mistake is an error naming the sweep file and the key."""

import re

import pytest

from drake_vrb.studies.sweep_file import (
    FamilyConfig,
    OutputsConfig,
    SessionsConfig,
    SweepConfig,
    SweepError,
    load_sweep,
    parse_path,
)

BASE = """
num_quads: 5
formations: {formations}
obstacles: [{{center: [6.0, 0.0], radius: 0.5}}]
duration: 2.0
"""


@pytest.fixture
def write(tmp_path, repo):
    (tmp_path / "base.yaml").write_text(BASE.format(formations=repo / "formations" / "five_quads.yaml"))

    def write_sweep(text):
        path = tmp_path / "sweep.yaml"
        path.write_text(text)
        return path
    return write_sweep


def test_families_merge_over_the_top_level_in_file_order(write):
    sweep = load_sweep(write("""
scenario: base.yaml
grid: {vrb_dynamics.e1: [3, 4.5], fields.obstacle_gain: [2.0]}
sessions: {duration: 7.0}
repetitions: 2
outputs: {logs: true}
families:
  - {name: a}
  - {name: b, grid: {fields.obstacle_gain: null, "controller.kp[2]": [10.0, 15.0]}, sessions: {count: 3}}
"""))
    a, b = sweep.families
    assert [axis.path for axis in a.axes] == ["vrb_dynamics.e1", "fields.obstacle_gain"]
    assert a.axes[0].values == (3.0, 4.5) and all(isinstance(v, float) for v in a.axes[0].values)
    assert a.sessions.count == 0 and a.repetitions == 2
    assert [axis.path for axis in b.axes] == ["vrb_dynamics.e1", "controller.kp[2]"]
    assert b.sessions.count == 3 and b.sessions.duration == 7.0 and b.sessions.seeds == [0, 1, 2]
    assert b.sessions.params().num_cylinders == tuple(SessionsConfig().num_cylinders)
    assert sweep.outputs.logs and not sweep.outputs.replays
    assert a.base.num_quads == 5


def test_a_sweep_without_families_is_one_named_after_its_base(write):
    sweep = load_sweep(write("scenario: base.yaml\ngrid: {quadrotor.preset: [drake_default, crazyflie]}\n"))
    (family,) = sweep.families
    assert family.name == "base" and family.axes[0].values == ("drake_default", "crazyflie")


@pytest.mark.parametrize("path, steps", [
    ("vrb_dynamics.e1", ("vrb_dynamics", "e1")),
    ("obstacles[1].center[0]", ("obstacles", 1, "center", 0)),
    ("quadrotor.overrides.mass", ("quadrotor", "overrides", "mass")),
    ("a..b", None), ("a[x]", None), ("", None), ("1a", None),
])
def test_parse_path(path, steps):
    assert parse_path(path) == steps


@pytest.mark.parametrize("text, key, message", [
    ("scenario: base.yaml\ngrd: {}\n", "grd", "unknown key 'grd'"),
    ("scenario: base.yaml\nsessions: {cont: 1}\n", "sessions.cont", "unknown key 'sessions.cont'"),
    ("scenario: base.yaml\nfamilies: [{name: a, outputs: {}}]\n", "families[0].outputs", "unknown key"),
    ("scenario: base.yaml\ngrid: {vrb_dynamics.e9: [1.0]}\n", "vrb_dynamics.e9", "unknown scenario key"),
    ("scenario: base.yaml\ngrid: {vrb_dynamic.e1: [1.0]}\n", "vrb_dynamic.e1", "unknown scenario key 'vrb_dynamic'"),
    ("scenario: base.yaml\ngrid: {vrb_dynamics.e1: [3.0, fast]}\n", "vrb_dynamics.e1'[1]", "got 'fast'"),
    ("scenario: base.yaml\ngrid: {num_quads: [5.5]}\n", "num_quads'[0]", "expected an integer"),
    ("scenario: base.yaml\ngrid: {visualization.edges: [1]}\n", "visualization.edges'[0]", "expected true or false"),
    ("scenario: base.yaml\ngrid: {fields: [1.0]}\n", "'fields'", "is a group of keys"),
    ("scenario: base.yaml\ngrid: {initial_vrb.position: [[0, 0, 1]]}\n", "initial_vrb.position'[0]",
     "element by element"),
    ("scenario: base.yaml\ngrid: {controller.kp: [1.0]}\n", "controller.kp", "is a list; sweep one element"),
    ("scenario: base.yaml\ngrid: {\"obstacles[3].radius\": [1.0]}\n", "obstacles[3]", "has 1 entries"),
    ("scenario: base.yaml\ngrid: {duration.x: [1.0]}\n", "duration.x", "'duration' is a value"),
    ("scenario: base.yaml\ngrid: {vrb_dynamics.e1: []}\n", "vrb_dynamics.e1", "non-empty list"),
    ("scenario: base.yaml\ngrid: {vrb_dynamics.e1: [3, 3.0]}\n", "vrb_dynamics.e1", "listed twice"),
    ("scenario: base.yaml\ngrid: {vrb_dynamics.e1: 3}\n", "vrb_dynamics.e1", "expected a list of values"),
    ("scenario: base.yaml\ngrid: {duration: [3.0]}\nsessions: {count: 2}\n", "duration",
     "random sessions set 'duration'"),
    ("scenario: base.yaml\nsessions: {count: -1}\n", "sessions.count", "expected a number of sessions"),
    ("scenario: base.yaml\nsessions: {num_cylinders: [3, 1]}\n", "sessions.num_cylinders", "min <= max"),
    ("scenario: base.yaml\nsessions: {radius: [0.0, 1.0]}\n", "sessions.radius", "min <= max"),
    ("scenario: base.yaml\nsessions: {earliest: 40.0}\n", "sessions.earliest", "duration"),
    ("scenario: base.yaml\nrepetitions: 0\n", "repetitions", "positive integer"),
    ("scenario: missing.yaml\n", "scenario", "no such file"),
    ("grid: {}\n", "scenario", "path of the base scenario"),
    ("scenario: base.yaml\nfamilies: [{name: a}, {name: a}]\n", "families[1].name", "used twice"),
    ("scenario: base.yaml\nrepetitions: two\n", "sweep.yaml", "repetitions"),
    ("[1, 2]\n", "sweep.yaml", "expected a mapping"),
    ("scenario: base.yaml\ngrid: {a: [1\n", "sweep.yaml", "cannot read YAML"),
])
def test_errors_name_the_file_and_the_key(write, text, key, message):
    path = write(text)
    with pytest.raises(SweepError) as error:
        load_sweep(path)
    assert str(error.value).startswith(str(path)), error.value
    assert key in str(error.value) and message in str(error.value), error.value


def test_a_base_scenario_error_names_the_sweep_and_the_scenario(write, tmp_path):
    (tmp_path / "bad.yaml").write_text("num_quads: 4\nformations: base.yaml\n")
    with pytest.raises(SweepError, match=r"sweep.yaml: scenario: .*bad.yaml"):
        load_sweep(write("scenario: bad.yaml\n"))


def test_docs_list_every_sweep_file_key(repo):
    text = (repo / "docs" / "sweeps.md").read_text()
    keys = (set(SweepConfig.__dataclass_fields__) | set(FamilyConfig.__dataclass_fields__)) - {"sessions", "outputs"}
    keys |= {f"sessions.{name}" for name in SessionsConfig.__dataclass_fields__}
    keys |= {f"outputs.{name}" for name in OutputsConfig.__dataclass_fields__}
    missing = sorted(key for key in keys if not re.search(rf"`{re.escape(key)}`", text))
    assert not missing, f"docs/sweeps.md does not describe {missing}"
