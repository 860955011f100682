"""SafetyFilter in the swarm diagram: Experiment II flown at 2 m/s (the guarantee on the logged
references, C4 by finite differences, the acceleration box, the flown quads never touching),
and a few sessions of the randomized safety battery."""

import dataclasses
import math

import numpy as np
import pytest
from pydrake.systems.analysis import ApplySimulatorConfig, Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import LogVectorOutput
from scipy.spatial.distance import pdist

from drake_vrb.diagram import build_swarm_diagram, initialize_context
from drake_vrb.math.layouts import FLAT_OUTPUTS, JET_SIZE, POSITION, STATE_SIZE, VRB_POSITION
from drake_vrb.scenario import load_scenario
from drake_vrb.simulation import run_simulation
from drake_vrb.studies.plan import expand
from drake_vrb.studies.sweep_file import load_sweep

PORTS = ("flat_reference", "nominal_reference", "state", "vrb_jet")


def fly(scenario, duration):
    """Simulate the swarm diagram, logging PORTS at every planning tick: {name: (T, ...)}."""
    builder = DiagramBuilder()
    swarm = builder.AddNamedSystem("swarm", build_swarm_diagram(scenario))
    period = scenario.config.rates.planning
    loggers = {name: LogVectorOutput(swarm.GetOutputPort(name), builder, period) for name in PORTS}
    simulator = Simulator(builder.Build())
    ApplySimulatorConfig(scenario.simulator_config(), simulator)
    initialize_context(swarm, simulator.get_mutable_context(), scenario)
    simulator.AdvanceTo(duration)
    context = simulator.get_context()
    n = scenario.num_quads
    data = {name: logger.FindLog(context).data().T for name, logger in loggers.items()}
    return {
        "t": loggers["state"].FindLog(context).sample_times(),
        "reference": data["flat_reference"].reshape(-1, n, JET_SIZE, FLAT_OUTPUTS)[..., :3],
        "nominal": data["nominal_reference"].reshape(-1, n, JET_SIZE, FLAT_OUTPUTS)[..., :3],
        "positions": data["state"].reshape(-1, n, STATE_SIZE)[:, :, POSITION],
        "vrb_velocity": data["vrb_jet"].reshape(-1, 2, JET_SIZE, 3)[:, VRB_POSITION, 1],
    }


@pytest.fixture(scope="module")
def exp2_at_2_m_s(repo):
    scenario = load_scenario(repo / "diagrams" / "paper_exp2_obstacles.yaml")
    dynamics = dataclasses.replace(scenario.config.vrb_dynamics, e1=7.5)   # top speed 2.5 m/s, 2 at 0.8 stick
    config = dataclasses.replace(scenario.config, vrb_dynamics=dynamics)
    scenario = dataclasses.replace(scenario, config=config)
    return scenario, fly(scenario, 14.0)


def surface_distance(positions, obstacles):
    """(T, N, K) horizontal centre distances to the cylinder surfaces (m)."""
    offset = positions[..., None, :2] - obstacles[:, :2]
    return np.linalg.norm(offset, axis=-1) - obstacles[:, 2]


def test_exp2_flown_at_2_m_s_keeps_the_guarantee(exp2_at_2_m_s):
    scenario, run = exp2_at_2_m_s
    c = scenario.safety_constants()
    speed = np.linalg.norm(run["vrb_velocity"][:, :2], axis=-1)
    assert speed.max() >= 1.95, speed.max()                       # the VRB really peaked at 2 m/s
    # the nominal (fields alone) would lose the margin at this speed; the references keep it
    reference, nominal = run["reference"], run["nominal"]
    assert surface_distance(nominal[:, :, 0], scenario.obstacles).min() < c.margin
    assert surface_distance(reference[:, :, 0], scenario.obstacles).min() >= c.margin - 1e-9   # (b)
    assert min(pdist(p * c.metric).min() for p in reference[:, :, 0]) >= c.separation - 1e-9   # (a)
    # the flown quads: bodies outside the cylinders, never touching (c)
    radius = scenario.params.radius
    assert surface_distance(run["positions"], scenario.obstacles).min() > radius
    assert min(pdist(p).min() for p in run["positions"]) > 2 * radius


