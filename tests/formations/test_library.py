"""Formation library files: every mistake is named with the file, the formation and the key."""

import textwrap

import numpy as np
import pytest

from drake_vrb import formations as F

GOOD_HEAD = """\
num_quads: 3
safety_diameter: 0.5
formations:
"""


def write(tmp_path, text, name="lib.yaml"):
    path = tmp_path / name
    path.write_text(textwrap.dedent(text))
    return str(path)


def test_file_wrong_number_of_points(tmp_path):
    path = write(tmp_path, GOOD_HEAD + "  - {name: A, positions: [[0, 0, 0], [1, 0, 0]], recenter: true}\n")
    with pytest.raises(F.FormationError, match=r"lib.yaml: formation 'A': has 2 points, but num_quads is 3"):
        F.FormationLibrary.load(path)


def test_file_points_too_close(tmp_path):
    path = write(tmp_path, GOOD_HEAD + "  - {name: Tight, positions: [[-1, 0, 0], [0, 0, 0], [0.3, 0, 0]], "
                                       "recenter: true}\n")
    with pytest.raises(F.FormationError, match=r"lib.yaml: formation 'Tight': points 1 and 2 are 0.3 m apart, "
                                               r"closer than the safety diameter 0.5 m"):
        F.FormationLibrary.load(path)


def test_file_non_finite_value(tmp_path):
    path = write(tmp_path, GOOD_HEAD + "  - {name: Bad, positions: [[-1, 0, 0], [0, .nan, 0], [1, 0, 0]]}\n")
    with pytest.raises(F.FormationError, match=r"lib.yaml: formation 'Bad': position 1 has a non-finite y"):
        F.FormationLibrary.load(path)


@pytest.mark.parametrize("text,match", [
    ("num_quads: 3\nsafety_diameter: 0.5\nspeed: 2\nformations:\n  - {name: A, generator: {kind: line}}\n",
     r"unknown key\(s\) \['speed'\]"),
    (GOOD_HEAD + "  - {name: A, generator: {kind: line}, colour: red}\n",
     r"formation 'A': unknown key\(s\) \['colour'\]"),
    (GOOD_HEAD + "  - {name: A, generator: {kind: line, spacing: 1, sides: 3}}\n",
     r"formation 'A': unknown key\(s\) \['sides'\] for generator 'line'"),
    (GOOD_HEAD + "  - {name: A, generator: {kind: star}}\n",
     r"formation 'A': unknown generator kind 'star'"),
], ids=["library", "formation", "generator", "kind"])
def test_file_unknown_keys(tmp_path, text, match):
    with pytest.raises(F.FormationError, match=match):
        F.FormationLibrary.load(write(tmp_path, text))


def test_file_duplicate_names(tmp_path):
    path = write(tmp_path, GOOD_HEAD + "  - {name: A, generator: {kind: line}}\n"
                                       "  - {name: A, generator: {kind: circle, spacing: 1}}\n")
    with pytest.raises(F.FormationError, match=r"lib.yaml: duplicate formation name 'A' \(formations 0 and 1\)"):
        F.FormationLibrary.load(path)


def test_file_missing_key_and_two_sources(tmp_path):
    with pytest.raises(F.FormationError, match="missing key 'safety_diameter'"):
        F.FormationLibrary.load(write(tmp_path, "num_quads: 3\nformations: []\n"))
    with pytest.raises(F.FormationError, match="exactly one of"):
        F.FormationLibrary.load(write(tmp_path, GOOD_HEAD + "  - {name: A, generator: {kind: line}, "
                                                            "positions: [[0, 0, 0]]}\n"))


def test_file_malformed_yaml(tmp_path):
    with pytest.raises(F.FormationError, match=r"lib.yaml: not valid YAML: .*line 2"):
        F.FormationLibrary.load(write(tmp_path, "num_quads: 5\nsafety_diameter: [1\n"))


def test_file_off_centre_positions_need_recenter(tmp_path):
    path = write(tmp_path, GOOD_HEAD + "  - {name: A, positions: [[0, 0, 0], [1, 0, 0], [2, 0, 0]]}\n")
    with pytest.raises(F.FormationError, match="formation 'A': centroid is at"):
        F.FormationLibrary.load(path)


def test_points_file_and_defaults(tmp_path):
    (tmp_path / "tri.csv").write_text("x,y,z\n# a triangle\n0,0,0\n1,0,0\n0,1,0\n")
    path = write(tmp_path, GOOD_HEAD + "  - {name: Tri, points_file: tri.csv, recenter: true}\n"
                                       "  - {name: Row, generator: {kind: line, spacing: 0.7}}\n")
    library = F.FormationLibrary.load(path)
    assert library.names == ["Tri", "Row"]
    assert library.transformation_duration == F.DEFAULT_TRANSFORMATION_DURATION
    np.testing.assert_allclose(library["Tri"].positions,
                               np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]]) - [1 / 3, 1 / 3, 0])
    assert library[1] is library["Row"] and library.index("Row") == 1
    yaml_points = tmp_path / "pts.yaml"
    yaml_points.write_text("positions: [[0, 0, 0], [2, 0, 0], [0, 2, 0]]\n")
    assert F.from_points("P", str(yaml_points), 1.0).num_quads == 3


def test_library_caches_and_validates_requests(five):
    t = five.transformation("Square", "Line")
    assert five.transformation("Square", "Line") is t
    assert five.transformation("Square", "Line", 6.0) is not t
    assert t.duration == five.transformation_duration
    with pytest.raises(KeyError, match="no formation 'Hexagon'"):
        five["Hexagon"]
    with pytest.raises(F.TransformationError, match="duration"):
        F.plan_transformation(five["Line"], five["Square"], -1.0)
    with pytest.raises(F.TransformationError, match="start has 3 quads"):
        F.plan_transformation(np.zeros((3, 5, 3)), five["Square"], 1.0)


def test_file_planning_latency(tmp_path):
    body = "  - {name: A, positions: [[-1, 0, 0], [0, 0, 0], [1, 0, 0]]}\n"
    path = write(tmp_path, "planning_latency: 1.5\n" + GOOD_HEAD + body)
    library = F.FormationLibrary.load(path)
    assert library.planning_latency == 1.5
    assert F.FormationPlanner(library, "A").planning_latency == 1.5
    assert F.FormationLibrary.load(write(tmp_path, GOOD_HEAD + body, "default.yaml")).planning_latency is None
    with pytest.raises(F.FormationError, match=r"bad.yaml: planning_latency must be a number of seconds >= 0, got -2"):
        F.FormationLibrary.load(write(tmp_path, "planning_latency: -2\n" + GOOD_HEAD + body, "bad.yaml"))
