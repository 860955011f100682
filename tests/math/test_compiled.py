"""The parallel kernels give the same results on 1 and 2 threads, kernel by kernel and over a
short flight of the whole diagram.

Each item of a parallel kernel (a quad, a pair, a (quad, shape) entry) is computed by the same
IEEE operations in the serial and the parallel build (no fast-math, nothing summed across
items), so the results are compared for equality: any difference is a bug, not round-off.
"""

import os
import subprocess
import sys

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator

from drake_vrb.diagram import build_swarm_diagram, initialize_context
from drake_vrb.fields import kernels as field_kernels
from drake_vrb.fields.field_system import VectorFieldSystem
from drake_vrb.fields.fields import VectorFieldParams, swarm_profile, v3_pair_field
from drake_vrb.geometry.shapes import cylinder_specs, pack
from drake_vrb.math import compiled
from drake_vrb.quadrotor import kernels as quadrotor_kernels
from drake_vrb.quadrotor.controller import controller_step_compiled
from drake_vrb.quadrotor.flatness import flat_to_state_and_input
from drake_vrb.quadrotor.params import QuadrotorParams
from drake_vrb.quadrotor.plant import rk4_step_compiled
from drake_vrb.quadrotor.se3 import ControllerGains
from drake_vrb.safety import kernels as safety_kernels
from drake_vrb.safety.certificates import free_certificates, pair_certificate
from drake_vrb.safety.filter import SafetyParams, safety_constants
from drake_vrb.scenario import load_scenario

PARALLEL = [k for module in (field_kernels, quadrotor_kernels, safety_kernels) for k in vars(module).values()
            if isinstance(k, compiled.ParallelKernel)]


@pytest.fixture
def threads(monkeypatch):
    """Run a callable with the parallel kernels on 1 and on 2 threads, from one item on."""
    for k in PARALLEL:
        monkeypatch.setattr(k, "min_items", 1)
    previous = compiled.num_threads()

    def run(function):
        results = []
        for count in (1, 2):
            compiled.set_num_threads(count)
            results.append(function())
        compiled.set_num_threads(previous)
        return results
    yield run
    compiled.set_num_threads(previous)


def assert_same(one, two):
    """Equal, element for element (tuples and lists item by item)."""
    if isinstance(one, (tuple, list)):
        assert len(one) == len(two)
        for a, b in zip(one, two):
            assert_same(a, b)
    else:
        assert np.array_equal(np.asarray(one), np.asarray(two), equal_nan=True)


def test_the_kernels_have_parallel_builds():
    assert {k.__name__ for k in PARALLEL} >= {"rk4_kernel", "controller_kernel", "free_certificates_kernel",
                                                "pair_certificate_kernel", "pair_forces_kernel", "gather_kernel",
                                                "cylinders_near_kernel"}


def test_the_parallel_builds_are_cached_apart_from_the_serial_ones():
    """numba's disk cache is keyed by a function's name, line and signature, not by its compile
    options: under one name, the parallel build would load the serial build's machine code from
    the cache and run on one thread."""
    for k in PARALLEL:
        assert k.serial._cache._cache_file._index_path != k.parallel._cache._cache_file._index_path, k.__name__
        assert k.parallel.targetoptions.get("parallel") and not k.serial.targetoptions.get("parallel")


def test_plant_and_controller_steps_do_not_depend_on_the_threads(threads):
    rng = np.random.default_rng(4)
    params = QuadrotorParams.drake_default()
    n = 300
    flat = np.zeros((n, 5, 4))
    flat[:, 0, :3] = rng.uniform(-20, 20, (n, 3))
    flat[:, 1:, :3] = rng.normal(size=(n, 4, 3)) * np.array([1.0, 2.0, 5.0, 20.0])[:, None]
    flat[:, 0, 3] = rng.uniform(-3, 3, n)
    state, _ = flat_to_state_and_input(flat, params)
    state += rng.normal(size=state.shape) * 0.01
    one, two = threads(lambda: controller_step_compiled(flat, state, params, ControllerGains()))
    assert_same(one, two)
    thrusts = one[0]
    one, two = threads(lambda: rk4_step_compiled(state, thrusts, params, 1.0 / 64.0))
    assert_same(one, two)


