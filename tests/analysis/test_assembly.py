"""The swarm loop's linearization against the nonlinear diagram: small stick steps and force
pulses simulated in the full diagram (the same one ``drake-vrb simulate`` flies) agree with the
linear model's predictions, at 5 and 50 quads, at hover and during a flight."""

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator

from drake_vrb.analysis.assembly import linearize_swarm
from drake_vrb.analysis.operating_point import simulated_diagram, trimmed_diagram
from drake_vrb.diagram import build_swarm_diagram, initialize_context
from drake_vrb.operator_input.scripted import OperatorScript, ScriptedOperator
from drake_vrb.scenario import load_scenario

SCENARIOS = {5: "diagrams/paper_exp1_five_quads.yaml", 50: "diagrams/sweeps/battery_50_quads.yaml"}
# Within 2 % of the peak response: the signals are small (a few cm/s, a few mm), so the
# nonlinear terms (products of two deviations, e.g. heading x speed) are ~1e-3 of the peak.
AGREEMENT = 0.02


def hover_linearization(repo, n):
    scenario = load_scenario(repo / SCENARIOS[n])
    diagram, context, _ = trimmed_diagram(scenario)
    return scenario, linearize_swarm(diagram, context, scenario.config.rates.planning)


def record(diagram, simulator, steps, period, before_step=None):
    """The swarm's state (12N) at every tick 0..steps-1, as the linear model indexes them (the
    state the tick's updates start from); ``before_step(k)`` runs before tick k's updates."""
    context = simulator.get_mutable_context()
    out = []
    for k in range(steps):
        simulator.AdvanceTo(k * period)
        out.append(np.array(diagram.GetOutputPort("state").Eval(context)))
        if before_step is not None:
            before_step(k)
    return np.array(out)


@pytest.mark.slow
@pytest.mark.parametrize("n", [5, 50])
def test_stick_steps_agree_with_the_linear_prediction(repo, n):
    scenario, linear = hover_linearization(repo, n)
    H = scenario.config.rates.planning
    steps, start = int(3.0 / H), int(0.25 / H)
    for axis, amplitude in enumerate([0.05, 0.05, 0.02, 0.05]):  # roll, pitch, yaw rate, throttle
        command = np.zeros(4)
        command[axis] = amplitude
        # "hold": a sample at t_j applies for t > t_j, i.e. from the next tick on
        script = OperatorScript(joystick=[[0.0, 0, 0, 0, 0], [start * H, *command]], interpolation="hold")
        diagram = build_swarm_diagram(scenario, operator_source=ScriptedOperator(script, scenario.library.names))
        simulator = Simulator(diagram)
        initialize_context(diagram, simulator.get_mutable_context(), scenario)
        simulator.Initialize()
        flown = record(diagram, simulator, steps, H)
        flown -= flown[0]
        stick = np.zeros((steps, 4))
        stick[start + 1:] = command
        predicted = linear.simulate({"stick": stick}, steps)["state"]
        for rows in (np.s_[:, :, 0:3], np.s_[:, :, 6:9]):  # positions, velocities of every quad
            a = flown.reshape(steps, n, 12)[rows]
            b = predicted.reshape(steps, n, 12)[rows]
            assert np.abs(a - b).max() <= AGREEMENT * np.abs(a).max(), (axis, np.abs(a - b).max(), np.abs(a).max())


def force_pulse_check(diagram, simulator, linear, period, quad):
    n = linear.num_quads
    steps, on, off = int(2.0 / period), 5, 5 + int(0.1 / period)
    push = np.array([0.04, -0.03, 0.05])  # N, world
    plant = diagram.GetSubsystemByName("plant")
    plant_context = plant.GetMyMutableContextFromRoot(simulator.get_mutable_context())

    def apply(k):
        force = np.zeros((n, 3))
        if on <= k < off:
            force[quad] = push
        plant.get_external_force_input_port().FixValue(plant_context, force.reshape(-1))

    apply(-1)
    return record(diagram, simulator, steps, period, apply), push, steps, on, off


@pytest.mark.slow
@pytest.mark.parametrize("n", [5, 50])
def test_a_force_pulse_moves_only_its_quad_as_predicted(repo, n):
    """A 0.1 s push of a few hundredths of a newton on one quad: its position follows the linear
    prediction within 2 % of the peak, and no other quad moves (the references never read the
    measured states): their deviation is the round-off of the plant's numpy and compiled steps."""
    scenario, linear = hover_linearization(repo, n)
    H = scenario.config.rates.planning
    quad = n // 2
    neutral = ScriptedOperator(OperatorScript(joystick=[[0.0, 0, 0, 0, 0]]), scenario.library.names)
    diagram = build_swarm_diagram(scenario, operator_source=neutral)
    simulator = Simulator(diagram)
    initialize_context(diagram, simulator.get_mutable_context(), scenario)
    simulator.Initialize()
    flown, push, steps, on, off = force_pulse_check(diagram, simulator, linear, H, quad)
    flown = (flown - flown[0]).reshape(steps, n, 12)
    force = np.zeros((steps, 3 * n))
    force[on:off, 3 * quad:3 * quad + 3] = push
    predicted = linear.simulate({"external_force": force}, steps)["state"].reshape(steps, n, 12)
    own = flown[:, quad, :3]
    assert np.abs(own).max() > 1e-3
    assert np.abs(own - predicted[:, quad, :3]).max() <= AGREEMENT * np.abs(own).max()
    others = np.delete(flown, quad, axis=1)
    assert np.abs(others[:, :, :3]).max() < 1e-9
    assert np.abs(np.delete(predicted, quad, axis=1)).max() == 0.0


