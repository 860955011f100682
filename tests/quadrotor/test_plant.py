"""SwarmQuadrotorPlant against Drake's own QuadrotorPlant."""

import numpy as np
import pytest
from pydrake.autodiffutils import AutoDiffXd
from pydrake.examples import QuadrotorPlant
from pydrake.symbolic import Expression
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, Linearize

from drake_vrb.quadrotor.aerodynamics import Aerodynamics, Motors
from drake_vrb.quadrotor.params import QuadrotorParams
from drake_vrb.quadrotor.plant import (
    SwarmQuadrotorPlant,
    SwarmQuadrotorPlant_,
    hover_state,
    quadrotor_derivatives,
    rk4_step,
    rotor_wrench,
    rotor_wrench_matrix,
)
from drake_vrb.quadrotor.plant_model import PlantModel, model_rk4_step

PRESETS = [QuadrotorParams.drake_default(), QuadrotorParams.crazyflie(),
           QuadrotorParams(mass=1.3, arm_length=0.21, inertia=((0.011, 0.0004, -0.0002),
                                                                (0.0004, 0.013, 0.0003),
                                                                (-0.0002, 0.0003, 0.021)),
                           force_constant=1.7, moment_constant=0.031, max_rotor_thrust=8.0)]


def drake_plant(params):
    return QuadrotorPlant(params.mass, params.arm_length, params.inertia_matrix,
                          params.force_constant, params.moment_constant)


def random_states(rng, n, params):
    state = rng.normal(size=(n, 12))
    state[:, 3:5] = rng.uniform(-1.2, 1.2, size=(n, 2))  # away from pitch = +-pi/2
    state[:, 5] = rng.uniform(-4, 4, size=n)
    state[:, 9:12] *= 3.0
    thrusts = rng.uniform(0, params.max_rotor_thrust, size=(n, 4))
    return state, thrusts


@pytest.mark.parametrize("params", PRESETS, ids=["drake_default", "crazyflie", "full_inertia"])
def test_derivatives_equal_drakes(params):
    rng = np.random.default_rng(3)
    state, thrusts = random_states(rng, 8, params)
    ours = quadrotor_derivatives(state, thrusts, params)
    plant = drake_plant(params)
    context = plant.CreateDefaultContext()
    for i in range(len(state)):
        context.SetContinuousState(state[i])
        plant.get_input_port(0).FixValue(context, thrusts[i])
        theirs = plant.EvalTimeDerivatives(context).CopyToVector()
        assert np.max(np.abs(ours[i] - theirs)) <= 1e-12 * np.max(np.abs(theirs))


def test_system_derivatives_and_ports():
    params = QuadrotorParams.drake_default()
    rng = np.random.default_rng(4)
    state, thrusts = random_states(rng, 5, params)
    plant = SwarmQuadrotorPlant(5, params)
    assert plant.get_input_port(0).get_name() == "rotor_thrusts"
    assert plant.get_input_port(0).size() == 20
    assert plant.get_output_port(0).get_name() == "state"
    assert plant.get_output_port(0).size() == 60
    context = plant.CreateDefaultContext()
    plant.set_swarm_state(context, state)
    plant.get_input_port(0).FixValue(context, thrusts.reshape(-1))
    derivatives = plant.EvalTimeDerivatives(context).CopyToVector().reshape(5, 12)
    assert np.array_equal(derivatives, quadrotor_derivatives(state, thrusts, params))
    assert np.array_equal(plant.get_output_port(0).Eval(context), state.reshape(-1))
    assert not plant.HasDirectFeedthrough(0, 0)


def test_allocation_matches_drake_source():
    # F = kF sum u; Mx = L kF (u1 - u3); My = L kF (u2 - u0); Mz = kM (u0 - u1 + u2 - u3).
    params = PRESETS[2]
    u = np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0]])
    kF, kM, L = params.force_constant, params.moment_constant, params.arm_length
    assert np.allclose(rotor_wrench(u, params), [[kF, 0, -L * kF, kM], [kF, L * kF, 0, -kM]])
    assert np.allclose(rotor_wrench_matrix(params) @ u[0], rotor_wrench(u, params)[0])


def test_hover_is_equilibrium():
    params = QuadrotorParams.crazyflie()
    state = hover_state([[1.0, 2.0, 3.0]], [0.7])
    xdot = quadrotor_derivatives(state, np.full((1, 4), params.hover_rotor_thrust), params)
    assert np.allclose(xdot, 0.0, atol=1e-14)


