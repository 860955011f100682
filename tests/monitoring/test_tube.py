"""The tube monitor: the disturbance it measures is the push the loop feels, and a flight in
the real world stays inside the tube computed from what the monitor measured."""

import dataclasses

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource

from drake_vrb.environment.config import DisturbanceConfig
from drake_vrb.monitoring.tube import TUBE, TubeMonitor, tube_report
from drake_vrb.quadrotor.controller import FlatnessController
from drake_vrb.quadrotor.linearization import hover_flat_reference
from drake_vrb.quadrotor.params import QuadrotorParams
from drake_vrb.quadrotor.plant import SwarmQuadrotorPlant, hover_state
from drake_vrb.quadrotor.se3 import ControllerGains
from drake_vrb.safety.filter import SafetyParams
from drake_vrb.safety.tube import tracking_tube
from drake_vrb.scenario import load_scenario
from drake_vrb.simulation import run_simulation

H = 1.0 / 128.0


def pushed_hover(force, seconds=6.0):
    """One of Drake's quadrotors holding a hover reference while a constant world force
    ``force`` (N) pushes it; the TubeMonitor's output at the end."""
    params, gains = QuadrotorParams.drake_default(), ControllerGains()
    builder = DiagramBuilder()
    plant = builder.AddSystem(SwarmQuadrotorPlant(1, params, time_step=H))
    controller = builder.AddSystem(FlatnessController(1, params, gains))
    reference = builder.AddSystem(ConstantVectorSource(hover_flat_reference((0.0, 0.0, 2.0)).reshape(-1)))
    push = builder.AddSystem(ConstantVectorSource(np.asarray(force, dtype=float)))
    env_tube = dataclasses.replace(tracking_tube_ideal(), disturbance={"peak": (10.0, 10.0), "mean": (10.0, 10.0)})
    monitor = builder.AddSystem(TubeMonitor(1, gains, H, env_tube, (1.0, 1.0)))
    builder.Connect(reference.get_output_port(), controller.get_flat_reference_input_port())
    builder.Connect(plant.get_state_output_port(), controller.get_state_input_port())
    builder.Connect(controller.get_rotor_thrusts_output_port(), plant.get_rotor_thrusts_input_port())
    builder.Connect(push.get_output_port(), plant.get_external_force_input_port())
    for name in ("state", "estimated_state"):
        builder.Connect(plant.get_state_output_port(), monitor.GetInputPort(name))
    builder.Connect(reference.get_output_port(), monitor.get_flat_reference_input_port())
    diagram = builder.Build()
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    plant.set_swarm_state(plant.GetMyMutableContextFromRoot(context), hover_state([[0.0, 0.0, 2.0]]))
    simulator.AdvanceTo(seconds)
    return monitor.get_tube_output_port().Eval(monitor.GetMyContextFromRoot(context)), params


def tracking_tube_ideal():
    from drake_vrb.environment.config import EnvironmentConfig, resolve_environment
    params = QuadrotorParams.drake_default()
    env, _ = resolve_environment(EnvironmentConfig(), "drake_default", params, 2.0, H, 1)
    return tracking_tube(env, ControllerGains(), SafetyParams(), params, H, 0.6)


def test_a_steady_push_is_measured_as_its_acceleration():
    """A constant horizontal force F on a hovering quad: once settled the loop holds it off by
    F / (m kp) with no acceleration, so the disturbance the monitor measures is F / m; while
    the quad tilts into the push the attitude loop's lag adds to it (the realized
    acceleration trails the command), so the 0.25 s averages peak between F / m and 1.5 F / m;
    the vertical part stays at the tilt's second-order thrust loss; the peak error is the
    steady offset F / (m kp) within the loop's overshoot."""
    force = np.array([0.6, -0.3, 0.0])
    values, params = pushed_hover(force)
    push = np.linalg.norm(force) / params.mass
    assert push * 0.999 <= values[TUBE["mean_disturbance_horizontal"]] <= 1.5 * push
    assert values[TUBE["disturbance_horizontal"]] >= values[TUBE["mean_disturbance_horizontal"]]
    weaker, _ = pushed_hover(0.5 * force)
    assert weaker[TUBE["mean_disturbance_horizontal"]] == pytest.approx(
        0.5 * values[TUBE["mean_disturbance_horizontal"]], rel=0.02)   # the loop is linear near hover
    assert values[TUBE["mean_disturbance_vertical"]] < 0.05 * push
    steady = push / ControllerGains().kp[0]
    assert steady <= values[TUBE["tracking_error"]] < 1.2 * steady
    assert values[TUBE["samples"]] == pytest.approx(6.0 / H, abs=2)


@pytest.mark.slow
def test_a_flight_in_wind_and_gnss_stays_inside_the_tube_of_its_measured_bounds(repo, tmp_path):
    """The paper's first experiment in outdoor_gps (formations scaled by the tube): no
    collision, every bound held, and the largest tracking error within the tube computed
    from the disturbance the monitor measured (the tube's math, checked against the flight)."""
    scenario = load_scenario(repo / "diagrams/paper_exp1_five_quads.yaml")
    config = dataclasses.replace(scenario.config, duration=12.0, environment=dataclasses.replace(
        scenario.config.environment, preset="outdoor_gps"), initial_vrb=dataclasses.replace(
        scenario.config.initial_vrb, position=[*scenario.config.initial_vrb.position[:2], 3.0]))
    from drake_vrb.scenario import resolve_scenario
    flown = resolve_scenario(config, source=str(scenario.source), base_dir=scenario.base_dir)
    assert flown.formation_scale > 1.0
    summary = run_simulation(flown, tmp_path, replay=False, plots=False, progress=False)
    report = summary["tube"]
    assert summary["collisions"] == 0 and report["held"], report["exceeded"]
    measured = dataclasses.replace(flown.environment, disturbance=DisturbanceConfig(
        peak=report["peak_disturbance"], mean=report["peak_mean_disturbance"]))
    tube = tracking_tube(measured, config.controller, config.safety, flown.params, config.rates.controller,
                         flown.library.safety_diameter)
    assert report["peak_tracking_error"] <= tube.obstacle
    assert tube_report(np.zeros(len(TUBE)), flown.tube, flown.allowances)["held"]
