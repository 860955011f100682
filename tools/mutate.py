"""Mutation testing of drake-vrb: plant one small fault at a time and see whether the tests notice.

Usage (from the repository root; one mutant at a time, on one core, niced)::

    python tools/mutate.py --list                       # the module groups and their test files
    python tools/mutate.py safety --count               # how many mutants each module yields
    python tools/mutate.py safety --sample 60 --out out/mutation/safety.json
    python tools/mutate.py safety --only drake_vrb/safety/step.py:412:18:cmp_flip
    python tools/mutate.py --report out/mutation/safety.json  # the scores table again

Each mutant is one edit of the source (an AST node's text replaced, the rest of the file
untouched): a comparison flipped (``<`` -> ``>=``) or its boundary shifted (``<`` -> ``<=``), an
arithmetic operator swapped, a term or factor dropped, a unary minus removed, a numeric
constant changed, ``min``/``max`` (and numpy's) swapped, ``and``/``or`` swapped, a condition
negated, an in-place statement removed. Error messages, docstrings, ``raise`` statements and
decorators are left alone. The mutant is written into a private copy of the repository (the
checkout itself is never changed) and the group's test files run against it with ``-x``, a
timeout and ``-m "not slow"``: only the tests that execute a line of the mutant (found by one
traced run of the group's tests per kernel setting; every test for lines run at import or
inside a compiled kernel); a mutant no test executes survives without a run. A mutant is
*killed* when a test fails, *survived* when they all pass, *timeout* when they run too long
(counted as killed), and *invalid* when the mutated module does not even import (not scored);
a test that crashes the process (a kernel writing out of bounds) kills the mutant.

Numba kernels: every mutant runs the tests with the kernels on (their default); a mutant in a
numpy twin (a function the kernels replace, listed per group) that survives runs again with
``DRAKE_VRB_KERNELS=numpy`` (the twins are only reached that way), and is killed if either
run fails. The kernels'
on-disk cache of the mutated module is saved before and restored after each mutant, so only
that module's kernels recompile.

Results are appended to the ``--out`` JSON file as they come (an interrupted run resumes where
it stopped). docs/testing.md explains the operators and lists the equivalent mutants.
"""

import argparse
import ast
import dataclasses
import glob
import json
import os
import pathlib
import random
import shutil
import subprocess
import sys
import tempfile
import time

ROOT = pathlib.Path(__file__).resolve().parent.parent

# Module groups: the modules mutated (in the order they run: the safety-critical first) with the
# size of the sample drawn from each (None: every mutant), the test files that concern them
# (fastest first: -x stops at the first failure), and the numpy twins: functions whose code the
# kernels replace (or that only a twin calls), so that a mutant surviving there runs again with
# DRAKE_VRB_KERNELS=numpy ("*": every function).
GROUPS = {
    "safety": {
        "modules": {"drake_vrb/safety/step.py": 120, "drake_vrb/safety/filter.py": 100,
                    "drake_vrb/safety/tube.py": 40, "drake_vrb/safety/certificates.py": 60,
                    "drake_vrb/safety/braking.py": 40, "drake_vrb/safety/rejoin.py": 35,
                    "drake_vrb/safety/kernels.py": 40, "drake_vrb/safety/near_entries.py": 10},
        "tests": ["tests/safety/test_braking.py", "tests/safety/test_kernels.py", "tests/safety/test_rejoin.py",
                  "tests/safety/test_step.py", "tests/safety/test_tube.py", "tests/safety/test_guarantees.py",
                  "tests/safety/test_filter.py", "tests/safety/test_shapes.py"],
        "twins": {"real_cubic_roots", "brake_dip", "brake_accel_range", "_brake_coefficients", "BrakeDesign.dip_bound",
                  "certificate_value", "pair_certificate", "candidate_pairs", "candidate_pairs_of",
                  "near_obstacle_entries", "accel_certificate", "free_certificates"},
    },
    "transformation": {
        "modules": {"drake_vrb/formations/transformation.py": 80},
        "tests": ["tests/formations/test_transformation.py", "tests/formations/test_transformation_guarantees.py",
                  "tests/formations/test_separation.py", "tests/formations/test_planner.py"],
        "twins": set(),
    },
    "separation": {
        "modules": {"drake_vrb/formations/separation.py": 40, "drake_vrb/formations/check_kernels.py": 20},
        "tests": ["tests/formations/test_separation.py", "tests/formations/test_separation_guarantees.py",
                  "tests/formations/test_transformation.py", "tests/formations/test_transformation_guarantees.py"],
        "twins": {"pair_minimum", "_split", "window_candidates_numpy", "window_reach_numpy", "candidate_pairs"},
    },
    "flatness": {
        "modules": {"drake_vrb/quadrotor/flatness.py": 30},
        "tests": ["tests/quadrotor/test_flatness.py", "tests/quadrotor/test_flatness_guarantees.py",
                  "tests/quadrotor/test_se3.py", "tests/quadrotor/test_controller.py"],
        "twins": "*",
    },
    "se3": {
        "modules": {"drake_vrb/quadrotor/se3.py": 30},
        "tests": ["tests/quadrotor/test_se3.py", "tests/quadrotor/test_se3_guarantees.py",
                  "tests/quadrotor/test_kernels.py", "tests/quadrotor/test_controller.py",
                  "tests/quadrotor/test_linearization.py"],
        "twins": "*",
    },
}

