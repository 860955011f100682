"""The package's shape: dependencies flow one way through the stages, no private names cross
modules, imports sit at module top, every system documents and exposes its ports, and no module
grows past about 450 lines."""

import ast
import importlib
import inspect
import pathlib
import pkgutil
import re

import pytest
from pydrake.systems.framework import LeafSystem

import drake_vrb

PACKAGE = pathlib.Path(drake_vrb.__file__).parent
# The stages in diagram order: a module may import from its own stage and the ones before it.
STAGES = ["math", "geometry", "mavlink", "quadrotor", "environment", "vrb", "formations", "fields", "safety",
          "operator_input", "monitoring", "faults", "vehicles", "shipped", "ranges", "feasibility", "world_checks",
          "scenario", "diagram", "simulation", "analysis", "studies", "apps"]
# Imports allowed inside functions: optional dependencies or ones whose import has a side effect
# that must wait (pymavlink reads MAVLINK20, pyplot picks a backend, ray reads whether it may
# listen beyond loopback).
LAZY_IMPORTS = {"pygame", "pymavlink", "msgpack", "matplotlib.pyplot", "matplotlib", "ray"}
MAX_LINES = 450


def modules():
    names = [drake_vrb.__name__]
    names += [m.name for m in pkgutil.walk_packages(drake_vrb.__path__, "drake_vrb.")]
    return sorted(names)


def source_path(name):
    path = PACKAGE.joinpath(*name.split(".")[1:])
    return path / "__init__.py" if path.is_dir() else path.with_suffix(".py")


def is_module(name):
    return source_path(name).exists()


def project_imports(name):
    """``(imported module, imported names, line, nested)`` of every import of the package in
    module ``name``; ``from a.b import c`` counts as an import of ``a.b.c`` when that is a
    module."""
    tree = ast.parse(source_path(name).read_text())
    nested = {id(node) for function in ast.walk(tree)
              if isinstance(function, (ast.FunctionDef, ast.AsyncFunctionDef))
              for node in ast.walk(function)}
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                out.append((alias.name, [], node.lineno, id(node) in nested))
        elif isinstance(node, ast.ImportFrom) and node.module:
            names = [alias.name for alias in node.names]
            submodules = [f"{node.module}.{n}" for n in names if is_module(f"{node.module}.{n}")]
            if submodules and node.module.startswith("drake_vrb"):
                out.extend((module, [], node.lineno, id(node) in nested) for module in submodules)
            else:
                out.append((node.module, names, node.lineno, id(node) in nested))
    return out


def stage(name):
    parts = name.split(".")
    return STAGES.index(parts[1]) if len(parts) > 1 else len(STAGES)


def test_dependencies_flow_one_way_through_the_stages():
    wrong = [f"{name} imports {imported} (line {line})"
             for name in modules() for imported, _, line, _ in project_imports(name)
             if imported.startswith("drake_vrb.") and stage(imported) > stage(name)]
    assert not wrong, "\n".join(wrong)


def test_no_import_cycles():
    graph = {name: {imported for imported, *_ in project_imports(name)
                    if imported.startswith("drake_vrb") and imported != name}
             for name in modules()}
    visiting, done, cycles = [], set(), []

    def visit(name):
        if name in done:
            return
        if name in visiting:
            cycles.append(visiting[visiting.index(name):] + [name])
            return
        visiting.append(name)
        for imported in sorted(graph.get(name, ())):
            visit(imported)
        visiting.pop()
        done.add(name)

    for name in graph:
        visit(name)
    assert not cycles, "\n".join(" -> ".join(cycle) for cycle in cycles)


def test_no_private_names_cross_modules():
    private = [f"{name} imports {imported}.{n} (line {line})"
               for name in modules() for imported, names, line, _ in project_imports(name)
               for n in names if imported.startswith("drake_vrb") and n.startswith("_")]
    assert not private, "\n".join(private)


def test_imports_are_at_module_top():
    tree_imports = []
    for name in modules():
        tree = ast.parse(source_path(name).read_text())
        for function in ast.walk(tree):
            if not isinstance(function, (ast.FunctionDef, ast.AsyncFunctionDef)):
                continue
            for node in ast.walk(function):
                if isinstance(node, ast.Import):
                    imported = [alias.name for alias in node.names]
                elif isinstance(node, ast.ImportFrom):
                    imported = [node.module]
                else:
                    continue
                tree_imports += [f"{name}:{node.lineno} imports {m} in {function.name}()"
                                 for m in imported if m not in LAZY_IMPORTS]
    assert not tree_imports, "\n".join(tree_imports)


def test_modules_stay_small():
    long = [f"{name}: {len(source_path(name).read_text().splitlines())} lines"
            for name in modules() if len(source_path(name).read_text().splitlines()) > MAX_LINES]
    assert not long, "\n".join(long)


def leaf_systems():
    """``{path: (class, source code)}`` of every LeafSystem the package defines."""
    found = {}
    for name in modules():
        module = importlib.import_module(name)
        for _, cls in inspect.getmembers(module, inspect.isclass):
            if cls.__module__ == name and issubclass(cls, LeafSystem):
                found[f"{name}.{cls.__qualname__}"] = cls
        # Scalar-type templates (TemplateSystem): their default instantiation, whose class is
        # written inside the template's defining function.
        for _, template in inspect.getmembers(module, lambda x: hasattr(x, "_T_list")):
            found[f"{name}.{template.name}"] = template[None]
    return found


SYSTEMS = leaf_systems()


def class_source(klass):
    try:
        return inspect.getsource(klass)
    except OSError:  # a TemplateSystem's class: the code of its defining function
        tree = ast.parse(inspect.getsource(inspect.getmodule(klass)))
        template = klass.__name__.split("\U0001d4e3")[0]
        function = next(node for node in tree.body
                        if isinstance(node, ast.FunctionDef) and node.name == template)
        return ast.unparse(function)


def declared_ports(cls):
    """``(kind, name)`` of every port declared with a literal name in the class's own code or
    its bases' (kind ``input`` or ``output``)."""
    ports = set()
    for klass in inspect.getmro(cls):
        if klass.__module__.startswith("drake_vrb"):
            code = class_source(klass)
            for kind, port in re.findall(r'Declare\w*?(Input|Output)Port\(\s*[\'"](\w+)[\'"]', code):
                ports.add((kind.lower(), port))
    return ports


def test_every_system_is_found():
    assert len(SYSTEMS) >= 15, sorted(SYSTEMS)


@pytest.mark.parametrize("path", sorted(SYSTEMS))
def test_systems_document_and_expose_their_ports(path):
    cls = SYSTEMS[path]
    doc = inspect.getdoc(cls) or ""
    assert ".. pydrake_system::" in doc, f"{path}: no pydrake_system block"
    block = doc.split(".. pydrake_system::", 1)[1]
    for kind, port in declared_ports(cls):
        assert re.search(rf"^\s*- {port}\b", block, re.M), f"{path}: port {port} not in the block"
        accessor = f"get_{port}_{kind}_port"
        assert hasattr(cls, accessor), f"{path}: no {accessor}()"


def test_the_package_docstring_names_the_stages_in_their_order():
    """``drake_vrb``'s docstring lays the package out: every stage, in the order above."""
    positions = [drake_vrb.__doc__.find(f"``{name}``") for name in STAGES]
    assert -1 not in positions, [name for name, at in zip(STAGES, positions) if at < 0]
    assert positions == sorted(positions)
