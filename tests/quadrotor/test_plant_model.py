"""The plant model (true quads, RotorPy's aerodynamics, motors) against RotorPy, Drake and closed forms."""

import numpy as np
import pytest
from pydrake.examples import QuadrotorPlant
from rotorpy.vehicles.multirotor import Multirotor

from drake_vrb.math import compiled
from drake_vrb.quadrotor.aerodynamics import Aerodynamics, Motors, body_wrench, command_speeds, rotor_positions
from drake_vrb.quadrotor.params import QuadrotorParams
from drake_vrb.quadrotor.plant import SwarmQuadrotorPlant
from drake_vrb.quadrotor.plant_model import PlantModel, model_derivatives, model_rk4_step, model_rk4_step_compiled

# RotorPy's Hummingbird coefficients (rotorpy/vehicles/hummingbird_params.py), with a flapping
# coefficient so that every term of the wrench is exercised.
AERO = Aerodynamics(parasitic_drag=(0.5e-2, 0.5e-2, 1e-2), rotor_drag=1.19e-4, inflow=2.32e-4,
                    translational_lift=3.39e-3, flapping=2e-5)
K_ETA, K_M = 5.57e-06, 1.36e-07


def rotorpy_vehicle(params, aero, k_eta, k_m):
    """RotorPy's Multirotor with the same rotors in Drake's "+" layout."""
    r = rotor_positions(params.arm_length)
    J = params.inertia_matrix
    return Multirotor({
        "mass": params.mass, "Ixx": J[0, 0], "Iyy": J[1, 1], "Izz": J[2, 2], "Ixy": 0.0, "Ixz": 0.0, "Iyz": 0.0,
        "c_Dx": aero.parasitic_drag[0], "c_Dy": aero.parasitic_drag[1], "c_Dz": aero.parasitic_drag[2],
        "num_rotors": 4, "rotor_pos": {f"r{j + 1}": r[j] for j in range(4)},
        "rotor_directions": np.array([1, -1, 1, -1]), "rotor_speed_min": 0.0, "rotor_speed_max": 3000.0,
        "k_eta": k_eta, "k_m": k_m, "k_d": aero.rotor_drag, "k_z": aero.inflow, "k_h": aero.translational_lift,
        "k_flap": aero.flapping, "tau_m": 0.05}, aero=aero.enabled)


def random_flight(rng, n):
    state = np.zeros((n, 12))
    state[:, :3] = rng.normal(size=(n, 3))
    state[:, 3:5] = rng.uniform(-0.8, 0.8, (n, 2))
    state[:, 5] = rng.uniform(-3, 3, n)
    state[:, 6:9] = rng.normal(scale=3.0, size=(n, 3))
    state[:, 9:12] = rng.normal(scale=2.0, size=(n, 3))
    return state


def test_body_wrench_equals_rotorpys():
    """RotorPy's own compute_body_wrench, rotor by rotor: equal to round-off (1e-12 relative:
    a few dozen products and sums in either order)."""
    params = QuadrotorParams.drake_default()
    rng = np.random.default_rng(0)
    for aero in (AERO, Aerodynamics()):
        vehicle = rotorpy_vehicle(params, aero, K_ETA, K_M)
        n = 20
        rates, airspeed = rng.normal(scale=2.0, size=(n, 3)), rng.normal(scale=4.0, size=(n, 3))
        speeds = rng.uniform(200.0, 1200.0, (n, 4))
        force, moment = body_wrench(rates, speeds, airspeed, params.arm_length, aero,
                                    np.full((n, 4), K_ETA), np.full((n, 4), K_M))
        for i in range(n):
            theirs = vehicle.compute_body_wrench(rates[i], speeds[i], airspeed[i])
            np.testing.assert_allclose(force[i], theirs[0], rtol=1e-12, atol=1e-12 * np.abs(theirs[0]).max())
            np.testing.assert_allclose(moment[i], theirs[1], rtol=1e-12, atol=1e-12 * np.abs(theirs[1]).max())


