"""The files that ship with drake-vrb -- scenarios (``diagrams/``), sweeps (``diagrams/sweeps/``)
and formation libraries (``formations/``) -- in a source checkout and in an installed wheel
(``drake_vrb/_data/...``), and the names users give them: the paths the README uses, from any
folder, or short names (``paper_exp2_obstacles``). No pydrake here: ``drake-vrb scenarios``
lists them at once.
"""

import pathlib

from drake_vrb.math.bounded_yaml import MAX_YAML_BYTES, InputFileError, read_text

_PACKAGE = pathlib.Path(__file__).resolve().parent


def shipped_file(relative):
    """A file of the project's ``diagrams/`` or ``formations/`` (e.g.
    ``"diagrams/paper_200_msl.yaml"``): in a source checkout, else in the installed package
    (the wheel carries them as ``drake_vrb/_data/...``)."""
    for root in (_PACKAGE.parent, _PACKAGE / "_data"):
        if (root / relative).exists():
            return root / relative
    return _PACKAGE.parent / relative


# The kinds of shipped files: the folders their files are in (a scenario file is one with a
# top-level num_quads, a sweep file one without: diagrams/sweeps holds both).
SHIPPED_KINDS = {"scenario": ("diagrams", "diagrams/sweeps"), "sweep": ("diagrams/sweeps",),
                 "formation library": ("formations",)}


def shipped_files(kind):
    """``{short name: path}`` of the shipped files of ``kind`` (a key of :data:`SHIPPED_KINDS`),
    e.g. ``{"paper_exp2_obstacles": .../diagrams/paper_exp2_obstacles.yaml, ...}``."""
    found = {}
    for folder in SHIPPED_KINDS[kind]:
        for path in sorted(shipped_file(folder).glob("*.yaml")):
            if kind == "formation library" or (kind == "scenario") == _is_scenario_file(path):
                found.setdefault(path.stem, path)
    return found


def _is_scenario_file(path):
    return any(line.startswith("num_quads:") for line in read_text(path, MAX_YAML_BYTES, "file").splitlines())


def find_file(name, kind="scenario"):
    """``(path, note)`` of the file a user names: ``name`` itself where it exists (note None);
    else the shipped file it names -- by the path the README gives
    (``diagrams/paper_exp2_obstacles.yaml``, from any folder) or by its short name
    (``paper_exp2_obstacles``) -- and a note that says so. A ScenarioError names the shipped
    files of ``kind`` when neither matches."""
    path = pathlib.Path(name)
    if path.exists():
        return path, None
    files = shipped_files(kind)
    relative = path.as_posix().removeprefix("./")
    found = next((file for file in files.values() if shipped_relative(file) == relative), None)
    if found is None and path.parent == pathlib.Path("."):
        found = files.get(path.stem)
    if found is None:
        raise InputFileError(f"{name}: no such {kind} file, and no {kind} of that name ships with drake-vrb "
                            f"(shipped: {', '.join(files)}; `drake-vrb scenarios` lists them with their paths)")
    return found, f"{name} is not in {pathlib.Path.cwd()}: using the {kind} shipped with drake-vrb, {found}"


def shipped_relative(path):
    """A shipped file's name in the project (``diagrams/paper_exp2_obstacles.yaml``)."""
    for root in (_PACKAGE / "_data", _PACKAGE.parent):
        if path.is_relative_to(root):
            return path.relative_to(root).as_posix()
    return path.as_posix()


def describe_shipped(path):
    """A shipped file's title: the first line of its header comment, up to a colon."""
    for line in read_text(path, MAX_YAML_BYTES, "shipped file").splitlines():
        if line.startswith("#") and line.strip("# "):
            return line.strip("# ").split(": ")[0].removesuffix(".")
    return ""