def test_autodiff_linearization_matches_finite_differences():
    params = QuadrotorParams.drake_default()
    rng = np.random.default_rng(5)
    state, thrusts = random_states(rng, 2, params)
    plant = SwarmQuadrotorPlant(2, params)
    assert isinstance(plant.ToAutoDiffXd(), SwarmQuadrotorPlant_[AutoDiffXd])
    context = plant.CreateDefaultContext()
    plant.set_swarm_state(context, state)
    plant.get_input_port(0).FixValue(context, thrusts.reshape(-1))
    linear = Linearize(plant, context, equilibrium_check_tolerance=1e9)  # not an equilibrium
    h = 1e-6
    x0, u0 = state.reshape(-1), thrusts.reshape(-1)
    def f(x, u):
        return quadrotor_derivatives(x.reshape(2, 12), u.reshape(2, 4), params).reshape(-1)
    A_fd = np.column_stack([(f(x0 + h * e, u0) - f(x0 - h * e, u0)) / (2 * h) for e in np.eye(24)])
    B_fd = np.column_stack([(f(x0, u0 + h * e) - f(x0, u0 - h * e)) / (2 * h) for e in np.eye(8)])
    assert np.allclose(linear.A(), A_fd, rtol=1e-6, atol=1e-5)
    assert np.allclose(linear.B(), B_fd, rtol=1e-6, atol=1e-5)
    assert np.abs(linear.A()).max() > 1.0  # non-trivial coupling


def test_symbolic_instance():
    params = QuadrotorParams.drake_default()
    plant = SwarmQuadrotorPlant(1, params).ToSymbolic()
    context = plant.CreateDefaultContext()
    rng = np.random.default_rng(6)
    state, thrusts = random_states(rng, 1, params)
    context.SetContinuousState([Expression(v) for v in state[0]])
    plant.get_input_port(0).FixValue(context, [Expression(v) for v in thrusts[0]])
    xdot = plant.EvalTimeDerivatives(context).CopyToVector()
    values = np.array([e.Evaluate() for e in xdot])
    assert np.allclose(values, quadrotor_derivatives(state, thrusts, params)[0], rtol=1e-12)


def test_discrete_rk4_agrees_with_continuous():
    params = QuadrotorParams.drake_default()
    rng = np.random.default_rng(7)
    n = 3
    state = hover_state(rng.normal(size=(n, 3)))
    state[:, 3:6] = rng.uniform(-0.3, 0.3, size=(n, 3))
    state[:, 6:12] = rng.normal(size=(n, 6)) * 0.5
    thrusts = params.hover_rotor_thrust * (1 + 0.05 * rng.normal(size=(n, 4)))
    final = {}
    for time_step in (None, 1.0 / 256, 1.0 / 128):
        plant = SwarmQuadrotorPlant(n, params, time_step=time_step)
        simulator = Simulator(plant)
        context = simulator.get_mutable_context()
        plant.set_swarm_state(context, state)
        plant.get_input_port(0).FixValue(context, thrusts.reshape(-1))
        simulator.get_mutable_integrator().set_target_accuracy(1e-10)
        simulator.AdvanceTo(0.5)
        final[time_step] = plant.get_output_port(0).Eval(context).reshape(n, 12)
    moved = np.abs(final[None] - state).max()
    assert moved > 0.1
    assert np.abs(final[None] - final[1.0 / 256]).max() < 1e-7
    assert np.abs(final[None] - final[1.0 / 128]).max() < 2e-6


def test_bad_arguments():
    with pytest.raises(ValueError, match="num_quads"):
        SwarmQuadrotorPlant(0)
    with pytest.raises(ValueError, match="time_step"):
        SwarmQuadrotorPlant(2, time_step=-1.0)
    with pytest.raises(TypeError, match="params"):
        SwarmQuadrotorPlant(2, params={"mass": 1.0})
    plant = SwarmQuadrotorPlant(2)
    with pytest.raises(ValueError, match=r"expected shape \(2, 12\)"):
        plant.set_swarm_state(plant.CreateDefaultContext(), np.zeros((3, 12)))


