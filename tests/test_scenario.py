"""Scenario files: the shipped ones load, and are found by the README's names from any folder; each
kind of mistake gives an error naming the key."""

import pathlib

import pytest

from drake_vrb.math.bounded_yaml import InputFileError
from drake_vrb.scenario import ScenarioError, load_scenario
from drake_vrb.shipped import find_file, shipped_files

REPO = pathlib.Path(__file__).resolve().parent.parent
SCENARIOS = sorted((REPO / "diagrams").glob("*.yaml"))

BASE = """
num_quads: 5
formations: {formations}
initial_formation: Trapezoid
initial_vrb: {{position: [0.0, 0.0, 1.5], yaw: 0.0}}
duration: 2.0
"""


def write(tmp_path, text, name="scenario.yaml"):
    path = tmp_path / name
    path.write_text(BASE.format(formations=REPO / "formations" / "five_quads.yaml") + text)
    return path


@pytest.mark.parametrize("path", SCENARIOS, ids=lambda p: p.name)
def test_shipped_scenarios_load(path):
    scenario = load_scenario(path)
    assert scenario.num_quads == scenario.library.num_quads
    assert scenario.config.initial_formation in scenario.library.names


def test_paper_scenarios_are_shipped():
    names = {p.name for p in SCENARIOS}
    assert {"paper_exp1_five_quads.yaml", "paper_exp2_obstacles.yaml", "paper_200_msl.yaml"} <= names


def write_replacing(tmp_path, old, new):
    """The base scenario with ``old`` replaced by ``new``, as bad.yaml."""
    path = tmp_path / "bad.yaml"
    path.write_text(write(tmp_path, "").read_text().replace(old, new))
    return path


# One case per kind of mistake: (edit of the base scenario, what the error must say).
MISTAKES = {
    "unknown nested key": ("controller: {kpp: [1, 2, 3]}\n", r"scenario\.yaml.*unknown key 'controller\.kpp'"),
    "unknown top-level key": ("obstacle: []\n", r"unknown key 'obstacle'.*obstacles"),
    "obstacle on the start": ("obstacles:\n  - {center: [0.3, 0.0], radius: 0.5}\n",
                              r"obstacles\[0\]: the initial formation 'Trapezoid'.*intersects"),
    "non-finite number": ("obstacles:\n  - {center: [5.0, .nan], radius: 0.5}\n",
                          r"obstacles\[0\]\.center\[1\]: expected a finite number"),
    "unknown requested formation": ("operator:\n  formation_requests: [{time: 1.0, formation: Star}]\n",
                                    r"operator.*Star"),
    "wrong type": ("obstacles:\n  - {center: [5.0, 1.0], radius: big}\n",
                   r"scenario\.yaml: 'obstacles\[0\]\.radius': expected a number, got 'big'"),
    "mapping expected": ("quadrotor: {overrides: 5}\n", r"'quadrotor\.overrides': expected a mapping"),
    "negative duration": ("transformation_duration: -2.0\n",
                          r"transformation_duration: expected a value in \[0, 1e\+06\] s .*got -2\.0"),
    "rates off the grid": ("rates: {controller: 0.01}\n",
                           r"rates\.planning .* must be a whole multiple of rates\.controller"),
    "one keyframe": ("operator:\n  keyframes: [{time: 0.0, position: [0, 0, 1]}]\n",
                     r"operator\.keyframes: .* at least 2"),
    "gravity with Drake's plant": ("plant: drake\nquadrotor: {overrides: {gravity: 9.0}}\n",
                                   r"quadrotor\.overrides\.gravity"),
    "YAML syntax": ("obstacles: [{center: [0, 0], radius: 1.0]\n", r"scenario\.yaml: not valid YAML: .*line 7"),
}


@pytest.mark.parametrize("text, message", MISTAKES.values(), ids=MISTAKES.keys())
def test_each_mistake_is_named(tmp_path, text, message):
    with pytest.raises(ScenarioError, match=message):
        load_scenario(write(tmp_path, text))


@pytest.mark.parametrize("old, new, message", [
    ("num_quads: 5", "num_quads: 7", r"bad\.yaml: num_quads: 7 does not match the formation file"),
    ("initial_formation: Trapezoid", "initial_formation: Star", r"initial_formation: 'Star' is not in"),
], ids=["N does not match the formation file", "unknown initial formation"])
def test_inconsistent_values_are_named(tmp_path, old, new, message):
    with pytest.raises(ScenarioError, match=message):
        load_scenario(write_replacing(tmp_path, old, new))


def test_gains_load_and_are_validated(tmp_path):
    scenario = load_scenario(write(tmp_path, "controller: {kp: [6.0, 6.0, 14.0]}\nfields: {obstacle_gain: 2.0}\n"))
    assert scenario.config.controller.kp == [6.0, 6.0, 14.0] and scenario.config.fields.obstacle_gain == 2.0
    with pytest.raises(ScenarioError, match=r"controller\.kv\[1\]: expected a value in \(0, 1e\+06\] 1/s, got -4\.0"):
        load_scenario(write(tmp_path, "controller: {kv: [4.0, -4.0, 9.0]}\n", "bad.yaml"))
    with pytest.raises(ScenarioError, match=r"fields: VectorFieldParams\.swarm_cutoff"):
        load_scenario(write(tmp_path, "fields: {swarm_cutoff: 0.1}\n", "bad2.yaml"))


def scenario_keys(cls, prefix=""):
    import dataclasses
    import typing

    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        if dataclasses.is_dataclass(hints[f.name]):
            yield from scenario_keys(hints[f.name], f"{prefix}{f.name}.")
        else:
            yield f"{prefix}{f.name}"