_FLIP = {ast.Lt: ast.GtE, ast.LtE: ast.Gt, ast.Gt: ast.LtE, ast.GtE: ast.Lt, ast.Eq: ast.NotEq,
         ast.NotEq: ast.Eq, ast.Is: ast.IsNot, ast.IsNot: ast.Is, ast.In: ast.NotIn, ast.NotIn: ast.In}
_BOUNDARY = {ast.Lt: ast.LtE, ast.LtE: ast.Lt, ast.Gt: ast.GtE, ast.GtE: ast.Gt}
_ARITH = {ast.Add: ast.Sub, ast.Sub: ast.Add, ast.Mult: ast.Div, ast.Div: ast.Mult, ast.FloorDiv: ast.Div,
          ast.Pow: ast.Mult}
_MINMAX = {"min": "max", "max": "min", "minimum": "maximum", "maximum": "minimum", "argmin": "argmax",
           "argmax": "argmin", "amin": "amax", "amax": "amin", "nanmin": "nanmax", "nanmax": "nanmin"}
_QUIET_CALLS = {"print", "warn", "debug", "info", "warning", "error", "exception"}
# Integer arguments that only shape arrays (a changed one crashes at once: nothing to learn).
_SHAPE_CALLS = {"zeros", "empty", "ones", "full", "eye", "reshape", "swapaxes", "transpose", "stack", "concatenate",
                "column_stack", "zeros_like", "empty_like", "full_like", "arange", "tile", "repeat", "expand_dims"}
_SHAPE_KEYWORDS = {"axis", "dtype", "kind", "keepdims", "output_type", "minlength", "maxsize", "ndmin"}
OPERATORS = ("cmp_flip", "cmp_boundary", "arith", "drop_term", "sign", "const", "minmax", "bool_op",
             "negate", "remove")


@dataclasses.dataclass
class Mutant:
    path: str           # repository-relative file
    line: int
    col: int
    operator: str
    variant: int        # several mutants of one operator at one node
    start: tuple        # (line, col) of the replaced text
    end: tuple
    replacement: str
    description: str
    kernel: bool        # inside a numba-compiled function
    function: str       # the enclosing function (or class) name, "" at module level

    @property
    def key(self):
        return f"{self.path}:{self.line}:{self.col}:{self.operator}" + (f":{self.variant}" if self.variant else "")


def _text(node):
    return ast.unparse(node)


