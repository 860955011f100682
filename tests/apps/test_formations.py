"""Tests for ``drake-vrb formations show|check`` (drake_vrb/apps/formations.py)."""

import os
import re
import textwrap

import pytest

from drake_vrb.apps.cli import main

REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
FIVE = os.path.join(REPO, "formations", "five_quads.yaml")
MSL = os.path.join(REPO, "formations", "msl_200.yaml")


@pytest.mark.parametrize("path,panels", [(FIVE, 5), (MSL, 3)], ids=["five", "msl"])
def test_show_writes_a_png_with_one_panel_per_formation(tmp_path, capsys, path, panels):
    import matplotlib.image

    out = tmp_path / "library.png"
    assert main(["formations", "show", path, "-o", str(out)]) == 0
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    image = matplotlib.image.imread(str(out))
    assert image.shape[1] > image.shape[0] * 1.5  # panels side by side
    # Magenta edges are drawn (the paper's neighbour lines).
    rgb = image[..., :3]
    magenta = (rgb[..., 0] > 0.8) & (rgb[..., 1] < 0.3) & (rgb[..., 2] > 0.8)
    assert magenta.sum() > 200
    assert f"{panels} formations" in capsys.readouterr().out


def test_check_prints_every_transformation(capsys):
    assert main(["formations", "check", FIVE]) == 0
    out = capsys.readouterr().out
    lines = [line for line in out.splitlines() if " -> " in line]
    assert len(lines) == 20
    names = ["Trapezoid", "Line", "Pentagon", "Pyramid", "Square"]
    pairs = {tuple(re.match(r"\s*(\w+) -> (\w+):", line).groups()) for line in lines}
    assert pairs == {(a, b) for a in names for b in names if a != b}
    for line in lines:
        assert "duration 4 s" in line and "collision-free: yes" in line
        separation = float(re.search(r"min separation ([\d.]+) m", line).group(1))
        assert separation >= 0.6
    assert "all transformations collision-free" in out


def test_check_exits_non_zero_when_a_transformation_collides(tmp_path, capsys):
    path = tmp_path / "tight.yaml"
    path.write_text(textwrap.dedent("""\
        # safety diameter equal to the spacing: Pentagon <-> Line cannot be made collision-free
        num_quads: 5
        safety_diameter: 1.2
        transformation_duration: 4.0
        formations:
          - {name: Pentagon, generator: {kind: polygon, spacing: 1.2}}
          - {name: Line, generator: {kind: line, spacing: 1.2}}
        """))
    assert main(["formations", "check", str(path)]) == 1
    out = capsys.readouterr().out
    assert out.count("NOT collision-free") >= 1
    assert re.search(r"quads \d+ and \d+ come [\d.]+ m apart at t = [\d.]+ s", out)
    assert "not collision-free" in out.splitlines()[-1]


def test_check_duration_override_and_bad_file(tmp_path, capsys):
    assert main(["formations", "check", FIVE, "--duration", "2.5"]) == 0
    assert "duration 2.5 s" in capsys.readouterr().out
    bad = tmp_path / "bad.yaml"
    bad.write_text("num_quads: 5\nsafety_diameter: 0.6\nformations:\n"
                   "  - {name: A, generator: {kind: line}, extra: 1}\n")
    assert main(["formations", "check", str(bad)]) == 2
    err = capsys.readouterr().err
    assert "bad.yaml: formation 'A': unknown key(s) ['extra']" in err


def test_show_without_a_display_writes_a_file_and_says_so(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(["formations", "show", FIVE]) == 0
    assert "no interactive display" in capsys.readouterr().out
    assert (tmp_path / "five_quads.png").stat().st_size > 0