@pytest.mark.parametrize("params", [QuadrotorParams.drake_default(), QuadrotorParams.crazyflie()],
                         ids=["drake_default", "crazyflie"])
def test_nominal_model_is_drakes_quadrotor_plus_the_force(params):
    """Nominal figures: Drake's QuadrotorPlant derivatives (to 1e-12 relative, round-off of the
    thrust's square root squared) plus f_ext / m."""
    rng = np.random.default_rng(1)
    n = 8
    state = random_flight(rng, n)
    u = rng.uniform(0.0, params.max_rotor_thrust, (n, 4))
    force = rng.normal(size=(n, 3))
    model = PlantModel.nominal(params, n, motors=Motors(thrust_coefficient=2.3e-8))
    commands = command_speeds(u, params.force_constant, model.motors)
    ours = model_derivatives(state, commands, rng.normal(size=(n, 3)), force, model)
    plant = QuadrotorPlant(params.mass, params.arm_length, params.inertia_matrix, params.force_constant,
                           params.moment_constant)
    context = plant.CreateDefaultContext()
    for i in range(n):
        context.SetContinuousState(state[i])
        plant.get_input_port(0).FixValue(context, u[i])
        theirs = plant.EvalTimeDerivatives(context).CopyToVector()
        theirs[6:9] += force[i] / params.mass
        np.testing.assert_allclose(ours[i], theirs, rtol=0, atol=1e-12 * np.abs(theirs).max())


def erroneous_model(params, n, rng, aero=AERO, tau=0.05, noise=0.0):
    return PlantModel(params, params.mass * rng.uniform(0.9, 1.1, n),
                      np.diag(params.inertia_matrix) * rng.uniform(0.9, 1.1, (n, 1)),
                      rng.uniform(0.95, 1.05, (n, 4)), rng.uniform(0.95, 1.05, (n, 4)), aero,
                      Motors(K_ETA, tau, 0.0, 1500.0, noise))