def test_reference_is_one_c4_trajectory_inside_the_acceleration_box(exp2_at_2_m_s):
    scenario, run = exp2_at_2_m_s
    c = scenario.safety_constants()
    jets, h = run["reference"], scenario.config.rates.planning
    assert np.abs(jets - run["nominal"]).max() > 0.05                 # the filter did change it
    # each jet's Taylor expansion predicts the next one up to the crackle's term, bounded: one
    # C4 trajectory (a jump of 1 mm in position would read ~1e8 m/s^5)
    crackle = 3e4
    for k in range(5):
        taylor = sum(jets[:-1, :, m] * h ** (m - k) / math.factorial(m - k) for m in range(k, 5))
        implied = np.abs(jets[1:, :, k] - taylor).max() * math.factorial(5 - k) / h ** (5 - k)
        assert implied < crackle, (k, implied)
    # central differences of order k match order k + 1: to 2 % while order k + 3 is in the jet,
    # and for the jerk within h crackle / 2 (the crackle jumps where the filter switches)
    for k in range(4):
        difference = (jets[2:, :, k] - jets[:-2, :, k]) / (2 * h)
        error = np.abs(difference - jets[1:-1, :, k + 1]).max()
        bound = 0.02 * np.abs(jets[:, :, k + 1]).max() + 1e-6 if k < 3 else 0.5 * h * crackle
        assert error < bound, (k, error, bound)
    acceleration = jets[:, :, 2]
    assert np.hypot(acceleration[..., 0], acceleration[..., 1]).max() <= c.accel_horizontal + 1e-9
    assert acceleration[..., 2].max() <= c.accel_up + 1e-9 and acceleration[..., 2].min() >= -c.accel_down - 1e-9


@pytest.mark.slow
def test_real_world_battery_sessions(repo, tmp_path):
    """The first session of three real-world families (bench_safety.py --real-world runs all
    54): the throttle held down indoors, a fenced-in flight and full stick at a cylinder
    outdoors -- no collision, no ground contact, no fence breach, every reference margin kept,
    and the flight inside its tracking tube's bounds."""
    sweep = load_sweep(repo / "diagrams" / "sweeps" / "real_world_battery.yaml")
    first = tuple(dataclasses.replace(family, sessions=dataclasses.replace(family.sessions, count=1))
                  for family in sweep.families
                  if family.name in ("indoor throttle down", "outdoor fenced", "outdoor full stick"))
    runs = expand(dataclasses.replace(sweep, families=first))
    assert len(runs) == 3
    for k, run in enumerate(runs):
        summary = run_simulation(run.scenario, tmp_path / str(k), progress=False, replay=False, plots=False)
        safety, tube = summary["safety"], summary["tube"]
        assert summary["collisions"] == summary["ground_contacts"] == summary["fence_breaches"] == 0, run.family
        assert safety["violations"] == 0 and tube["held"], (run.family, tube["exceeded"])
        assert summary["reference_min_separation"] >= safety["separation"] - 1e-6, run.family
        assert tube["peak_tracking_error"] <= tube["allowances"]["pair"], run.family


@pytest.mark.slow
def test_safety_battery_sessions(repo, tmp_path):
    """One random-stick and one full-stick session of five quads and a full-stick session of
    fifty, from the battery (benchmarks/bench_safety.py runs all of them)."""
    runs = expand(load_sweep(repo / "diagrams" / "sweeps" / "safety_battery.yaml"))
    chosen = [next(r for r in runs if r.family == name)
              for name in ("5 quads random sticks", "5 quads full stick", "50 quads full stick")]
    intervened = 0
    for k, run in enumerate(chosen):
        summary = run_simulation(run.scenario, tmp_path / str(k), progress=False, replay=False, plots=False)
        safety = summary["safety"]
        assert summary["collisions"] == 0 and safety["violations"] == 0, run.family
        assert summary["reference_min_separation"] >= safety["separation"] - 1e-6, run.family
        assert (summary["reference_min_obstacle_distance"] or math.inf) >= safety["margin"] - 1e-6, run.family
        intervened += safety["intervening_share"] > 0
    assert intervened >= 2