def _is_kernel(function):
    for decorator in function.decorator_list:
        target = decorator.func if isinstance(decorator, ast.Call) else decorator
        name = target.attr if isinstance(target, ast.Attribute) else getattr(target, "id", "")
        if "kernel" in name or "jit" in name:
            return True
    return False


class _Collector(ast.NodeVisitor):
    """Every mutation site of one module."""

    def __init__(self, path, source):
        self.path, self.source = path, source
        self.mutants = []
        self.kernel = False
        self.scope = []          # enclosing class and function names
        self.bound = [set()]     # names bound so far, per function (statement removal of re-bindings)

    # -- helpers
    def add(self, node, operator, replacement, description, variant=0, statement=False):
        extra = node.end_lineno - node.lineno
        if statement:
            text = replacement + "\n" * extra
        else:
            text = "(" + replacement + "\n" * extra + ")"
        self.mutants.append(Mutant(self.path, node.lineno, node.col_offset, operator, variant,
                                   (node.lineno, node.col_offset), (node.end_lineno, node.end_col_offset),
                                   text, description, self.kernel, ".".join(self.scope)))

    # -- skipped subtrees
    def visit_Raise(self, node):
        pass

    def visit_JoinedStr(self, node):
        pass

    def visit_Assert(self, node):
        pass

    def visit_AnnAssign(self, node):
        if node.value is not None:
            self.visit(node.value)   # dataclass defaults (documented settings); not annotations

    def visit_Expr(self, node):
        if isinstance(node.value, ast.Constant) and isinstance(node.value.value, str):
            return  # docstring
        if isinstance(node.value, ast.Call) and _call_name(node.value) in _QUIET_CALLS:
            return
        self.add(node, "remove", "pass", f"removed `{_text(node)[:60]}`", statement=True)
        self.generic_visit(node)

    def _function(self, node):
        outer_kernel = self.kernel
        self.kernel = outer_kernel or _is_kernel(node)
        self.scope.append(node.name)
        args = node.args
        self.bound.append({a.arg for a in args.posonlyargs + args.args + args.kwonlyargs}
                          | ({args.vararg.arg} if args.vararg else set()) | ({args.kwarg.arg} if args.kwarg else set()))
        for default in args.defaults + [d for d in args.kw_defaults if d is not None]:
            self.visit(default)
        for statement in node.body:
            self.visit(statement)
        self.bound.pop()
        self.scope.pop()
        self.kernel = outer_kernel

    visit_FunctionDef = visit_AsyncFunctionDef = _function

    def visit_ClassDef(self, node):
        self.scope.append(node.name)
        for statement in node.body:
            self.visit(statement)
        self.scope.pop()

    # -- statements
    def visit_Assign(self, node):
        targets = node.targets
        rebinding = all(isinstance(t, ast.Name) and t.id in self.bound[-1] for t in targets)
        in_place = all(isinstance(t, (ast.Subscript, ast.Attribute)) for t in targets)
        if (rebinding or in_place) and len(self.bound) > 1:
            self.add(node, "remove", "pass", f"removed `{_text(node)[:60]}`", statement=True)
        self.visit(node.value)
        for target in targets:
            if isinstance(target, ast.Subscript):
                self.visit(target.value)
            for name in ast.walk(target):
                if isinstance(name, ast.Name):
                    self.bound[-1].add(name.id)

    def visit_AugAssign(self, node):
        self.add(node, "remove", "pass", f"removed `{_text(node)[:60]}`", statement=True)
        if type(node.op) in _ARITH:
            copy = ast.parse(_text(node)).body[0]
            copy.op = _ARITH[type(node.op)]()
            self.add(node, "arith", _text(copy), f"`{_text(node)[:50]}` -> `{_text(copy)[:50]}`", statement=True)
        self.visit(node.value)

    def visit_For(self, node):
        for name in ast.walk(node.target):
            if isinstance(name, ast.Name):
                self.bound[-1].add(name.id)
        self.generic_visit(node)

    def visit_Continue(self, node):
        self.add(node, "remove", "pass", "removed `continue`", statement=True)

    def visit_Break(self, node):
        self.add(node, "remove", "pass", "removed `break`", statement=True)

    def _condition(self, node):
        test = node.test
        if not isinstance(test, ast.Compare):   # comparisons get their own flips
            self.add(test, "negate", f"not ({_text(test)})", f"`{_text(test)[:50]}` negated")
        self.generic_visit(node)

    visit_If = visit_While = visit_IfExp = _condition

    # -- expressions
    def visit_Subscript(self, node):
        self.visit(node.value)   # index constants are not mutated (they only crash)
        if not isinstance(node.slice, (ast.Constant, ast.Slice, ast.Tuple)):
            self.visit(node.slice)

    def visit_Compare(self, node):
        for k, op in enumerate(node.ops):
            for operator, table in (("cmp_flip", _FLIP), ("cmp_boundary", _BOUNDARY)):
                if type(op) in table:
                    copy = ast.parse(_text(node), mode="eval").body
                    copy.ops[k] = table[type(op)]()
                    self.add(node, operator, _text(copy), f"`{_text(node)[:50]}` -> `{_text(copy)[:50]}`",
                             variant=k)
        self.generic_visit(node)

    def visit_BinOp(self, node):
        text = _text(node)
        if type(node.op) in _ARITH:
            copy = ast.parse(text, mode="eval").body
            copy.op = _ARITH[type(node.op)]()
            self.add(node, "arith", _text(copy), f"`{text[:50]}` -> `{_text(copy)[:50]}`")
        if isinstance(node.op, (ast.Add, ast.Sub, ast.Mult, ast.Div)):
            self.add(node, "drop_term", _text(node.left), f"`{text[:50]}` -> `{_text(node.left)[:50]}`")
        if isinstance(node.op, (ast.Add, ast.Mult)):
            self.add(node, "drop_term", _text(node.right), f"`{text[:50]}` -> `{_text(node.right)[:50]}`",
                     variant=1)
        self.generic_visit(node)

    def visit_UnaryOp(self, node):
        if isinstance(node.op, ast.USub) and not isinstance(node.operand, ast.Constant):
            self.add(node, "sign", _text(node.operand), f"`{_text(node)[:50]}` -> `{_text(node.operand)[:50]}`")
        if isinstance(node.op, ast.Not):
            self.add(node, "negate", _text(node.operand), f"`{_text(node)[:50]}` -> `{_text(node.operand)[:50]}`")
        self.generic_visit(node)

    def visit_BoolOp(self, node):
        copy = ast.parse(_text(node), mode="eval").body
        copy.op = ast.Or() if isinstance(node.op, ast.And) else ast.And()
        self.add(node, "bool_op", _text(copy), f"`{_text(node)[:50]}` -> `{_text(copy)[:50]}`")
        self.generic_visit(node)

    def visit_Constant(self, node):
        value = node.value
        if isinstance(value, bool):
            self.add(node, "const", repr(not value), f"{value} -> {not value}")
        elif isinstance(value, int):
            new = 1 if value == 0 else value + 1
            self.add(node, "const", repr(new), f"{value} -> {new}")
            if value == 1:
                self.add(node, "const", "0", "1 -> 0", variant=1)
        elif isinstance(value, float) and abs(value) > 1e-100:   # (not the guards against division by 0)
            new = 1.0 if value == 0.0 else 2.0 * value
            self.add(node, "const", repr(new), f"{value!r} -> {new!r}")

    def visit_Call(self, node):
        name = _call_name(node)
        if name in _QUIET_CALLS:
            return
        if name in _MINMAX:
            target = node.func
            if isinstance(target, ast.Name):
                self.add(target, "minmax", _MINMAX[name], f"{name}(...) -> {_MINMAX[name]}(...)")
            else:
                copy = ast.parse(_text(target), mode="eval").body
                copy.attr = _MINMAX[name]
                self.add(target, "minmax", _text(copy), f"{_text(target)} -> {_text(copy)}")
        self.visit(node.func)
        for argument in node.args:
            if not (name in _SHAPE_CALLS and isinstance(argument, (ast.Constant, ast.Tuple))):
                self.visit(argument)
        for keyword in node.keywords:
            if keyword.arg not in _SHAPE_KEYWORDS:
                self.visit(keyword.value)


