"""Input files are read with bounded cost and clear errors: alias bombs, duplicate keys, sizes,
binary files, devices and FIFOs; YAML 1.2 floats are numbers."""

import os
import time

import pytest

from drake_vrb.formations.formation import FormationError
from drake_vrb.formations.library import FormationLibrary
from drake_vrb.math.bounded_yaml import MAX_ALIAS_EXPANSION, InputFileError, load_yaml, read_text

# "Billion laughs": 9 levels of 9 aliases = 9^9 (387 million) strings from a few hundred bytes.
LAUGHS = "".join(f"{name}: &{name} [{','.join([f'*{previous}'] * 9) if previous else ','.join(['lol'] * 9)}]\n"
                 for previous, name in zip([None, *"abcdefgh"], "abcdefghi"))


def test_an_alias_bomb_in_a_formation_library_fails_fast(tmp_path):
    path = tmp_path / "bomb.yaml"
    path.write_text("num_quads: 3\nsafety_diameter: 0.5\n_laughs:\n"
                    + "".join("  " + line + "\n" for line in LAUGHS.splitlines())
                    + "formations:\n  - {name: A, positions: *i}\n")
    assert len(path.read_bytes()) < 430  # the size of the report's 419-byte bomb
    start = time.perf_counter()
    with pytest.raises(FormationError, match=r"bomb\.yaml: line \d+: aliases expand the document beyond "
                                             rf"{MAX_ALIAS_EXPANSION} extra nodes"):
        FormationLibrary.load(path)
    assert time.perf_counter() - start < 1.0


def test_aliases_within_the_bound_work_like_drakes_loader():
    data = load_yaml(data="_template: &t {gain: 2.0, sigma: 0.5}\nfields: *t\nother: {<<: *t, gain: 3.0}\n")
    assert data == {"fields": {"gain": 2.0, "sigma": 0.5}, "other": {"gain": 3.0, "sigma": 0.5}}
    assert "_template" in load_yaml(data="_template: 1\n", private=True)


@pytest.mark.parametrize("text, message", [
    ("a: &a [*a]\n", r"line 1: a recursive alias"),
    ("a: " + "[" * 2000 + "]" * 2000 + "\n", r"not valid YAML: .*nesting depth"),
    ("a: 1\nb:\n  c: 2\n  c: 3\n", r"line 4: duplicate key 'c' \(first given on line 3\)"),
    ("a: [1, 2\n", r"not valid YAML: .*line 2"),
    ("a: 1\n---\nb: 2\n", r"not valid YAML: expected a single document"),
    ("x: !!python/object/apply:os.system ['true']\n", r"not valid YAML: .*could not determine a constructor"),
])
def test_malformed_yaml_is_named(text, message):
    with pytest.raises(InputFileError, match=message):
        load_yaml(data=text, source="s.yaml")


def test_numbers_in_yaml_1_2_form_are_floats():
    data = load_yaml(data="a: 1e6\nb: -2.5E-3\nc: .5e+2\nd: 1.0e6\ne: '1e6'\nf: 7\ng: 0x10\n")
    assert data == {"a": 1e6, "b": -2.5e-3, "c": 50.0, "d": 1e6, "e": "1e6", "f": 7, "g": 16}
    assert isinstance(data["a"], float) and isinstance(data["f"], int)


def test_files_that_are_not_small_regular_text_are_refused(tmp_path):
    binary = tmp_path / "binary.yaml"
    binary.write_bytes(bytes(range(256)))
    with pytest.raises(InputFileError, match=r"binary\.yaml: not a UTF-8 text file \(byte 0x80 at offset 128\)"):
        load_yaml(binary, what="formation library file")
    large = tmp_path / "large.yaml"
    large.write_text("# " + "x" * 2000 + "\n")
    with pytest.raises(InputFileError, match=r"large\.yaml: 2003 bytes, larger than the limit"):
        read_text(large, max_bytes=1000)
    fifo = tmp_path / "fifo.yaml"
    os.mkfifo(fifo)  # opening it would block until a writer comes
    for path, message in ((fifo, "not a regular file"), ("/dev/zero", "not a regular file"),
                          (tmp_path, "is a directory"), (tmp_path / "missing.yaml", "no such scenario file")):
        with pytest.raises(InputFileError, match=message):
            load_yaml(path, what="scenario file")