@pytest.mark.slow
def test_a_force_pulse_during_a_flight_agrees_with_the_frozen_time_linearization(repo):
    """Linearized where the paper's Experiment I is at 4 s (cruising forward while transforming
    into the Line), a force pulse on a quad is predicted within 2 % of its peak deviation from
    the unpushed flight: the flight core's Jacobian changes little over the 2 s compared."""
    scenario = load_scenario(repo / SCENARIOS[5])
    H = scenario.config.rates.planning
    diagram, context, point = simulated_diagram(scenario, 4.0)
    assert point.kind == "at" and np.linalg.norm(point.velocity) > 0.1
    linear = linearize_swarm(diagram, context, H)
    runs = []
    for pushed in (False, True):
        diagram, context, _ = simulated_diagram(scenario, 4.0)
        simulator = Simulator(diagram, context)
        simulator.Initialize()
        plant = diagram.GetSubsystemByName("plant")
        plant_context = plant.GetMyMutableContextFromRoot(simulator.get_mutable_context())
        states = []
        for k in range(int(2.0 / H)):
            simulator.AdvanceTo(4.0 + k * H)
            states.append(np.array(diagram.GetOutputPort("state").Eval(simulator.get_context())))
            force = np.zeros(15)
            if pushed and 5 <= k < 5 + int(0.1 / H):
                force[6:9] = [0.04, -0.03, 0.05]
            plant.get_external_force_input_port().FixValue(plant_context, force)
        runs.append(np.array(states))
    deviation = (runs[1] - runs[0]).reshape(-1, 5, 12)[:, 2, :3]
    force = np.zeros((deviation.shape[0], 15))
    force[5:5 + int(0.1 / H), 6:9] = [0.04, -0.03, 0.05]
    predicted = linear.simulate({"external_force": force}, deviation.shape[0])["state"].reshape(-1, 5, 12)[:, 2, :3]
    assert np.abs(deviation - predicted).max() <= AGREEMENT * np.abs(deviation).max()


def test_structure_of_the_hover_model(repo):
    """Free space at the formation's spacing: no coupling between quads anywhere; the stages are
    modelled as documented and the bookkeeping states are counted, not silently dropped."""
    scenario, linear = hover_linearization(repo, 5)
    n = 5
    assert linear.stages["safety"] == "identity" and linear.stages["formation_planner"] == "held"
    assert linear.stages["joystick_filter"] == "finite differences"
    assert set(linear.B) >= {"stick", "external_force", "flow_disturbance"}
    assert np.abs(linear.drift).max() == 0.0  # hover is an equilibrium
    # the force on quad k reaches only quad k's states, and the flow disturbance only its chain and plant
    for name in ("external_force", "flow_disturbance"):
        reach = np.asarray(abs(linear.B[name]).sum(axis=1)).ravel() > 0
        for _ in range(40):
            reach = reach | (np.asarray(abs(linear.A)[:, reach].sum(axis=1)).ravel() > 0)
        quads = {linear.labels[i][1] for i in np.flatnonzero(reach)}
        assert quads <= set(range(n))
        column = linear.B[name][:, 3:6]  # quad 1
        reach = np.asarray(abs(column).sum(axis=1)).ravel() > 0
        for _ in range(40):
            reach = reach | (np.asarray(abs(linear.A)[:, reach].sum(axis=1)).ravel() > 0)
        assert {linear.labels[i][1] for i in np.flatnonzero(reach)} == {1}
    assert linear.dropped["vector_fields: field magnitudes"] == n


def test_a_sub_diagram_named_by_its_subsystems(repo):
    """The VRB source alone: its inputs become the filtered stick and the speed scale; its modes
    are the chain's poles {0, -a, -alpha x3} per axis, sampled (exp(p H)), and z = 0 for the
    entries it rewrites every step (roll and pitch stay 0)."""
    scenario = load_scenario(repo / SCENARIOS[5])
    diagram, context, _ = trimmed_diagram(scenario)
    H = scenario.config.rates.planning
    linear = linearize_swarm(diagram, context, H, outputs={"vrb_jet": ("vrb_source", "vrb_jet")},
                             subsystems=["vrb_source"])
    assert sorted(linear.B) == ["joystick_filter.filtered_command", "safety.speed_scale"]
    dynamics = scenario.config.vrb_dynamics
    z = np.linalg.eigvals(linear.A.toarray())
    expected = np.r_[np.exp(np.array([0.0, -dynamics.a] + [-dynamics.alpha] * 3) * H), 0.0]
    # each computed eigenvalue is one of the poles (a = alpha: a 4-fold defective pole, whose
    # computed eigenvalues scatter by ~(1e-16)^(1/4))
    assert np.min(np.abs(z[:, None] - expected[None]), axis=1).max() < 1e-3
    assert np.sum(np.abs(z - 1.0) < 1e-9) == 4  # x, y, z, yaw integrators (to the eigensolver's round-off)