def _call_name(call):
    func = call.func
    return func.attr if isinstance(func, ast.Attribute) else getattr(func, "id", "")


def collect(path):
    """Every mutant of the module at ``path`` (repository-relative), in source order."""
    source = (ROOT / path).read_text()
    collector = _Collector(path, source)
    collector.visit(ast.parse(source))
    unique = {}
    for mutant in collector.mutants:
        unique.setdefault(mutant.key, mutant)
    return sorted(unique.values(), key=lambda m: (m.line, m.col, m.operator, m.variant))


def apply(source, mutant):
    """The module source with ``mutant`` applied."""
    lines = source.splitlines(keepends=True)
    offsets = [0]
    for line in lines:
        offsets.append(offsets[-1] + len(line.encode()))
    data = source.encode()
    start = offsets[mutant.start[0] - 1] + mutant.start[1]
    end = offsets[mutant.end[0] - 1] + mutant.end[1]
    mutated = (data[:start] + mutant.replacement.encode() + data[end:]).decode()
    ast.parse(mutated)   # a mutant is always valid Python
    return mutated


def sample(mutants, size, seed):
    """``size`` mutants drawn without replacement, in proportion per operator (seeded)."""
    if size is None or len(mutants) <= size:
        return mutants
    rng = random.Random(seed)
    by_operator = {}
    for mutant in mutants:
        by_operator.setdefault(mutant.operator, []).append(mutant)
    chosen = []
    for group in by_operator.values():
        chosen += rng.sample(group, max(1, round(size * len(group) / len(mutants))))
    return sorted(chosen, key=lambda m: (m.path, m.line, m.col, m.operator, m.variant))