def test_certificates_do_not_depend_on_the_threads(threads):
    """A crowd flying into two cylinders and each other: failing and holding pairs, obstacle
    entries; the failing pairs come in the same order."""
    rng = np.random.default_rng(5)
    c = safety_constants(SafetyParams(), QuadrotorParams(), 0.6, 1.0 / 64.0)
    n = 600
    x = np.zeros((n, 5, 3))
    x[:, 0, :2] = rng.uniform(0, 25, (n, 2))
    x[:, 0, 2] = 3.0 + rng.normal(size=n) * 0.3
    x[:, 1] = rng.normal(size=(n, 3)) * 2.0
    x[:, 2] = rng.normal(size=(n, 3)) * 3.0
    shapes = pack(cylinder_specs(np.array([[8.0, 8.0, 1.0], [16.0, 14.0, 2.0]])))
    one, two = threads(lambda: free_certificates(x, shapes, c))
    assert one[2] > 1000 and len(one[5]) > 10 and one[1] > 10      # the test covers all three kinds
    assert_same(one, two)
    pairs = one[5]
    one, two = threads(lambda: pair_certificate(x, pairs, c))
    assert_same(one, two)


def test_cylinder_field_does_not_depend_on_the_threads(threads):
    rng = np.random.default_rng(7)
    system = VectorFieldSystem(2000, np.array([[0.0, 0.0, 1.0], [6.0, 2.0, 2.0]]))
    r = rng.uniform(-10, 10, (2000, 3))
    vrb = np.zeros((2, 5, 3))
    one, two = threads(lambda: system._obstacle_field(r, r + 0.1, vrb, np.ones_like(r)))
    assert len(one[0]) > 100
    assert_same(one, two)


def test_v3_does_not_depend_on_the_threads(threads):
    rng = np.random.default_rng(6)
    n = 2000
    r = rng.uniform(0, 20, (n, 3)) * [1, 1, 0.1]
    smoothed = r + rng.normal(size=r.shape) * 0.05
    i, j = np.triu_indices(n, 1)
    close = np.flatnonzero(np.sum((r[i] - r[j]) ** 2, 1) < 1.5 ** 2)
    pairs = np.stack([i[close], j[close]], 1)
    params = VectorFieldParams()
    one, two = threads(lambda: v3_pair_field(r, pairs, params, swarm_profile(params), smoothed))
    assert np.count_nonzero(one) > 100
    assert_same(one, two)


def test_a_flight_does_not_depend_on_the_threads(threads, repo):
    """A quarter second of the 200-quad letters, every parallel kernel on from one item: the
    plant state and the safe references equal on 1 and 2 threads."""
    scenario = load_scenario(repo / "diagrams" / "paper_200_msl.yaml")

    def fly():
        diagram = build_swarm_diagram(scenario)
        simulator = Simulator(diagram)
        context = simulator.get_mutable_context()
        initialize_context(diagram, context, scenario)
        simulator.AdvanceTo(0.25)
        return [diagram.GetOutputPort(name).Eval(context).copy() for name in ("state", "flat_reference")]

    one, two = threads(fly)
    assert_same(one, two)


@pytest.mark.parametrize("setting", ["DRAKE_VRB_THREADS=two", "DRAKE_VRB_THREADS=0", "DRAKE_VRB_KERNELS=fortran"])
def test_a_bad_kernel_setting_is_bad_input_in_one_line(setting, repo):
    name, value = setting.split("=")
    result = subprocess.run([sys.executable, "-m", "drake_vrb.apps.cli", "simulate", "--help"], cwd=repo,
                            env=dict(os.environ, **{name: value}), capture_output=True, text=True)
    assert result.returncode == 2
    assert result.stderr.strip().splitlines() == [result.stderr.strip()]
    assert name in result.stderr and value in result.stderr and "Traceback" not in result.stderr