def test_reference_page_documents_every_key():
    from drake_vrb.scenario import Scenario

    page = (REPO / "docs" / "scenarios.md").read_text()
    missing = [key for key in scenario_keys(Scenario) if f"`{key}`" not in page]
    assert not missing


def test_keyframed_start_is_checked_against_obstacles(tmp_path):
    text = ("obstacles: [{center: [10.0, 0.0], radius: 0.5}]\noperator:\n  keyframes:\n"
            "    - {time: 0.0, position: [10.0, 0.0, 1.0]}\n    - {time: 2.0, position: [12.0, 0.0, 1.0]}\n")
    with pytest.raises(ScenarioError, match=r"obstacles\[0\]: the initial formation"):
        load_scenario(write(tmp_path, text))


def test_numbers_without_a_decimal_point_load_and_duplicate_keys_are_refused(tmp_path):
    scenario = load_scenario(write(tmp_path, "transformation_duration: 5E0\nfields: {obstacle_gain: 2e0}\n"))
    assert scenario.config.transformation_duration == 5.0 and scenario.config.fields.obstacle_gain == 2.0
    with pytest.raises(ScenarioError, match=r"scenario\.yaml: line 8: duplicate key 'duration' \(first given on "
                                            r"line 6\)"):
        load_scenario(write(tmp_path, "plant: swarm_rk4\nduration: 3.0\n"))


@pytest.mark.parametrize("text, message", [
    ("visualization: {representation: mesh}", r"bad\.yaml: visualization: representation: expected one of"),
    ("visualization: {highlight: [2, 5]}", r"bad\.yaml: visualization: highlight: quad indices must be in \[0, 4\]"),
    ("visualization: {replay_mb_per_s: 0.0}", r"bad\.yaml: visualization\.replay_mb_per_s: expected a value in"),
    ("visualization: {highlight_count: -1}", r"bad\.yaml: visualization\.highlight_count: expected a value in"),
])
def test_visualization_keys_are_checked(tmp_path, text, message):
    with pytest.raises(ScenarioError, match=message):
        load_scenario(write(tmp_path, text + "\n", "bad.yaml"))
    good = load_scenario(write(tmp_path, "visualization: {representation: cloud, highlight: [1]}\n"))
    assert good.config.visualization.highlight == [1]


def test_shipped_files_are_found_from_any_folder_by_path_or_short_name(tmp_path, monkeypatch):
    """The README's names work wherever the user stands, with a note saying which file was used;
    a file of that name where the user stands comes first; other names are refused with the
    shipped names."""
    monkeypatch.chdir(tmp_path)
    shipped = REPO / "diagrams" / "paper_exp2_obstacles.yaml"
    for name in ("diagrams/paper_exp2_obstacles.yaml", "./diagrams/paper_exp2_obstacles.yaml",
                 "paper_exp2_obstacles", "paper_exp2_obstacles.yaml"):
        path, note = find_file(name)
        assert path.samefile(shipped), name
        assert note.startswith(f"{name} is not in {tmp_path}") and str(path) in note
    scenario = load_scenario("diagrams/paper_exp2_obstacles.yaml")
    assert scenario.num_quads == 5 and pathlib.Path(scenario.source).samefile(shipped)
    assert "using the scenario shipped with drake-vrb" in scenario.notes[0]
    assert find_file("diagrams/sweeps/battery_5_quads.yaml")[0].samefile(REPO / "diagrams/sweeps/battery_5_quads.yaml")
    assert find_file("safety_battery", "sweep")[0].name == "safety_battery.yaml"
    assert find_file("formations/five_quads.yaml", "formation library")[0].samefile(REPO / "formations/five_quads.yaml")
    # A local file wins over the shipped one of the same name.
    (tmp_path / "diagrams").mkdir()
    write(tmp_path, "", "diagrams/paper_exp2_obstacles.yaml")
    assert find_file("diagrams/paper_exp2_obstacles.yaml") == (pathlib.Path("diagrams/paper_exp2_obstacles.yaml"), None)
    mine = load_scenario("diagrams/paper_exp2_obstacles.yaml")
    assert mine.config.duration == 2.0 and not any("shipped" in note for note in mine.notes)
    # A copy of a shipped scenario whose library is not beside it: the error names the path it looked for.
    (tmp_path / "copy.yaml").write_text(shipped.read_text())
    missing = r"copy.yaml: formations: \.\./formations/five_quads.yaml: no such formation library file"
    with pytest.raises(ScenarioError, match=missing):
        load_scenario("copy.yaml")
    # Not shipped, of the wrong kind, outside the shipped folders, or climbing out of them: refused.
    for name, kind in (("nope.yaml", "scenario"), ("safety_battery", "scenario"), ("paper_exp2_obstacles", "sweep"),
                       ("elsewhere/paper_exp2_obstacles.yaml", "scenario"),
                       ("diagrams/../diagrams/paper_200_msl.yaml", "scenario"), ("five_quads", "scenario")):
        with pytest.raises(InputFileError, match=f"no such {kind} file.*shipped: .*drake-vrb scenarios"):
            find_file(name, kind)
    assert set(shipped_files("scenario")) >= {"paper_exp1_five_quads", "paper_exp2_obstacles", "paper_200_msl",
                                              "battery_5_quads"}
    assert set(shipped_files("sweep")) == {"safety_battery", "speed_vs_clearance", "real_world_battery", "presets"}