class Sandbox:
    """A private copy of the repository (numba caches included, modification times kept) in
    which one module at a time is mutated."""

    def __init__(self):
        self.root = pathlib.Path(tempfile.mkdtemp(prefix="drake-vrb-mutants-"))
        ignore = shutil.ignore_patterns(".git", "out", "*.egg-info", ".venv", ".ruff_cache", ".pytest_cache")
        shutil.copytree(ROOT, self.root / "repo", ignore=ignore, symlinks=True)
        self.repo = self.root / "repo"

    def close(self):
        shutil.rmtree(self.root, ignore_errors=True)

    def run(self, tests, kernels, timeout, extra=()):
        """``(status, seconds, last lines of output)`` of the tests: passed, failed, crashed,
        timeout, error."""
        env = dict(os.environ, PYTHONPATH=str(self.repo), DRAKE_VRB_KERNELS=kernels, PYTHONDONTWRITEBYTECODE="1")
        command = ["nice", "-n", "10", sys.executable, "-m", "pytest", "-x", "-q", "-n", "0", "-p", "no:cacheprovider",
                   "-m", "not slow", "--no-header", *extra, *tests]
        clock = time.perf_counter()
        process = subprocess.Popen(command, cwd=self.repo, env=env, stdout=subprocess.PIPE,
                                   stderr=subprocess.STDOUT, text=True, start_new_session=True)
        try:
            output, _ = process.communicate(timeout=timeout)
        except subprocess.TimeoutExpired:
            os.killpg(process.pid, 9)
            process.communicate()
            return "timeout", time.perf_counter() - clock, ""
        seconds = time.perf_counter() - clock
        tail = "\n".join(output.strip().splitlines()[-3:])
        if process.returncode == 0:
            return "passed", seconds, tail
        if process.returncode == 1:
            return "failed", seconds, tail
        if process.returncode < 0 or "Fatal Python error" in output:
            return "crashed", seconds, tail   # a test crashed the process (e.g. a kernel writing out of bounds)
        return "error", seconds, tail    # collection / import errors, usage errors

    def trace(self, modules, tests, kernels, extra=()):
        """``(which tests run each line {"path:line": [test ids, or "*" for every test]}, the
        tests in collection order, their traced durations in s)`` of ``modules``
        (repository-relative), by one traced run."""
        out = self.root / f"trace-{kernels}.json"
        env = dict(os.environ, PYTHONPATH=str(self.repo), DRAKE_VRB_KERNELS=kernels, PYTHONDONTWRITEBYTECODE="1")
        command = ["nice", "-n", "10", sys.executable, str(self.repo / "tools" / "mutate.py"), "--trace", str(out),
                   *modules, "--", "-q", "-n", "0", "-p", "no:cacheprovider", "-m", "not slow", *extra, *tests]
        result = subprocess.run(command, cwd=self.repo, env=env, capture_output=True, text=True)
        if result.returncode != 0:
            raise SystemExit(f"the traced test run failed ({kernels} kernels):\n{result.stdout[-2000:]}")
        data = json.loads(out.read_text())
        return data["lines"], data["order"], data["durations"]

    def mutate(self, mutant):
        """A context: the sandbox's copy of the module mutated, its kernel cache kept aside."""
        return _Mutated(self.repo, mutant)


