"""The flight envelope from the rotor limits, the longest stable control period, and the
physical checks of the quadrotor parameters."""

import math

import numpy as np
import pytest

from drake_vrb.quadrotor.limits import (
    control_period_is_stable,
    flight_envelope,
    max_stable_control_period,
)
from drake_vrb.quadrotor.linearization import sampled_closed_loop_eigenvalues
from drake_vrb.quadrotor.params import QuadrotorParams
from drake_vrb.quadrotor.se3 import ControllerGains, allocate_rotors


@pytest.mark.parametrize("params", [QuadrotorParams.drake_default(), QuadrotorParams.crazyflie()],
                         ids=["drake_default", "crazyflie"])
def test_envelope_limits_are_where_the_rotors_saturate(params):
    envelope = flight_envelope(params)
    thrust = 4 * params.force_constant * params.max_rotor_thrust
    assert envelope.thrust_acceleration == pytest.approx(thrust / params.mass)
    # At the horizontal limit the tilted full thrust just holds the weight: its vertical part
    # is m g, its horizontal part m a_h.
    tilt = envelope.max_tilt
    assert thrust * math.cos(tilt) == pytest.approx(params.mass * params.gravity)
    assert thrust * math.sin(tilt) == pytest.approx(params.mass * envelope.max_horizontal_acceleration)
    for acceleration, inside in (([envelope.max_horizontal_acceleration * 0.999, 0, 0], True),
                                 ([envelope.max_horizontal_acceleration * 1.001, 0, 0], False),
                                 ([0, 0, envelope.max_climb_acceleration * 0.999], True),
                                 ([0, 0, envelope.max_climb_acceleration * 1.001], False),
                                 ([0, 0, -params.gravity * 0.999], True),   # falling, rotors nearly off
                                 ([0, 0, -params.gravity * 1.001], False)):  # would need to pull down
        assert (envelope.excess(acceleration) <= 0) == inside, acceleration


def test_max_along_is_the_largest_acceleration_both_ways():
    envelope = flight_envelope(QuadrotorParams.drake_default())
    rng = np.random.default_rng(3)
    for direction in rng.normal(size=(20, 3)):
        u = direction / np.linalg.norm(direction)
        peak = envelope.max_along(u)
        assert np.max(envelope.excess([peak * u, -peak * u])) <= 1e-9
        assert np.max(envelope.excess([1.001 * peak * u, -1.001 * peak * u])) > 0


def test_the_climb_limit_is_every_rotor_at_its_limit():
    """The envelope is what the rotor allocation can produce: the thrust of the largest climb
    needs exactly u_max on every rotor, a little more is clamped."""
    params = QuadrotorParams.drake_default()
    force = params.mass * (params.gravity + flight_envelope(params).max_climb_acceleration)
    rotors, clamped = allocate_rotors(np.array([[force, 0.0, 0.0, 0.0]]), params)
    np.testing.assert_allclose(rotors, params.max_rotor_thrust)
    assert not clamped[0] and allocate_rotors(np.array([[1.001 * force, 0.0, 0.0, 0.0]]), params)[1][0]


def test_the_longest_stable_period_separates_stable_from_unstable():
    params, gains = QuadrotorParams.drake_default(), ControllerGains()
    limit = max_stable_control_period(params, gains)
    assert 1 / 32 < limit < 1 / 16  # the default gains at 1/128 s have a wide margin
    assert np.max(np.abs(sampled_closed_loop_eigenvalues(0.99 * limit, params, gains))) < 1.0
    assert np.max(np.abs(sampled_closed_loop_eigenvalues(1.01 * limit, params, gains))) > 1.0
    stiff = ControllerGains(kR=[1e5] * 3, kw=[600.0] * 3)
    assert not control_period_is_stable(1 / 128, params, stiff)
    assert max_stable_control_period(params, stiff, upper=1 / 128) < 1 / 256


@pytest.mark.parametrize("changes, message", [
    (dict(gravity=0.0), r"gravity: expected a positive"),
    (dict(gravity=-9.81), r"gravity: expected a positive"),
    (dict(inertia=np.zeros((3, 3))), r"positive principal moments"),
    (dict(inertia=np.diag([-1.0, 1.0, 1.0])), r"positive principal moments"),
    (dict(inertia=np.diag([1e-3, 1e-3, 5e-3])), r"violate the triangle inequality"),
    (dict(inertia=[[1e-3, 1e-4, 0], [0, 1e-3, 0], [0, 0, 1.5e-3]]), r"symmetric"),
    (dict(inertia=np.diag([1e-3, np.nan, 1e-3])), r"finite"),
], ids=["zero gravity", "negative gravity", "zero inertia", "negative inertia", "triangle", "asymmetric",
        "nan"])
def test_unphysical_parameters_are_refused(changes, message):
    with pytest.raises(ValueError, match=message):
        QuadrotorParams(**changes)
    # A thin plate (Izz = Ixx + Iyy) is the limit of the triangle inequality: allowed.
    QuadrotorParams(inertia=np.diag([1e-3, 2e-3, 3e-3]))