def test_rotation_and_body_rate_match_drake():
    from pydrake.math import RollPitchYaw

    from drake_vrb.math.rotations import (
        body_rates_to_euler_rates,
        euler_rates_to_body_rates,
        rotation_and_body_rate,
        rotation_from_rpy,
    )
    rng = np.random.default_rng(8)
    state, _ = random_states(rng, 6, PRESETS[0])
    R, w = rotation_and_body_rate(state)
    assert np.array_equal(R, rotation_from_rpy(state[:, 3:6]))
    assert np.allclose(w, euler_rates_to_body_rates(state[:, 3:6], state[:, 9:12]), atol=1e-15)
    assert np.allclose(body_rates_to_euler_rates(state[:, 3:6], w), state[:, 9:12], rtol=1e-12)
    for i in range(len(state)):
        rpy = RollPitchYaw(state[i, 3:6])
        assert np.allclose(R[i], rpy.ToRotationMatrix().matrix(), atol=1e-15)
        w_drake = rpy.CalcAngularVelocityInChildFromRpyDt(state[i, 9:12])
        assert np.allclose(w[i], w_drake, rtol=1e-13, atol=1e-13)


@pytest.mark.parametrize("params", PRESETS, ids=["drake_default", "crazyflie", "full_inertia"])
def test_rk4_step_equals_textbook_rk4(params):
    # rk4_step runs its stages component-major with the held wrench shared (its own path).
    rng = np.random.default_rng(9)
    state, thrusts = random_states(rng, 30, params)
    h = 1.0 / 64
    def f(x):
        return quadrotor_derivatives(x, thrusts, params)
    k1 = f(state)
    k2 = f(state + 0.5 * h * k1)
    k3 = f(state + 0.5 * h * k2)
    k4 = f(state + h * k3)
    textbook = state + h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    ours = rk4_step(state, thrusts, params, h)
    assert ours.shape == state.shape
    assert np.abs(ours - state).max() > 0.1
    assert np.allclose(ours, textbook, rtol=1e-12, atol=1e-12 * np.abs(textbook).max())


def test_plant_system_steps_the_model_and_the_force():
    """The system's update is model_rk4_step of the inputs (to round-off); an external force
    without a model adds f / m to the nominal plant (RK4 is exact for the parabola, so x(t) =
    f t^2 / (2 m) to round-off)."""
    params = QuadrotorParams.drake_default()
    rng = np.random.default_rng(3)
    n, h = 4, 1.0 / 128.0
    aerodynamics = Aerodynamics(parasitic_drag=(0.005, 0.005, 0.01), rotor_drag=1.19e-4, inflow=2.32e-4)
    model = PlantModel(params, params.mass * rng.uniform(0.9, 1.1, n),
                       np.diag(params.inertia_matrix) * rng.uniform(0.9, 1.1, (n, 1)), rng.uniform(0.95, 1.05, (n, 4)),
                       rng.uniform(0.95, 1.05, (n, 4)), aerodynamics, Motors(5.57e-6, 0.05, 0.0, 1500.0))
    u = rng.uniform(0.9, 1.1, (n, 4)) * params.hover_rotor_thrust
    wind, force = rng.normal(size=(n, 3)), rng.normal(scale=0.1, size=(n, 3))
    builder = DiagramBuilder()
    plant = builder.AddSystem(SwarmQuadrotorPlant(n, params, time_step=h, model=model))
    for port, value in ((plant.get_rotor_thrusts_input_port(), u), (plant.get_wind_velocity_input_port(), wind),
                        (plant.get_external_force_input_port(), force)):
        builder.Connect(builder.AddSystem(ConstantVectorSource(value.reshape(-1))).get_output_port(), port)
    diagram = builder.Build()
    simulator = Simulator(diagram)
    context = plant.GetMyMutableContextFromRoot(simulator.get_mutable_context())
    start, _ = random_states(rng, n, params)
    plant.set_swarm_state(context, start)
    simulator.AdvanceTo(3 * h)
    state, speeds = start, model.hover_speeds()
    for _ in range(3):
        state, speeds = model_rk4_step(state, speeds, u, wind, force, model, h)
    np.testing.assert_allclose(plant.swarm_state(context), state, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(plant.rotor_speeds(context), speeds, rtol=1e-12)

    plant = SwarmQuadrotorPlant(1, params, time_step=h)
    context = plant.CreateDefaultContext()
    plant.get_rotor_thrusts_input_port().FixValue(context, np.full(4, params.hover_rotor_thrust))
    plant.get_external_force_input_port().FixValue(context, [0.3, 0.0, 0.0])
    simulator = Simulator(plant, context)
    simulator.AdvanceTo(0.5)
    assert plant.swarm_state(context)[0, 0] == pytest.approx(0.3 * 0.5 ** 2 / (2 * params.mass), rel=1e-12)