class _Mutated:
    def __init__(self, repo, mutant):
        self.file = repo / mutant.path
        self.mutant = mutant

    def __enter__(self):
        self.original = self.file.read_text()
        self.stat = self.file.stat()
        cache = self.file.parent / "__pycache__"
        self.cached = {name: pathlib.Path(name).read_bytes()
                       for name in glob.glob(str(cache / f"{self.file.stem}.*.nb[ic]"))}
        self.file.write_text(apply(self.original, self.mutant))
        return self

    def __exit__(self, *exc):
        self.file.write_text(self.original)
        os.utime(self.file, ns=(self.stat.st_atime_ns, self.stat.st_mtime_ns))
        cache = self.file.parent / "__pycache__"
        for name in glob.glob(str(cache / f"{self.file.stem}.*.nb[ic]")):
            if name not in self.cached:
                os.remove(name)
        for name, data in self.cached.items():
            pathlib.Path(name).write_bytes(data)


def _trace_tests(out, modules, pytest_args):
    """Run pytest with a line tracer on ``modules``: which test executes which line (lines
    run outside a test, at import, or inside a call of a decorated -- possibly caching --
    function count for every test: "*"). Writes ``out`` (JSON)."""
    import threading

    import pytest

    files = {str((pathlib.Path.cwd() / module).resolve()): module for module in modules}
    hits, order, current = {}, [], ["*"]
    wrapped = set()      # code of the functions behind decorators (caches: lru_cache, per_params_constants)

    def recorder(test):
        def local(frame, event, arg):
            if event == "line":
                hits.setdefault(f"{files[frame.f_code.co_filename]}:{frame.f_lineno}", set()).add(test)
            return local
        return local

    def trace(frame, event, arg):
        if frame.f_code.co_filename not in files:
            return None
        # what a cached call computes serves every later test that hits the cache: every test
        caller = frame
        while caller is not None:
            if caller.f_code in wrapped:
                return recorder("*")
            caller = caller.f_back
        return recorder(current[0])

    durations = {}

    class Plugin:
        def pytest_collection_finish(self, session):
            for module in list(sys.modules.values()):
                if getattr(module, "__file__", None) in files:
                    for value in vars(module).values():
                        inner = getattr(value, "__wrapped__", None)
                        if hasattr(inner, "__code__"):
                            wrapped.add(inner.__code__)

        @pytest.hookimpl(hookwrapper=True)
        def pytest_runtest_protocol(self, item, nextitem):
            current[0] = item.nodeid
            order.append(item.nodeid)
            clock = time.perf_counter()
            yield
            durations[item.nodeid] = time.perf_counter() - clock
            current[0] = "*"

    sys.settrace(trace)
    threading.settrace(trace)
    status = pytest.main(list(pytest_args), plugins=[Plugin()])
    sys.settrace(None)
    pathlib.Path(out).write_text(json.dumps({"lines": {k: sorted(v) for k, v in hits.items()}, "order": order,
                                             "durations": durations}))
    return int(status)