@pytest.mark.parametrize("tau", [0.0, 0.05])
def test_compiled_step_equals_numpy_step(tau):
    """The kernel against the numpy reference: the same operations, summed in another order
    (einsum, norms), so one step agrees to round-off (1e-12 of each quantity's scale)."""
    params = QuadrotorParams.drake_default()
    rng = np.random.default_rng(2)
    n = 50
    model = erroneous_model(params, n, rng, tau=tau)
    state = random_flight(rng, n)
    speeds = rng.uniform(300, 1200, (n, 4))
    u = rng.uniform(-0.5, params.max_rotor_thrust + 1.0, (n, 4))  # beyond the limits too
    wind, force = rng.normal(scale=3.0, size=(n, 3)), rng.normal(size=(n, 3))
    for h in (1 / 64, 1 / 512):
        with compiled.use_kernels(True):
            fast, fast_speeds = model_rk4_step_compiled(state, speeds, u, wind, force, model, h)
        slow, slow_speeds = model_rk4_step(state, speeds, u, wind, force, model, h)
        np.testing.assert_allclose(fast, slow, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(fast_speeds, slow_speeds, rtol=1e-12, atol=1e-9)
        if tau == 0.0:
            np.testing.assert_array_equal(slow_speeds, command_speeds(u, params.force_constant, model.motors))


@pytest.mark.parametrize("tau", [0.072, 0.005])
def test_motor_lag_is_first_order(tau):
    """A held speed command from hover: W(t) = Wc + (W0 - Wc) exp(-t / tau), which the step
    takes exactly (to the round-off of exp and of the products, 1e-12 of the speeds), also for
    a lag much faster than the step (RotorPy's Hummingbird, 5 ms, at 1/64 s: RK4 on the lag
    itself would diverge)."""
    params = QuadrotorParams.drake_default()
    h = 1.0 / 64.0
    model = PlantModel.nominal(params, 1, motors=Motors(K_ETA, tau, 0.0, 1500.0))
    state = np.zeros((1, 12))
    W0 = model.hover_speeds()
    u = np.full((1, 4), 1.2 * params.hover_rotor_thrust)
    Wc = command_speeds(u, params.force_constant, model.motors)
    speeds, fast, fast_state = W0, W0, state
    for step in range(1, 6):
        state, speeds = model_rk4_step(state, speeds, u, np.zeros((1, 3)), np.zeros((1, 3)), model, h)
        with compiled.use_kernels(True):
            fast_state, fast = model_rk4_step_compiled(fast_state, fast, u, np.zeros((1, 3)), np.zeros((1, 3)),
                                                       model, h)
        exact = Wc + (W0 - Wc) * np.exp(-step * h / tau)
        np.testing.assert_allclose(speeds, exact, rtol=1e-12)
        np.testing.assert_allclose(fast, exact, rtol=1e-12)
    assert np.all(np.isfinite(state)) and state[0, 8] > 0  # climbing on 20 % more thrust


def test_model_error_changes_the_thrust_as_stated():
    """Thrust gains 1.1 at the hover command, mass and inertia as assumed, no lag: the quad
    accelerates up at exactly 0.1 g; a heavier quad (mass x 1.25) sinks at g / 5."""
    params = QuadrotorParams.drake_default()
    for mass, gain, expected in ((params.mass, 1.1, 0.1 * params.gravity),
                                 (1.25 * params.mass, 1.0, -0.2 * params.gravity)):
        model = PlantModel(params, [mass], [np.diag(params.inertia_matrix)], np.full((1, 4), gain), np.ones((1, 4)),
                           motors=Motors(K_ETA))
        u = np.full((1, 4), params.hover_rotor_thrust)
        commands = command_speeds(u, params.force_constant, model.motors)
        xdot = model_derivatives(np.zeros((1, 12)), commands, np.zeros((1, 3)), np.zeros((1, 3)), model)
        np.testing.assert_allclose(xdot[0, 6:], [0, 0, expected, 0, 0, 0], atol=1e-12)


def test_wind_pushes_a_hovering_quad_downwind():
    """Level quad at rest in a horizontal wind: the in-plane rotor drag of four rotors, 4 k_d W
    w, plus the parasitic drag c_Dx w^2 (RotorPy's signs: the force points downwind)."""
    params = QuadrotorParams.drake_default()
    model = PlantModel.nominal(params, 1, AERO, Motors(K_ETA))
    u = np.full((1, 4), params.hover_rotor_thrust)
    W = command_speeds(u, params.force_constant, model.motors)[0, 0]
    w = 3.0
    xdot = model_derivatives(np.zeros((1, 12)), np.full((1, 4), W), np.array([[w, 0.0, 0.0]]), np.zeros((1, 3)),
                             model)
    expected = (4 * AERO.rotor_drag * W * w + AERO.parasitic_drag[0] * w * w) / params.mass
    assert xdot[0, 6] == pytest.approx(expected, rel=1e-12)


def test_bad_models_are_refused():
    params = QuadrotorParams.drake_default()
    model = PlantModel.nominal(params, 2)
    with pytest.raises(ValueError, match="2 quads"):
        SwarmQuadrotorPlant(3, params, time_step=0.01, model=model)
    with pytest.raises(ValueError, match="time_step"):
        SwarmQuadrotorPlant(2, params, model=model)
    with pytest.raises(ValueError, match="mass"):
        PlantModel(params, [-1.0], [[1, 1, 1]], np.ones((1, 4)), np.ones((1, 4)))
    with pytest.raises(ValueError, match="time_constant"):
        Motors(noise=1.0)
    full = QuadrotorParams(inertia=((0.0015, 1e-4, 0), (1e-4, 0.0025, 0), (0, 0, 0.0035)))
    with pytest.raises(ValueError, match="diagonal"):
        PlantModel.nominal(full, 1)

