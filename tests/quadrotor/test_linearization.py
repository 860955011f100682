"""Hover linearization with Drake's Linearize: closed-loop stability, open-loop controllability."""

import numpy as np
import pytest

from drake_vrb.math.layouts import DEFAULT_PERIOD
from drake_vrb.quadrotor.linearization import (
    closed_loop_eigenvalues,
    controllability,
    controller_state_gain,
    linearize_hover,
    linearize_open_loop_hover,
    sampled_closed_loop_eigenvalues,
)
from drake_vrb.quadrotor.params import QuadrotorParams
from drake_vrb.quadrotor.plant import hover_state, quadrotor_derivatives
from drake_vrb.quadrotor.se3 import ControllerGains

PRESETS = ["drake_default", "crazyflie"]


@pytest.mark.parametrize("preset", PRESETS)
@pytest.mark.parametrize("yaw", [0.0, 2.5])
def test_hover_closed_loop_is_stable(preset, yaw):
    params = QuadrotorParams.preset(preset)
    eigenvalues = closed_loop_eigenvalues(params, position=(1.0, -2.0, 3.0), yaw=yaw)
    assert eigenvalues.shape == (12,)
    assert np.all(eigenvalues.real < -1.0), eigenvalues


def test_closed_loop_matches_the_gains():
    # Decoupled at hover: the z channel is s^2 + kv_z s + kp_z, yaw is s^2 + kw_z s + kR_z.
    gains = ControllerGains(kp=(6.0, 7.0, 15.0), kv=(4.0, 4.5, 9.0))
    eigenvalues = closed_loop_eigenvalues(QuadrotorParams.drake_default(), gains)
    for kp, kv in ((15.0, 9.0), (gains.kR[2], gains.kw[2])):
        for root in np.roots([1.0, kv, kp]):
            assert np.min(np.abs(eigenvalues - root)) < 1e-8
    weak = ControllerGains(kv=(1e-3, 1e-3, 1e-3))
    assert np.max(closed_loop_eigenvalues(QuadrotorParams.drake_default(), weak).real) > -1e-2


def test_linearize_hover_system():
    system = linearize_hover(QuadrotorParams.crazyflie())
    assert system.A().shape == (12, 12)
    assert system.B().shape[1] == 0
    # Translation invariance: the linearization does not depend on the hover position.
    moved = linearize_hover(QuadrotorParams.crazyflie(), position=(5.0, -3.0, 2.0))
    assert np.allclose(moved.A(), system.A(), rtol=1e-12, atol=1e-9)
    assert np.abs(system.A()).max() > 100.0


@pytest.mark.parametrize("preset", PRESETS)
def test_open_loop_hover_is_controllable(preset):
    params = QuadrotorParams.preset(preset)
    rank, controllable = controllability(params, yaw=0.4)
    assert rank == 12 and controllable
    system = linearize_open_loop_hover(params, yaw=0.4)
    # Open loop is marginally unstable (double integrators): all eigenvalues at 0.
    assert np.allclose(np.linalg.eigvals(system.A()), 0.0, atol=1e-6)
    # B against finite differences of the plant.
    h = 1e-6
    x0 = hover_state([[0.0, 0.0, 1.0]], [0.4])
    u0 = np.full((1, 4), params.hover_rotor_thrust)
    B_fd = np.column_stack([(quadrotor_derivatives(x0, u0 + h * e, params)
                             - quadrotor_derivatives(x0, u0 - h * e, params))[0] / (2 * h)
                            for e in np.eye(4)])
    assert np.allclose(system.B(), B_fd, rtol=1e-6, atol=1e-6 * np.abs(B_fd).max())


@pytest.mark.parametrize("preset", PRESETS)
def test_sampled_loop_at_default_period_is_stable(preset):
    params = QuadrotorParams.preset(preset)
    z = sampled_closed_loop_eigenvalues(DEFAULT_PERIOD, params, yaw=0.3)
    assert np.abs(z).max() < 1.0
    # The sampled loop approaches the continuous one: slowest decay rate within 1 %.
    slowest = np.log(np.abs(z)).max() / DEFAULT_PERIOD
    assert slowest == pytest.approx(closed_loop_eigenvalues(params, yaw=0.3).real.max(), rel=0.01)
    # ... and the analysis does detect a too-slow controller.
    assert np.abs(sampled_closed_loop_eigenvalues(1.0 / 16, params)).max() > 1.0


def test_controller_gain_matches_closed_loop():
    # A_cl = A + B K for the continuous loop.
    params = QuadrotorParams.drake_default()
    plant = linearize_open_loop_hover(params)
    K = controller_state_gain(params)
    assert np.allclose(plant.A() + plant.B() @ K, linearize_hover(params).A(), rtol=1e-10, atol=1e-8)