def _selected(mutant, lines, order, durations):
    """The tests (in collection order) that run any line of ``mutant``: all of them for a line
    run at import or inside a compiled kernel (no line events there)."""
    found = set()
    for line in range(mutant.start[0], mutant.end[0] + 1):
        found.update(lines.get(f"{mutant.path}:{line}", ()))
    if mutant.kernel or "*" in found:
        return list(order)
    return [test for test in order if test in found]


def run_group(group, args):
    spec = GROUPS[group]
    tests = [t for t in spec["tests"] if (ROOT / t).exists()]
    done = {}
    if args.out and pathlib.Path(args.out).exists():
        done = {r["key"]: r for r in json.loads(pathlib.Path(args.out).read_text())["mutants"]}
    mutants = []
    for module, size in spec["modules"].items():
        mutants += sample(collect(module), args.sample or size, args.seed)
    if args.only:
        mutants = [m for module in spec["modules"] for m in collect(module) if m.key in args.only]
    if args.operators:
        mutants = [m for m in mutants if m.operator in args.operators]
    sandbox = Sandbox()
    try:
        baseline, coverage = {}, {}
        for kernels in ("numba", "numpy"):
            status, seconds, tail = sandbox.run(tests, kernels, timeout=1800, extra=args.pytest_args)
            if status != "passed":
                raise SystemExit(f"{group}: the tests fail before any mutation ({kernels} kernels):\n{tail}")
            baseline[kernels] = seconds
            coverage[kernels] = sandbox.trace(list(spec["modules"]), tests, kernels, args.pytest_args)
            print(f"{group}: baseline {seconds:.0f} s with {kernels} kernels ({len(tests)} test files, "
                  f"{len(coverage[kernels][1])} tests)", flush=True)
        results = [done[m.key] for m in mutants if m.key in done]
        todo = [m for m in mutants if m.key not in done]
        print(f"{group}: {len(mutants)} mutants ({len(mutants) - len(todo)} done before)", flush=True)
        for k, mutant in enumerate(todo):
            with sandbox.mutate(mutant):
                record = {"key": mutant.key, "path": mutant.path, "line": mutant.line, "operator": mutant.operator,
                          "description": mutant.description, "kernel": mutant.kernel, "runs": []}
                twin = spec["twins"] == "*" or mutant.function in spec["twins"]
                modes = ("numba", "numpy") if twin and not mutant.kernel else ("numba",)
                status = "survived"
                for kernels in modes:
                    chosen = _selected(mutant, *coverage[kernels])
                    if not chosen:
                        record["runs"].append({"kernels": kernels, "outcome": "not run: no test executes it"})
                        continue
                    # three times the tests' traced time (tracing slows them) plus start-up; a
                    # mutated kernel module recompiles (tens of seconds) before its tests run
                    timeout = 3 * sum(coverage[kernels][2][test] for test in chosen) + (240 if mutant.kernel else 60)
                    outcome, seconds, tail = sandbox.run(chosen, kernels, timeout, extra=args.pytest_args)
                    record["runs"].append({"kernels": kernels, "outcome": outcome, "seconds": round(seconds, 1),
                                           "tests": len(chosen), "tail": tail})
                    if outcome != "passed":
                        status = {"failed": "killed", "crashed": "killed", "timeout": "timeout",
                                  "error": "invalid"}[outcome]
                        break
                record["status"] = status
            results.append(record)
            print(f"[{k + 1}/{len(todo)}] {status:8s} {mutant.key}  {mutant.description}", flush=True)
            if args.out:
                _save(args.out, results)
        return results
    finally:
        sandbox.close()


def _save(path, results):
    path = pathlib.Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps({"mutants": results}, indent=1))


def report(results):
    """Markdown table of scores per module: killed (incl. timeouts) / (killed + survived)."""
    modules = {}
    for record in results:
        modules.setdefault(record["path"], []).append(record)
    lines = ["| module | mutants | killed | timeout | survived | invalid | score |", "|---|---|---|---|---|---|---|"]
    for path, records in sorted(modules.items()):
        count = {s: sum(r["status"] == s for r in records) for s in ("killed", "timeout", "survived", "invalid")}
        scored = count["killed"] + count["timeout"] + count["survived"]
        score = (count["killed"] + count["timeout"]) / scored if scored else float("nan")
        lines.append(f"| {path} | {len(records)} | {count['killed']} | {count['timeout']} | {count['survived']} | "
                     f"{count['invalid']} | {score:.0%} |")
    survivors = [r for r in results if r["status"] == "survived"]
    if survivors:
        lines += ["", "Survivors:"] + [f"- {r['key']}: {r['description']}" for r in survivors]
    return "\n".join(lines)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("groups", nargs="*", help=f"module groups: {', '.join(GROUPS)}")
    parser.add_argument("--list", action="store_true", help="show the groups, their modules and tests")
    parser.add_argument("--count", action="store_true", help="count the mutants per module and operator")
    parser.add_argument("--show", action="store_true", help="print the mutants instead of running them")
    parser.add_argument("--sample", type=int, help="at most this many mutants per module (stratified by operator; "
                        "default: the group's sizes)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the sample")
    parser.add_argument("--only", nargs="+", help="mutant keys (path:line:col:operator[:variant]) to run")
    parser.add_argument("--operators", nargs="+", choices=OPERATORS, help="only these operators")
    parser.add_argument("--pytest-args", nargs="+", default=[], metavar="ARG",
                        help="more pytest arguments, e.g. --deselect TEST (put it after the groups)")
    parser.add_argument("--out", help="JSON file of results (appended to, resumed from)")
    parser.add_argument("--report", nargs="+", metavar="JSON",
                        help="print the score table of result files (a later file's re-run of a mutant counts)")
    parser.add_argument("--trace", help=argparse.SUPPRESS)   # internal: the traced run (see Sandbox.trace)
    argv = sys.argv[1:] if argv is None else argv
    if "--trace" in argv:
        split = argv.index("--")
        return _trace_tests(argv[argv.index("--trace") + 1], argv[argv.index("--trace") + 2:split], argv[split + 1:])
    args = parser.parse_args(argv)
    if args.list:
        for name, spec in GROUPS.items():
            print(f"{name}:\n  modules: {' '.join(spec['modules'])}\n  tests:   {' '.join(spec['tests'])}")
        return 0
    if args.report:
        merged = {}     # a later file's result of a mutant replaces an earlier one's (a re-run)
        for path in args.report:
            merged.update((r["key"], r) for r in json.loads(pathlib.Path(path).read_text())["mutants"])
        print(report(list(merged.values())))
        return 0
    unknown = [g for g in args.groups if g not in GROUPS]
    if unknown or not args.groups:
        parser.error(f"expected module groups out of {', '.join(GROUPS)}, got {' '.join(unknown) or 'none'}")
    if args.count or args.show:
        for group in args.groups:
            for module, size in GROUPS[group]["modules"].items():
                mutants = collect(module)
                chosen = sample(mutants, args.sample or size, args.seed)
                tally = {op: sum(m.operator == op for m in mutants) for op in OPERATORS}
                print(f"{module}: {len(mutants)} mutants (sample {len(chosen)}); "
                      + ", ".join(f"{op} {n}" for op, n in tally.items() if n))
                if args.show:
                    for mutant in chosen:
                        print(f"  {mutant.key}{' [kernel]' if mutant.kernel else ''}: {mutant.description}")
        return 0
    results = []
    for group in args.groups:
        results += run_group(group, args)
    print(report(results))
    return 0


if __name__ == "__main__":
    sys.exit(main())
